"""Landmarks: training-session tracks matched in at least one test session.

A match is a mutual nearest pair of tracks (training session, one test session) within a
radius, made for each test session on its own. A landmark is a training-session track with a
match in one test session or more; `landmark_matches` records which track of which test
session it matched, so a landmark seen in January but not in August has queries in January
only.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

MATCH_COLUMNS = ["landmark_id", "session", "test_track_id", "distance"]


def mutual_nearest(a_xy: np.ndarray, b_xy: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j): b[j] is a[i]'s nearest, a[i] is b[j]'s nearest, and they are within `radius`."""
    if len(a_xy) == 0 or len(b_xy) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    d_ab, j = cKDTree(b_xy).query(a_xy)
    _, i_back = cKDTree(a_xy).query(b_xy)
    i = np.arange(len(a_xy))
    ok = (i_back[j] == i) & (d_ab <= radius)
    return i[ok], j[ok]


def match_landmarks(
    train: pd.DataFrame, tests: dict[str, pd.DataFrame], radius: float
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(landmarks, matches): one landmark per training track matched in any test session, numbered
    in training-track order, at the mean position of its tracks; one match row per (landmark,
    test session it was matched in), in test-session order."""
    train_xy = train[["x", "y"]].to_numpy(np.float64)
    pairs = {d: mutual_nearest(train_xy, t[["x", "y"]].to_numpy(np.float64), radius) for d, t in tests.items()}
    matched = np.zeros(len(train), bool)
    for i, _ in pairs.values():
        matched[i] = True
    landmark_of_row = np.cumsum(matched) - 1  # training-track row -> landmark id, where matched
    sum_xy, n_tracks = train_xy[matched].copy(), np.ones(int(matched.sum()))
    rows = []
    same_pole = np.ones(int(matched.sum()), bool)
    train_gt = train["gt_pole_id"].to_numpy(np.int64) if "gt_pole_id" in train.columns else None
    for date, (i, j) in pairs.items():
        test = tests[date]
        lm = landmark_of_row[i]
        test_xy = test[["x", "y"]].to_numpy(np.float64)[j]
        sum_xy[lm] += test_xy
        n_tracks[lm] += 1
        rows.append(
            pd.DataFrame(
                {
                    "landmark_id": lm.astype(np.int64),
                    "session": date,
                    "test_track_id": test["track_id"].to_numpy(np.int64)[j],
                    "distance": np.hypot(*(test_xy - train_xy[i]).T),
                }
            )
        )
        if train_gt is not None and "gt_pole_id" in test.columns:
            same_pole[lm] &= train_gt[i] == test["gt_pole_id"].to_numpy(np.int64)[j]
    a = train[matched]
    landmarks = pd.DataFrame(
        {
            "landmark_id": np.arange(len(a), dtype=np.int64),
            # The sum over the tracks first, then one division: with one test session this is
            # exactly (train + test) / 2, the two-session study's position to the last bit.
            "x": sum_xy[:, 0] / n_tracks,
            "y": sum_xy[:, 1] / n_tracks,
            "train_track_id": a["track_id"].to_numpy(np.int64),
            "test_sessions": (n_tracks - 1).astype(np.int64),
        }
    )
    if train_gt is not None and all("gt_pole_id" in t.columns for t in tests.values()):
        # The landmark's true pole where every matched track is that one true pole; -1 where not.
        gt = train_gt[matched]
        landmarks["gt_pole_id"] = np.where(same_pole & (gt >= 0), gt, -1)
    matches = pd.concat(rows, ignore_index=True) if rows else pd.DataFrame(columns=MATCH_COLUMNS)
    matches = matches.astype({"landmark_id": np.int64, "test_track_id": np.int64, "distance": np.float64})
    return landmarks, matches.sort_values(["landmark_id"], kind="stable").reset_index(drop=True)


def landmark_of_track(landmarks: pd.DataFrame, matches: pd.DataFrame) -> dict[int, int]:
    """track_id -> landmark_id for every session's tracks of each landmark."""
    return {
        **dict(zip(landmarks["train_track_id"].to_numpy(np.int64), landmarks["landmark_id"].to_numpy(np.int64))),
        **dict(zip(matches["test_track_id"].to_numpy(np.int64), matches["landmark_id"].to_numpy(np.int64))),
    }


def track_in_session(matches: pd.DataFrame, session: str) -> pd.Series:
    """landmark_id -> its track in `session` (landmarks matched there only)."""
    mine = matches[matches["session"] == session]
    return pd.Series(mine["test_track_id"].to_numpy(np.int64), index=mine["landmark_id"].to_numpy(np.int64))
