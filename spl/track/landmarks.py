"""Landmarks: poles tracked in both sessions (mutual nearest train/test tracks within a radius)."""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

LANDMARK_COLUMNS = ["landmark_id", "x", "y", "train_track_id", "test_track_id"]


def mutual_nearest(a_xy: np.ndarray, b_xy: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j): b[j] is a[i]'s nearest, a[i] is b[j]'s nearest, and they are within `radius`."""
    if len(a_xy) == 0 or len(b_xy) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    d_ab, j = cKDTree(b_xy).query(a_xy)
    _, i_back = cKDTree(a_xy).query(b_xy)
    i = np.arange(len(a_xy))
    ok = (i_back[j] == i) & (d_ab <= radius)
    return i[ok], j[ok]


def match_landmarks(train: pd.DataFrame, test: pd.DataFrame, radius: float) -> pd.DataFrame:
    """One row per common landmark, numbered in train-track order; position = mean of both tracks."""
    i, j = mutual_nearest(train[["x", "y"]].to_numpy(np.float64), test[["x", "y"]].to_numpy(np.float64), radius)
    a, b = train.iloc[i], test.iloc[j]
    frame = pd.DataFrame(
        {
            "landmark_id": np.arange(len(i), dtype=np.int64),
            "x": (a["x"].to_numpy() + b["x"].to_numpy()) / 2,
            "y": (a["y"].to_numpy() + b["y"].to_numpy()) / 2,
            "train_track_id": a["track_id"].to_numpy(np.int64),
            "test_track_id": b["track_id"].to_numpy(np.int64),
        }
    )
    if "gt_pole_id" in train.columns and "gt_pole_id" in test.columns:
        # The landmark's true pole where both tracks are the same true pole; -1 where not.
        ga, gb = a["gt_pole_id"].to_numpy(np.int64), b["gt_pole_id"].to_numpy(np.int64)
        frame["gt_pole_id"] = np.where((ga == gb) & (ga >= 0), ga, -1)
    return frame


def landmark_of_track(landmarks: pd.DataFrame) -> dict[int, int]:
    """track_id -> landmark_id for both sessions' tracks of each landmark."""
    ids = landmarks["landmark_id"].to_numpy(np.int64)
    return {
        **dict(zip(landmarks["train_track_id"].to_numpy(np.int64), ids)),
        **dict(zip(landmarks["test_track_id"].to_numpy(np.int64), ids)),
    }
