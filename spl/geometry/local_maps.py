"""Local maps: runs of consecutive scans over `detect.window_m` of travel, as points in W."""

from __future__ import annotations

import numpy as np
import pandas as pd

from spl.datasets.nclt import read_scan
from spl.errors import ScanFormatError
from spl.geometry import frames


def local_maps(scans: pd.DataFrame, window_m: float, max_scans: int) -> list[np.ndarray]:
    """Split one session's scans (in time order) into runs of `window_m` travel: row indices."""
    step = np.hypot(np.diff(scans["x"].to_numpy()), np.diff(scans["y"].to_numpy()))
    travelled = np.concatenate([[0.0], np.cumsum(step)])
    maps, start = [], 0
    for i in range(1, len(scans) + 1):
        if i == len(scans) or travelled[i] - travelled[start] >= window_m or i - start >= max_scans:
            maps.append(np.arange(start, i))
            start = i
    return maps


def reference_scan(rows: pd.DataFrame) -> pd.Series:
    """The middle scan of a local map: its detections carry this scan's utime and range."""
    return rows.iloc[len(rows) // 2]


def load_local_map(rows: pd.DataFrame, min_return_range: float) -> tuple[np.ndarray, np.ndarray, int]:
    """(points (N, 3) in W, each point's sensor origin (N, 3) in W, unreadable scans) of one local map."""
    points, sensors, bad = [], [], 0
    for row in rows.itertuples(index=False):
        try:
            scan = read_scan(row.path)
        except (ScanFormatError, OSError):
            bad += 1
            continue
        xyz, rpy = np.array([row.x, row.y, row.z]), np.array([row.roll, row.pitch, row.yaw])
        m = frames.body_to_world_matrix(xyz, rpy)
        body = scan.xyz.astype(np.float64)
        world = frames.transform(body[~frames.robot_returns(body, min_return_range)], m[:3, :3], m[:3, 3])
        origin = frames.sensor_positions(xyz, rpy)[0]
        points.append(world)
        sensors.append(np.broadcast_to(origin, (len(world), 3)))
    if not points:
        return np.zeros((0, 3)), np.zeros((0, 3)), bad
    return np.concatenate(points), np.concatenate(sensors), bad
