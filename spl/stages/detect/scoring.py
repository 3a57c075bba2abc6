"""Score detections against a pole map: the twin's `poles_gt.csv` or, on real data, a map file.

Two views, both 1:1 (optimal assignment, `scipy.optimize.linear_sum_assignment`) within a
match radius:

- per local map: each map's detections against the reference poles inside its extent (a
  disc of `max_range`, or Polex's square; spl/geometry/extent.py); range bins by the pole's range
  from that sensor. Occlusion counts against recall here, so this is the pessimistic, per-observation view.
- merged map: a session's detections clustered (`merge_radius`, single linkage) into one
  pole map, kept where at least `min_support` local maps saw the pole, against the poles
  the session's route passes within `max_range` (the extent's inscribed radius: a pole that
  close is inside some local map); range bins by that closest approach.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from spl.geometry.extent import Extent
from spl.poles.pole_map import match, single_linkage

RANGE_BINS = (0.0, 5.0, 10.0, 20.0, 30.0)
MATCH_RADII = (0.5, 1.0)


def merge_detections(
    det: pd.DataFrame, merge_radius: float = 0.5, min_support: int = 2, min_score: float = 0.5
) -> pd.DataFrame:
    """One session's detections clustered into a pole map: x, y (score-weighted), radius
    (median), support (local maps that saw it), z_min, z_max, score (mean). Kept where at
    least `min_support` maps saw it with a mean score of at least `min_score`: evidence a
    single map cannot give (a crown seen edge-on) accumulates over the session."""
    cols = ["x", "y", "radius", "support", "z_min", "z_max", "score"]
    if len(det) == 0:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in cols})
    xy = det[["x", "y"]].to_numpy()
    cluster = single_linkage(xy, merge_radius)
    w = det["score"].to_numpy()
    frame = det.assign(cluster=cluster, wx=xy[:, 0] * w, wy=xy[:, 1] * w, w=w)
    g = frame.groupby("cluster")
    merged = pd.DataFrame(
        {
            "x": g["wx"].sum() / g["w"].sum(),
            "y": g["wy"].sum() / g["w"].sum(),
            "radius": g["radius"].median(),
            "support": g["utime"].nunique(),
            "z_min": g["z_min"].min(),
            "z_max": g["z_max"].max(),
            "score": g["score"].mean(),
        }
    ).reset_index(drop=True)
    return merged[(merged["support"] >= min_support) & (merged["score"] >= min_score)].reset_index(drop=True)


def _prf(tp: int, n_det: int, n_ref: int) -> dict[str, float]:
    precision = tp / n_det if n_det else np.nan
    recall = tp / n_ref if n_ref else np.nan
    f1 = 2 * precision * recall / (precision + recall) if n_det and n_ref and (precision + recall) else np.nan
    return {"tp": tp, "n_det": n_det, "n_ref": n_ref, "precision": precision, "recall": recall, "f1": f1}


def _range_bin(r: np.ndarray) -> pd.Categorical:
    labels = [f"{int(a)}-{int(b)} m" for a, b in zip(RANGE_BINS[:-1], RANGE_BINS[1:])]
    return pd.cut(r, RANGE_BINS, labels=labels, include_lowest=True)


def score_merged(
    det: pd.DataFrame,
    poles: pd.DataFrame,
    route_xy: np.ndarray,
    max_range: float = 30.0,
    merge_radius: float = 0.5,
    min_support: int = 2,
    min_score: float = 0.5,
) -> dict[str, pd.DataFrame]:
    """Merged-map scores of one session: summary / by_type / by_range tables and matches."""
    merged = merge_detections(det, merge_radius, min_support, min_score)
    approach = (
        cKDTree(route_xy).query(poles[["x", "y"]].to_numpy())[0] if len(route_xy) else np.full(len(poles), np.inf)
    )
    ref = poles.assign(approach=approach)
    ref = ref[ref["approach"] <= max_range].reset_index(drop=True)
    rows, by_type, by_range, matches = [], [], [], []
    for radius in MATCH_RADII:
        di, ri = match(merged[["x", "y"]].to_numpy(), ref[["x", "y"]].to_numpy(), radius)
        rows.append({"match_radius": radius, **_prf(len(di), len(merged), len(ref))})
        hit = np.zeros(len(ref), bool)
        hit[ri] = True
        ref_bins = _range_bin(ref["approach"].to_numpy())
        for kind, group in ref.assign(hit=hit).groupby("type"):
            by_type.append({"match_radius": radius, "type": kind, "n_ref": len(group), "recall": group["hit"].mean()})
        det_hit = np.zeros(len(merged), bool)
        det_hit[di] = True
        # A merged pole's range bin is that of its closest approach to the route.
        det_approach = cKDTree(route_xy).query(merged[["x", "y"]].to_numpy())[0] if len(merged) else np.zeros(0)
        det_bins = _range_bin(det_approach)
        for label in ref_bins.categories:
            in_ref, in_det = ref_bins == label, det_bins == label
            by_range.append(
                {
                    "match_radius": radius,
                    "range_bin": label,
                    **_prf(int(hit[in_ref].sum()), int(in_det.sum()), int(in_ref.sum())),
                }
            )
        if radius == max(MATCH_RADII):
            matches.append(
                pd.DataFrame(
                    {
                        "pole_id": ref["pole_id"].to_numpy()[ri],
                        "type": ref["type"].to_numpy()[ri],
                        "approach": ref["approach"].to_numpy()[ri],
                        "centre_error": np.hypot(
                            *(merged[["x", "y"]].to_numpy()[di] - ref[["x", "y"]].to_numpy()[ri]).T
                        ),
                        "radius_est": merged["radius"].to_numpy()[di],
                        "radius_ref": ref["radius"].to_numpy()[ri],
                    }
                )
            )
            state = np.where(det_hit, "true positive", "false positive")
            merged = merged.assign(state=state, approach=det_approach)
            ref = ref.assign(state=np.where(hit, "found", "missed"))
    m = matches[0]
    m["radius_error"] = (m["radius_est"] - m["radius_ref"]).abs()
    return {
        "summary": pd.DataFrame(rows),
        "by_type": pd.DataFrame(by_type),
        "by_range": pd.DataFrame(by_range),
        "matches": m,
        "merged": merged,
        "reference": ref,
    }


def score_local_maps(
    det: pd.DataFrame, poles: pd.DataFrame, sensors: pd.DataFrame, extent: Extent, radius: float = 1.0
) -> pd.DataFrame:
    """Per-local-map scores by range bin (utime, x, y, yaw of each map's reference scan from
    `sensors`; reference poles inside its `extent`); occlusion included."""
    tree = cKDTree(poles[["x", "y"]].to_numpy())
    pole_xy = poles[["x", "y"]].to_numpy()
    by_utime = {utime: group[["x", "y"]].to_numpy() for utime, group in det.groupby("utime")}
    # Arrays per map, one table at the end: a table per map cost more than the matching.
    ref_range, ref_hit, det_range = [np.zeros(0)], [np.zeros(0, bool)], [np.zeros(0)]
    for utime, sx, sy, yaw in sensors[["utime", "x", "y", "yaw"]].itertuples(index=False):
        det_xy = by_utime.get(utime, np.zeros((0, 2)))
        near = np.array(tree.query_ball_point([sx, sy], extent.reach), dtype=np.int64)
        if extent.kind == "square":  # a disc is the query itself
            near = near[extent.contains(pole_xy[near, 0] - sx, pole_xy[near, 1] - sy, yaw)]
        _, ri = match(det_xy, pole_xy[near], radius)
        ref_range.append(np.hypot(pole_xy[near, 0] - sx, pole_xy[near, 1] - sy))
        det_range.append(np.hypot(det_xy[:, 0] - sx, det_xy[:, 1] - sy))
        ref_hit.append(np.isin(np.arange(len(near)), ri))
    ref_bins, det_bins = _range_bin(np.concatenate(ref_range)), _range_bin(np.concatenate(det_range))
    ref_hit = np.concatenate(ref_hit)
    out = []
    for label in ref_bins.categories:
        in_ref = np.asarray(ref_bins == label)
        tp, n_det = int(ref_hit[in_ref].sum()), int(np.asarray(det_bins == label).sum())
        out.append({"range_bin": label, **_prf(tp, n_det, int(in_ref.sum()))})
    return pd.DataFrame(out)
