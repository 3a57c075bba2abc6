"""One scan's observations, imaged or described: the scan's points in W about its own position,
the observations grouped by the scan they were made from, and the pool task that images them.

04_pole_image maps `image_scan` over every scan with observations; 07_range_sweep images its
rendered scans with `image_cloud`; the point descriptors (spl/descriptors/points.py) read the
same points with `scan_points_world`, so every method sees the cut 04 imaged.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from spl.config import PoleImageConfig
from spl.datasets.nclt import read_scan
from spl.errors import InputFormatError, ScanFormatError
from spl.geometry import frames
from spl.poles.imaging import PoleImageBatch, lowest_points, pole_images
from spl.stages import DECODE


@dataclass
class ImageTask:
    """One scan and the observations to image from it (picklable: one pool task)."""

    path: str
    pose: np.ndarray  # (6,) x, y, z, roll, pitch, yaw of the scan (scans.parquet)
    centres: np.ndarray  # (K, 2) pole centres in W
    theta0: np.ndarray  # (K,) reference directions (rad)
    ground: np.ndarray | None  # (K,) ground levels; None: "lowest" / "scan" modes find them here
    params: PoleImageConfig
    min_return_range: float
    mode: str = "image"  # image: with `ground` | scan: ground = own lowest point | lowest: no images


def scan_points_world(path: str, pose: np.ndarray, min_return_range: float) -> np.ndarray:
    """(N, 3) float32 points of one scan in W relative to the scan's position pose[:3], robot returns dropped."""
    return world_points(read_scan(path).xyz, pose, min_return_range)


def world_points(body: np.ndarray, pose: np.ndarray, min_return_range: float) -> np.ndarray:
    """(N, 3) float32 points in W relative to pose[:3] of float32 body-frame returns, robot returns dropped."""
    keep = ~frames.robot_returns(body, min_return_range)
    # float32 about the scan's own position: +-100 m at 10 um, 500x finer than the data's 5 mm
    # grid, and 6x faster than transforming the strided float32 view in float64.
    rot = frames.body_to_world_matrix(pose[:3], pose[3:])[:3, :3].astype(np.float32)
    return frames.transform(body[keep], rot)


def image_scan(task: ImageTask) -> tuple[PoleImageBatch | None, np.ndarray | None, int]:
    """(images or None, the ground levels used or the lowest points found, 1 if the scan is unreadable)."""
    try:
        points = scan_points_world(task.path, task.pose, task.min_return_range)
    except (ScanFormatError, OSError):
        return None, None, 1
    return (*image_cloud(points, task), 0)


def image_cloud(points: np.ndarray, task: ImageTask) -> tuple[PoleImageBatch | None, np.ndarray]:
    """(images or None, the ground levels used or the lowest points found) of one scan's points
    (`world_points`); `task.path` is not read."""
    origin = task.pose[:3]  # images do not change when the scan and the poles move together
    centres = task.centres - origin[:2]
    if task.mode in ("lowest", "scan"):
        low = lowest_points(points, centres, task.params.radius)[0] + origin[2]
        if task.mode == "lowest":
            return None, low
        ground = np.where(np.isfinite(low), low, origin[2])  # no point: nothing to image anyway
    else:
        ground = task.ground
    return pole_images(points, centres, ground - origin[2], task.theta0, task.params), ground


def scan_groups(obs: pd.DataFrame, scans: pd.DataFrame, obs_path: Path) -> tuple[pd.DataFrame, list[np.ndarray]]:
    """(one scans row per distinct (session, utime) of `obs`, in order of appearance; its observation rows)."""
    if obs.empty:
        return scans.iloc[:0], []
    keys = obs[["session", "utime"]].astype({"utime": "int64"})
    codes, uniques = pd.MultiIndex.from_frame(keys).factorize()
    index = pd.MultiIndex.from_frame(scans[["session", "utime"]].astype({"utime": "int64"}))
    where = index.get_indexer(uniques)
    if (where < 0).any():
        g = int(np.argmax(where < 0))
        row = int(np.argmax(codes == g))
        raise InputFormatError(
            f"{obs_path}: row {row}: no scan ({uniques[g][0]}, utime {uniques[g][1]}) in "
            f"{DECODE.name}/scans.parquet; re-run the earlier stages of this run"
        )
    order = np.argsort(codes, kind="stable")
    bounds = np.cumsum(np.bincount(codes, minlength=len(uniques)))[:-1]
    return scans.iloc[where].reset_index(drop=True), np.split(order, bounds)
