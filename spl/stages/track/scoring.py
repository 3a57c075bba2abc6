"""Tracking scores against the twin's true poles (poles_gt.csv).

A detection's true pole is the nearest pole present in its session within `gt_radius`
(-1: none, e.g. a tree trunk). Over the detections of one session:

- purity: share of the detections in tracks that belong to their track's dominant label
  (-1 counts as a label, so a track mixing a pole with a trunk is impure);
- completeness: share of a true pole's detections in its dominant track (detections left
  out of every track count against it), over all true poles' detections;
- identity switches: a true pole's consecutive (in time) tracked detections in different tracks;
- fragmentation: tracks beyond the first that hold detections of one true pole, summed.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree


def true_pole_of(xy: np.ndarray, poles: pd.DataFrame, radius: float) -> np.ndarray:
    """pole_id of the nearest pole within `radius` of each point; -1 where none is."""
    if len(xy) == 0 or len(poles) == 0:
        return np.full(len(xy), -1, dtype=np.int64)
    dist, k = cKDTree(poles[["x", "y"]].to_numpy(np.float64)).query(xy, distance_upper_bound=radius)
    ids = poles["pole_id"].to_numpy(np.int64)
    return np.where(np.isfinite(dist), ids[np.minimum(k, len(ids) - 1)], -1)


def dominant(labels: np.ndarray, groups: np.ndarray) -> pd.DataFrame:
    """Per group: its most frequent label (ties: the smallest), that label's count and the group size."""
    frame = pd.DataFrame({"group": groups, "label": labels})
    counts = frame.groupby(["group", "label"]).size().rename("count").reset_index()
    counts = counts.sort_values(["group", "count", "label"], ascending=[True, False, True])
    top = counts.drop_duplicates("group").set_index("group")
    top["size"] = frame.groupby("group").size()
    return top


def score_tracks(labels: np.ndarray, track_id: np.ndarray, utime: np.ndarray) -> dict[str, float]:
    """Purity, completeness, identity switches and fragmentation of one session's tracking."""
    labels, track_id, utime = (np.asarray(a, dtype=np.int64) for a in (labels, track_id, utime))
    tracked = track_id >= 0
    on_pole = labels >= 0
    by_track = dominant(labels[tracked], track_id[tracked]) if tracked.any() else None
    by_pole = dominant(track_id[on_pole & tracked], labels[on_pole & tracked]) if (on_pole & tracked).any() else None
    pole_sizes = pd.Series(labels[on_pole]).value_counts()
    # Identity switches: a true pole's tracked detections in time order, changes of track.
    seq = pd.DataFrame({"pole": labels, "track": track_id, "t": utime})[on_pole & tracked].sort_values(["pole", "t"])
    same_pole = seq["pole"].to_numpy()[1:] == seq["pole"].to_numpy()[:-1]
    switches = int(np.sum(same_pole & (seq["track"].to_numpy()[1:] != seq["track"].to_numpy()[:-1])))
    tracks_per_pole = seq.groupby("pole")["track"].nunique()
    return {
        "detections": int(len(labels)),
        "detections_on_poles": int(on_pole.sum()),
        "detections_tracked": int(tracked.sum()),
        "tracks": int(by_track.shape[0]) if by_track is not None else 0,
        "false_tracks": int((by_track["label"] < 0).sum()) if by_track is not None else 0,
        "true_poles_detected": int(len(pole_sizes)),
        "true_poles_tracked": int(len(tracks_per_pole)),
        "purity": float(by_track["count"].sum() / by_track["size"].sum()) if by_track is not None else np.nan,
        "purity_min": float((by_track["count"] / by_track["size"]).min()) if by_track is not None else np.nan,
        "completeness": float(by_pole["count"].sum() / pole_sizes.sum()) if by_pole is not None else np.nan,
        "id_switches": switches,
        "fragmentation": int((tracks_per_pole - 1).sum()),
        "fragmented_poles": int((tracks_per_pole > 1).sum()),
    }
