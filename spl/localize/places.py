"""Where the robot localises: places along a test session's route and the poles it observes there.

A place is a test-session scan, one every `localize.stride_m` of travelled distance (the first scan
of the session, then the first scan at least `stride_m` further along the route than the last
place). The poles observed there are 03_track's observations of that scan and of the
`localize.window - 1` scans before it (one per track: the nearest observation), every one, whether
or not its track was matched to a landmark: a real robot cannot tell which of its poles the map
holds. Their positions are put into the place's robot frame with the poses 01_decode gives every
scan (for the earlier scans of a window: perfect odometry), so the pose to recover is the scan's.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

PLACE_COLUMNS = ["place", "session", "utime", "x", "y", "yaw", "route_m"]


def places(scans: pd.DataFrame, session: str, stride_m: float) -> pd.DataFrame:
    """One row per place of `session` (PLACE_COLUMNS; `route_m` the distance travelled to it)."""
    mine = scans[scans["session"] == session].sort_values("utime", kind="stable")
    if mine.empty:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in PLACE_COLUMNS})
    xy = mine[["x", "y"]].to_numpy(np.float64)
    route = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    picked, last = [], -np.inf
    for index, travelled in enumerate(route):  # one pass over the scans' distances, not their points
        if travelled - last >= stride_m or not picked:
            picked.append(index)
            last = travelled
    chosen = mine.iloc[picked]
    return pd.DataFrame(
        {
            "place": np.arange(len(chosen), dtype=np.int64),
            "session": session,
            "utime": chosen["utime"].to_numpy(np.int64),
            "x": chosen["x"].to_numpy(np.float64),
            "y": chosen["y"].to_numpy(np.float64),
            "yaw": chosen["yaw"].to_numpy(np.float64),
            "route_m": route[picked],
        }
    )


def observed_poles(
    places_frame: pd.DataFrame, scans: pd.DataFrame, observations: pd.DataFrame, window: int
) -> pd.DataFrame:
    """Every place's observed poles: its observations' columns plus `place`, `row` (the observation's
    row: its image and embedding) and `rx`, `ry` (the pole in the place's robot frame)."""
    obs = observations.reset_index(drop=True).assign(row=lambda f: np.arange(len(f), dtype=np.int64))
    blocks = []
    for session, mine in places_frame.groupby("session", sort=False):
        times = np.sort(scans.loc[scans["session"] == session, "utime"].to_numpy(np.int64))
        position = np.searchsorted(times, mine["utime"].to_numpy(np.int64))
        first = times[np.maximum(position - (window - 1), 0)]  # the window's earliest scan
        seen = obs[obs["session"] == session]
        for place, start, end, x, y, yaw in zip(
            mine["place"], first, mine["utime"], mine["x"], mine["y"], mine["yaw"], strict=True
        ):
            held = seen[(seen["utime"] >= start) & (seen["utime"] <= end)]
            held = held.sort_values(["track_id", "range", "obs_id"], kind="stable").drop_duplicates("track_id")
            c, s = np.cos(yaw), np.sin(yaw)
            dx, dy = held["x"].to_numpy() - x, held["y"].to_numpy() - y
            blocks.append(held.assign(place=int(place), rx=c * dx + s * dy, ry=-s * dx + c * dy))
    if not blocks:
        return obs.iloc[:0].assign(place=pd.Series(dtype="int64"), rx=pd.Series(dtype=float), ry=pd.Series(dtype=float))
    return pd.concat(blocks, ignore_index=True).sort_values(["session", "place", "obs_id"], kind="stable")
