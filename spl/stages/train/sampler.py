"""The training set (training-session observations grouped by track) and its epochs of batches."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd


@dataclasses.dataclass
class TrainingSet:
    """Training-session observations grouped by track: rows into images.npy and class labels."""

    rows: np.ndarray  # (M,) row of each usable observation in observations / images
    labels: np.ndarray  # (M,) class index 0..n_classes-1 (one class per track)
    starts: np.ndarray  # (n_classes + 1,) rows[starts[c]:starts[c+1]] belong to class c
    track_ids: np.ndarray  # (n_classes,) the track id of each class

    @property
    def n_classes(self) -> int:
        return len(self.track_ids)


def training_set(
    observations: pd.DataFrame, session: str, min_observations: int, tracks: np.ndarray | None = None
) -> TrainingSet:
    """Tracks of `session` (of `tracks`, when given) with at least `min_observations` observations
    from distinct scans; rows index the whole observations table (= images.npy)."""
    obs = observations.reset_index(drop=True)
    train = obs[obs["session"] == session]
    if tracks is not None:
        train = train[train["track_id"].isin(tracks)]
    scans_per_track = train.groupby("track_id")["utime"].nunique()
    keep = np.sort(scans_per_track.index[scans_per_track >= min_observations].to_numpy())
    train = train[train["track_id"].isin(keep)]
    # One observation per (track, scan): two views of a pair must come from different scans.
    train = train.drop_duplicates(["track_id", "utime"]).sort_values(["track_id", "utime"], kind="stable")
    labels = np.searchsorted(keep, train["track_id"].to_numpy())
    starts = np.searchsorted(labels, np.arange(len(keep) + 1))
    return TrainingSet(train.index.to_numpy(), labels, starts, keep)


def epoch_batches(ts: TrainingSet, batch_tracks: int, rng: np.random.Generator, views: int = 2) -> list[np.ndarray]:
    """One epoch: every class once, in batches of B classes x `views` observations.

    Returns a list of (views B,) positions into ts.rows / ts.labels: the B first views, then the
    B second views, and so on. Two views are always distinct observations; with more views, a
    class with fewer observations than views repeats some (in a random order, each at most once
    more than the others), which augmentation then tells apart.
    """
    if views > 2:
        return _many_view_batches(ts, batch_tracks, rng, views)
    order = rng.permutation(ts.n_classes)
    batches = []
    for start in range(0, len(order), batch_tracks):
        classes = order[start : start + batch_tracks]
        if len(classes) < 2:
            continue  # a lone track has no negative
        size = ts.starts[classes + 1] - ts.starts[classes]
        first = rng.integers(0, size)
        second = (first + rng.integers(1, size)) % size  # a different observation
        a, b = ts.starts[classes] + first, ts.starts[classes] + second
        batches.append(np.concatenate([a, b]))
    return batches


def _many_view_batches(ts: TrainingSet, batch_tracks: int, rng: np.random.Generator, views: int) -> list[np.ndarray]:
    """`epoch_batches` for more than two views: a random order of each class's observations,
    cycled to `views` entries."""
    order = rng.permutation(ts.n_classes)
    batches = []
    for start in range(0, len(order), batch_tracks):
        classes = order[start : start + batch_tracks]
        if len(classes) < 2:
            continue
        size = ts.starts[classes + 1] - ts.starts[classes]
        keys = rng.random((len(classes), int(size.max())))
        keys[np.arange(keys.shape[1])[None, :] >= size[:, None]] = np.inf  # past a class's end: last
        shuffled = np.argsort(keys, axis=1)
        picks = np.take_along_axis(shuffled, np.arange(views)[None, :] % size[:, None], axis=1)  # (B, views)
        batches.append((ts.starts[classes][:, None] + picks).T.ravel())
    return batches
