"""Multi-pole tracking of one session's detections in W (static targets, moving sensor).

Each local map (window) is one step. A detection may join a live track whose position lies
within its gate r_gate = gate_base + gate_per_metre * range (a far detection's centre is
less certain); the pairing of a step is the optimal one-to-one assignment
(`scipy.optimize.linear_sum_assignment`, most pairs first, then least total distance).
Unpaired detections open fragments. A fragment the sensor could see (within
`visible_range` of the window's sensor) but that got no detection counts a miss;
`max_misses` consecutive misses end it, while a pole out of sight just waits, so a revisit
continues its track. A merge pass joins fragments of one pole (closer than
`merge_distance`, never two seen in the same window), and fragments with at least
`min_hits` detections become tracks. A track's position is the range-weighted mean of its
detections: weight 1 / max(range, weight_min_range)^2, as the centre error grows with range.

Detections of a step are processed in a canonical (x, y) order and tracks are numbered by
(first window, x, y), so neither det_id nor row order changes the result.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from spl.config import TrackConfig

_INFEASIBLE = 1e9  # cost of a pair outside its gate: larger than any sum of feasible distances
TRACK_COLUMNS = [
    "track_id",
    "session",
    "x",
    "y",
    "radius",
    "z_min",
    "z_max",
    "n_detections",
    "first_utime",
    "last_utime",
]


def range_weights(rng: np.ndarray, weight_min_range: float) -> np.ndarray:
    """Inverse-variance weights of detections: their centre error grows about linearly with range."""
    return 1.0 / np.maximum(np.asarray(rng, dtype=np.float64), weight_min_range) ** 2


def associate(
    step: np.ndarray,
    xy: np.ndarray,
    rng: np.ndarray,
    sensor_xy: np.ndarray,
    params: TrackConfig,
    visible_range: float,
    reach_range: float | None = None,
) -> np.ndarray:
    """Fragment index of every detection (step: its window index into `sensor_xy`).

    A fragment within `visible_range` of a window's sensor that gets no detection counts a miss;
    detections are gated against fragments up to `reach_range` (default: visible_range), the
    farthest the detector reports (a square extent reports beyond the disc it always covers)."""
    reach_range = visible_range if reach_range is None else reach_range
    n_det = len(step)
    fragment = np.full(n_det, -1, dtype=np.int64)
    if n_det == 0:
        return fragment
    weight = range_weights(rng, params.weight_min_range)
    gate = params.gate_base + params.gate_per_metre * rng
    order = np.lexsort((xy[:, 1], xy[:, 0], step))
    bounds = np.searchsorted(step[order], np.arange(len(sensor_xy) + 1))
    # At most one fragment per detection: preallocated state, no resizing.
    sum_w, sum_wx, sum_wy = np.zeros(n_det), np.zeros(n_det), np.zeros(n_det)
    misses = np.zeros(n_det, dtype=np.int64)
    alive = np.zeros(n_det, dtype=bool)
    n_frag = 0
    reach = reach_range + params.gate_base + params.gate_per_metre * reach_range
    for s in range(len(sensor_xy)):
        idx = order[bounds[s] : bounds[s + 1]]
        live = np.flatnonzero(alive[:n_frag])
        pos = np.column_stack([sum_wx[live], sum_wy[live]]) / sum_w[live, None]
        dist_sensor = np.hypot(*(pos - sensor_xy[s]).T) if len(live) else np.zeros(0)
        near = dist_sensor <= reach
        live, pos, dist_sensor = live[near], pos[near], dist_sensor[near]
        matched = np.zeros(len(live), dtype=bool)
        if len(idx) and len(live):
            d = cdist(xy[idx], pos)
            ok = d <= gate[idx, None]
            rows, cols = np.flatnonzero(ok.any(1)), np.flatnonzero(ok.any(0))
            if len(rows):
                sub_ok = ok[np.ix_(rows, cols)]
                cost = np.where(sub_ok, d[np.ix_(rows, cols)], _INFEASIBLE)
                r, c = linear_sum_assignment(cost)
                good = sub_ok[r, c]
                fragment[idx[rows[r[good]]]] = live[cols[c[good]]]
                matched[cols[c[good]]] = True
        new = idx[fragment[idx] < 0]
        fragment[new] = np.arange(n_frag, n_frag + len(new))
        alive[n_frag : n_frag + len(new)] = True
        n_frag += len(new)
        # One detection per fragment per step, so plain fancy-index updates are exact.
        f = fragment[idx]
        sum_w[f] += weight[idx]
        sum_wx[f] += weight[idx] * xy[idx, 0]
        sum_wy[f] += weight[idx] * xy[idx, 1]
        misses[f] = 0
        missed = live[~matched & (dist_sensor <= visible_range)]
        misses[missed] += 1
        alive[missed[misses[missed] >= params.max_misses]] = False
    return fragment


def merge_fragments(
    fragment: np.ndarray, step: np.ndarray, xy: np.ndarray, weight: np.ndarray, merge_distance: float
) -> np.ndarray:
    """Join fragments closer than `merge_distance` (nearest pairs first) unless they share a window."""
    if len(fragment) == 0 or merge_distance <= 0:
        return fragment
    n = int(fragment.max()) + 1
    sw = np.bincount(fragment, weight, n)
    pos = np.column_stack([np.bincount(fragment, weight * xy[:, 0], n), np.bincount(fragment, weight * xy[:, 1], n)])
    pos /= sw[:, None]
    pairs = cKDTree(pos).query_pairs(merge_distance, output_type="ndarray")
    if len(pairs) == 0:
        return fragment
    dist = np.hypot(*(pos[pairs[:, 0]] - pos[pairs[:, 1]]).T)
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0], dist))]
    # Union-find over the few candidate pairs; a group keeps the set of windows it was seen in.
    parent = np.arange(n)
    frame = pd.DataFrame({"f": fragment, "s": step})
    windows = {f: set(s) for f, s in frame.groupby("f")["s"]}

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b in pairs:
        ra, rb = root(a), root(b)
        if ra == rb or windows[ra] & windows[rb]:
            continue
        keep, drop = min(ra, rb), max(ra, rb)
        parent[drop] = keep
        windows[keep] |= windows.pop(drop)
    roots = np.array([root(i) for i in range(n)])
    return roots[fragment]


def track_detections(
    det: pd.DataFrame,
    windows: pd.DataFrame,
    params: TrackConfig,
    visible_range: float,
    reach_range: float | None = None,
) -> np.ndarray:
    """Track id (0..T-1, by first window then x, y) of every row of `det`; -1 = in no track.

    det: utime, x, y, range (one session). windows: utime, sensor_x, sensor_y of every local
    map (a detection's utime must be one of them).
    """
    if len(det) == 0:
        return np.zeros(0, dtype=np.int64)
    win_utime = windows["utime"].to_numpy(np.int64)
    step = np.searchsorted(win_utime, det["utime"].to_numpy(np.int64))
    if np.any(step >= len(win_utime)) or np.any(win_utime[np.minimum(step, len(win_utime) - 1)] != det["utime"]):
        raise ValueError("every detection's utime must be one of the windows' utimes")
    xy = det[["x", "y"]].to_numpy(np.float64)
    rng = det["range"].to_numpy(np.float64)
    sensor_xy = windows[["sensor_x", "sensor_y"]].to_numpy(np.float64)
    fragment = associate(step, xy, rng, sensor_xy, params, visible_range, reach_range)
    fragment = merge_fragments(fragment, step, xy, range_weights(rng, params.weight_min_range), params.merge_distance)
    _, group, hits = np.unique(fragment, return_inverse=True, return_counts=True)
    confirmed = hits[group] >= params.min_hits
    if not confirmed.any():
        return np.full(len(det), -1, dtype=np.int64)
    # Canonical numbering: first window, then weighted position.
    w = range_weights(rng, params.weight_min_range)
    frame = pd.DataFrame({"g": group, "s": step, "wx": w * xy[:, 0], "wy": w * xy[:, 1], "w": w})[confirmed]
    g = frame.groupby("g")
    key = pd.DataFrame({"s": g["s"].min(), "x": g["wx"].sum() / g["w"].sum(), "y": g["wy"].sum() / g["w"].sum()})
    ranked = key.sort_values(["s", "x", "y"]).index.to_numpy()
    new_id = np.full(len(hits), -1, dtype=np.int64)
    new_id[ranked] = np.arange(len(ranked))
    return new_id[group]


def summarise_tracks(det: pd.DataFrame, track_id: np.ndarray, weight_min_range: float) -> pd.DataFrame:
    """One row per track: range-weighted position, median radius, z extent, detections, time span."""
    frame = det.assign(track_id=track_id)
    frame = frame[frame["track_id"] >= 0]
    if len(frame) == 0:
        return empty_tracks()
    w = range_weights(frame["range"].to_numpy(), weight_min_range)
    frame = frame.assign(w=w, wx=w * frame["x"], wy=w * frame["y"])
    g = frame.groupby("track_id")
    tracks = pd.DataFrame(
        {
            "session": g["session"].first(),
            "x": g["wx"].sum() / g["w"].sum(),
            "y": g["wy"].sum() / g["w"].sum(),
            "radius": g["radius"].median(),
            "z_min": g["z_min"].min(),
            "z_max": g["z_max"].max(),
            "n_detections": g.size(),
            "first_utime": g["utime"].min(),
            "last_utime": g["utime"].max(),
        }
    ).reset_index()
    return tracks[TRACK_COLUMNS].astype({"n_detections": "int64", "first_utime": "int64", "last_utime": "int64"})


def empty_tracks() -> pd.DataFrame:
    """A schema-correct tracks table with no rows."""
    frame = pd.DataFrame({c: pd.Series(dtype="float64") for c in TRACK_COLUMNS})
    return frame.astype(
        {
            "track_id": "int64",
            "session": "object",
            "n_detections": "int64",
            "first_utime": "int64",
            "last_utime": "int64",
        }
    )
