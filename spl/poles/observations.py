"""Observations: every scan's sighting of every track within range, cut from the scan's points.

A sighting is the scan's returns inside the track's vertical cylinder (radius + cut_margin
about its centre, between its z_min and z_max in W). This labels far, sparse sightings the
detector alone would not fire on. Scans are streamed once on the process pool; per scan the
tracks in range are chosen in the main process (one cKDTree `query_ball_point` for all scans);
the worker looks each point up in a fine grid of those tracks' cells (the track whose cylinder
may hold it, or "several") and tests only those candidates exactly.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from spl.datasets.nclt import read_scan
from spl.errors import ScanFormatError
from spl.geometry import frames
from spl.geometry.extent import Extent

OBS_COLUMNS = [
    "obs_id",
    "session",
    "utime",
    "track_id",
    "landmark_id",
    "x",
    "y",
    "range",
    "bearing",
    "n_points",
    "is_spl",
]


def dataset_scans(scans: pd.DataFrame, spacing_m: float) -> np.ndarray:
    """Mask over one session's scans (in time order): the scans the dataset is cut from.

    Every scan when `spacing_m` is 0; otherwise the first scan and each scan whose travel along
    the route (the scans' x, y) has crossed a new multiple of `spacing_m`. With Pole-Images in the
    world's azimuth a view changes only as the sensor moves about the pole, so travel, not time,
    says when a view is new: a robot standing still adds none, one at 10 Hz and at 1 Hz the same.
    """
    keep = np.ones(len(scans), dtype=bool)
    if spacing_m <= 0 or len(scans) < 2:
        return keep
    xy = scans[["x", "y"]].to_numpy(np.float64)
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    step = np.floor(travelled / spacing_m)
    keep[1:] = step[1:] != step[:-1]
    return keep


def session_dataset_scans(scans: pd.DataFrame, spacing_m: float) -> pd.DataFrame:
    """The rows of a scans table (any sessions) that `dataset_scans` keeps in each session; the
    table itself when every scan is kept."""
    if spacing_m <= 0:
        return scans
    keep = np.zeros(len(scans), dtype=bool)
    for _, rows in scans.groupby("session", sort=False).indices.items():
        ordered = rows[np.argsort(scans["utime"].to_numpy(np.int64)[rows], kind="stable")]
        keep[ordered] = dataset_scans(scans.iloc[ordered], spacing_m)
    return scans[keep]


def sensor_positions(scans: pd.DataFrame) -> np.ndarray:
    """(N, 3) sensor apex in W of every scan row."""
    return frames.sensor_positions(
        scans[["x", "y", "z"]].to_numpy(np.float64), scans[["roll", "pitch", "yaw"]].to_numpy(np.float64)
    )


@dataclass(frozen=True)
class CutTask:
    """One scan and the tracks within range of its sensor (what a worker needs, nothing more)."""

    path: str
    rotation: np.ndarray  # (3, 3) body -> W
    origin: np.ndarray  # (3,) body origin in W
    track_id: np.ndarray  # (K,)
    cylinders: np.ndarray  # (K, 5): x, y, cut radius, z_min, z_max (W)
    min_return_range: float


def cut_scan(task: CutTask) -> tuple[np.ndarray, np.ndarray, bool]:
    """(track ids, points inside each one's cylinder) of one scan, hits only; and whether it was readable."""
    none = np.zeros(0, np.int64)
    try:
        scan = read_scan(task.path)
    except (ScanFormatError, OSError):
        return none, none, False
    return (*cut_points(scan.xyz, task), True)


def cut_points(xyz_body: np.ndarray, task: CutTask) -> tuple[np.ndarray, np.ndarray]:
    """(track ids, points inside each one's cylinder) of one scan's float32 body-frame returns, hits only."""
    none = np.zeros(0, np.int64)
    if len(task.track_id) == 0:
        return none, none
    cyl = task.cylinders
    centre, reach = cyl[:, :2] - task.origin[:2], cyl[:, 2]
    owner, low, cell = _cell_owners(centre, reach)
    # Grid coordinates of every return straight from its body-frame position (float32: relative
    # to the body origin it keeps sub-mm precision at 100 m).
    to_grid = (task.rotation[:2] / cell).astype(np.float32)
    uv = (frames.transform(xyz_body, to_grid) - (low / cell).astype(np.float32)).T.astype(np.int32)
    # A return off the grid (or truncated towards zero into it) may alias onto some cell; the
    # exact test below then rejects it. A return inside a cylinder always finds its own cell.
    lab = np.take(owner.ravel(), uv[0] * owner.shape[1] + uv[1], mode="clip")
    cand = np.flatnonzero(lab != -1)
    lab = lab[cand].astype(np.int64)
    body = xyz_body[cand].astype(np.float64)
    world = frames.transform(body, task.rotation, task.origin)
    robot = frames.robot_returns(body, task.min_return_range)
    track = np.full(len(cand), -1, dtype=np.int64)
    single = np.flatnonzero((lab >= 0) & ~robot)
    k = lab[single]
    inside = (np.hypot(*(world[single, :2] - cyl[k, :2]).T) <= reach[k]) & _in_height(world[single, 2], cyl[k])
    track[single[inside]] = k[inside]
    # Cells several cylinders meet: the nearest track whose cylinder holds the point.
    shared = np.flatnonzero((lab == -2) & ~robot)
    if len(shared):
        d = np.hypot(world[shared, None, 0] - cyl[None, :, 0], world[shared, None, 1] - cyl[None, :, 1])
        d[(d > reach) | ~_in_height(world[shared, 2, None], cyl)] = np.inf
        nearest = np.argmin(d, axis=1)
        held = np.isfinite(d[np.arange(len(shared)), nearest])
        track[shared[held]] = nearest[held]
    counts = np.bincount(track[track >= 0], minlength=len(cyl))
    seen = np.flatnonzero(counts)
    return task.track_id[seen], counts[seen]


def _in_height(z: np.ndarray, cyl: np.ndarray) -> np.ndarray:
    return (z >= cyl[..., 3]) & (z <= cyl[..., 4])


def _cell_owners(centre: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Grid (cells half the widest cut) of the track whose bounding square meets each cell: its
    index, -1 for none, -2 for several; with the grid's corner and cell size."""
    cell = max(float(reach.max()) / 2, 0.1)  # the floor bounds the grid's size for very thin cuts
    low = centre.min(0) - 2 * float(reach.max())
    shape = np.floor((centre.max(0) + 2 * float(reach.max()) - low) / cell).astype(np.int64) + 1
    pad = reach[:, None] + 1e-3  # 1 mm: float32 rounding of the points cannot step out of a marked cell
    first = np.floor((centre - pad - low) / cell).astype(np.int64)  # (K, 2) cell range per track
    last = np.floor((centre + pad - low) / cell).astype(np.int64)
    off = np.arange(int(np.max(last - first)) + 1)
    i = np.broadcast_to(first[:, 0, None, None] + off[None, :, None], (len(centre), len(off), len(off)))
    j = np.broadcast_to(first[:, 1, None, None] + off[None, None, :], i.shape)
    valid = (i <= last[:, 0, None, None]) & (j <= last[:, 1, None, None])
    track = np.broadcast_to(np.arange(len(centre))[:, None, None], i.shape)[valid]
    flat = i[valid] * shape[1] + j[valid]
    # int32 and a small grid: filling it must cost less than the scan it serves.
    owner = np.full(shape[0] * shape[1], -1, dtype=np.int32)
    owner[flat] = track
    cells, hits = np.unique(flat, return_counts=True)
    owner[cells[hits > 1]] = -2
    return owner.reshape(shape), low, cell


def scan_tasks(
    scans: pd.DataFrame,
    sensor_xyz: np.ndarray,
    tracks: pd.DataFrame,
    max_range: float,
    cut_margin: float,
    min_return_range: float,
    extent: Extent | None = None,
) -> Iterator[CutTask]:
    """Lazily, one task per scan row: the tracks within `max_range` of its sensor and inside the
    detector's `extent` about it (where 02 could have reported them; None = no further bound)."""
    track_xy = tracks[["x", "y"]].to_numpy(np.float64)
    cylinders = np.column_stack(
        [track_xy, tracks["radius"].to_numpy() + cut_margin, tracks["z_min"].to_numpy(), tracks["z_max"].to_numpy()]
    )
    ids = tracks["track_id"].to_numpy(np.int64)
    # The detector's disc bounds the query itself; its square is tested per scan below.
    radius = max_range if extent is None else min(max_range, extent.reach)
    square = extent is not None and extent.kind == "square"
    near = cKDTree(track_xy).query_ball_point(sensor_xyz[:, :2], radius) if len(tracks) else None
    rotations = frames.body_rotations(scans[["roll", "pitch", "yaw"]].to_numpy(np.float64))
    origins = scans[["x", "y", "z"]].to_numpy(np.float64)
    headings = scans["yaw"].to_numpy(np.float64)
    for i, path in enumerate(scans["path"]):
        sel = np.sort(np.asarray(near[i], dtype=np.int64)) if near is not None else np.zeros(0, np.int64)
        if square and len(sel):
            delta = track_xy[sel] - sensor_xyz[i, :2]
            sel = sel[extent.contains(delta[:, 0], delta[:, 1], headings[i])]
        yield CutTask(path, rotations[i], origins[i], ids[sel], cylinders[sel], min_return_range)


def extract_observations(
    scans: pd.DataFrame,
    tracks: pd.DataFrame,
    max_range: float,
    cut_margin: float,
    min_return_range: float,
    mapper=None,
    desc: str = "observe",
    extent: Extent | None = None,
) -> tuple[pd.DataFrame, int]:
    """One session's observations (OBS_COLUMNS less obs_id, landmark_id, is_spl) and its unreadable
    scans; the scans are cut by `mapper(fn, items, total=, desc=, chunksize=)` (a stage's `ctx.map`;
    None: in this process)."""
    if len(tracks) == 0:  # nothing to cut: no need to read the session's scans
        return empty_observations().drop(columns=["obs_id", "landmark_id", "is_spl"]), 0
    sensor_xyz = sensor_positions(scans)
    tasks = scan_tasks(scans, sensor_xyz, tracks, max_range, cut_margin, min_return_range, extent)
    scan_row, track_id, n_points, bad = [], [], [], 0
    results = (mapper or _in_process)(cut_scan, tasks, total=len(scans), desc=desc, chunksize=8)
    for i, (ids, counts, readable) in enumerate(results):
        bad += not readable
        scan_row.append(np.full(len(ids), i, dtype=np.int64))
        track_id.append(ids)
        n_points.append(counts)
    if not scan_row:
        return empty_observations().drop(columns=["obs_id", "landmark_id", "is_spl"]), bad
    row, tid = np.concatenate(scan_row), np.concatenate(track_id)
    pos = tracks.set_index("track_id").loc[tid, ["x", "y"]].to_numpy(np.float64)
    delta = pos - sensor_xyz[row, :2]
    obs = pd.DataFrame(
        {
            "session": scans["session"].to_numpy()[row] if len(row) else np.zeros(0, object),
            "utime": scans["utime"].to_numpy(np.int64)[row],
            "track_id": tid,
            "x": pos[:, 0],
            "y": pos[:, 1],
            "range": np.hypot(delta[:, 0], delta[:, 1]),
            "bearing": np.arctan2(delta[:, 1], delta[:, 0]),
            "n_points": np.concatenate(n_points).astype(np.int64),
        }
    )
    return obs.astype({"session": "object"}), bad


def empty_observations() -> pd.DataFrame:
    """A schema-correct observations table with no rows."""
    frame = pd.DataFrame({c: pd.Series(dtype="float64") for c in OBS_COLUMNS})
    return frame.astype(
        {
            "obs_id": "int64",
            "session": "object",
            "utime": "int64",
            "track_id": "int64",
            "landmark_id": "int64",
            "n_points": "int64",
            "is_spl": "bool",
        }
    )


def _in_process(fn, items, **_):
    return map(fn, items)
