"""04_pole_image stage: ground levels, one pool task per scan, images streamed into images.npy.

Every observation is imaged from its own scan: the scans are the tasks of the process pool,
each decoded once per pass, and all of a scan's observations are imaged together
(`imaging.pole_images`). Results stream, in order, into `images.npy` (`NpyRowWriter`: written
through the file, not mapped) under a temporary name, renamed when complete.

The pole's ground level (`image.ground`), which the source leaves open:

- `track` (default): one level per track (session, track_id), shared by all of its images so
  they are comparable: the `ground_quantile` quantile of its observations' lowest points within
  `radius`. Close observations see the ground around the pole; far ones (the HDL-32E's
  lowest beams reach the ground 5.5 m from the sensor) see the pole from ~0.1-0.8 m up, so
  a low quantile follows the close ones, and a stray low return in one scan does not decide.
  Costs a first pass over the scans (decode + lowest point per observation, no images).
- `scan`: the observation's own lowest point within `radius` (one pass; drifts with range).
- `sensor`: the ground under the robot (the body origin, scans.parquet z; one pass; off by the
  slope times the range on sloping ground).
A track whose observations have no point at all falls back to the ground under the robot.
Measured on the quick twin against its true pole bases (13,816 landmark observations): track
within 10 cm for 94 % (median -3.5 cm, 95th percentile of |error| 14 cm), scan 74 % (37 cm),
sensor 36 % (1.2 m).
Returns within `min_return_range` of the sensor (the robot itself) are dropped first.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from spl.errors import InputFormatError
from spl.poles.scan_images import ImageTask, image_scan, scan_groups
from spl.runs import catalog
from spl.runs.atomic import NpyRowWriter, atomic_path, write_parquet
from spl.runs.pipeline import StageContext, StageOutput
from spl.stages import TRACK

STATS_COLUMNS = ["obs_id", "occupied_cells", "points_used", "ground_z"]
REQUIRED = ["obs_id", "session", "utime", "track_id", "x", "y", "bearing"]


# --------------------------------------------------------------------------- inputs


def read_observations(path: Path) -> pd.DataFrame:
    """The observations table, checked: required columns present, centres and bearings finite."""
    obs = pd.read_parquet(path)
    missing = [c for c in REQUIRED if c not in obs.columns]
    if missing:
        raise InputFormatError(f"{path}: missing column(s) {', '.join(missing)} (expected {', '.join(REQUIRED)})")
    for col in ("x", "y", "bearing"):
        values = pd.to_numeric(obs[col], errors="coerce").to_numpy(dtype=np.float64)
        bad = ~np.isfinite(values)
        if bad.any():
            row = int(np.argmax(bad))
            raise InputFormatError(
                f"{path}: row {row} (obs_id {obs['obs_id'].iloc[row]}): column '{col}' is "
                f"{obs[col].iloc[row]!r}, expected a finite number"
            )
    return obs.reset_index(drop=True)


def _tasks(rows: pd.DataFrame, groups: list[np.ndarray], centres, theta0, ground, params, min_return_range, mode):
    poses = rows[["x", "y", "z", "roll", "pitch", "yaw"]].to_numpy(np.float64)
    for path, pose, idx in zip(rows["path"], poses, groups):
        yield ImageTask(
            path,
            pose,
            centres[idx],
            theta0[idx],
            None if ground is None else ground[idx],
            params,
            min_return_range,
            mode,
        )


def ground_levels(obs: pd.DataFrame, lowest: np.ndarray, fallback: np.ndarray, quantile: float) -> np.ndarray:
    """(N,) ground level per observation: a quantile of its track's lowest points, else `fallback`."""
    frame = pd.DataFrame({"session": obs["session"].to_numpy(), "track": obs["track_id"].to_numpy(), "low": lowest})
    per_track = frame.groupby(["session", "track"], sort=False)["low"].transform("quantile", quantile)
    level = per_track.to_numpy(dtype=np.float64)
    return np.where(np.isfinite(level), level, fallback)


# --------------------------------------------------------------------------- the stage


@dataclass
class ImagePlan:
    """What the passes over the scans share: the scans, their observations and per-observation inputs."""

    obs: pd.DataFrame
    rows: pd.DataFrame  # one scans.parquet row per scan to read
    groups: list[np.ndarray]  # observation rows of each scan
    centres: np.ndarray  # (N, 2)
    theta0: np.ndarray  # (N,)
    sensor_ground: np.ndarray  # (N,) ground under the robot of each observation's scan
    unreadable: np.ndarray  # (scans,) 1 where a pass could not read the scan

    def pool(self, ctx: StageContext, ground: np.ndarray | None, mode: str, desc: str):
        config = ctx.config
        tasks = _tasks(
            self.rows, self.groups, self.centres, self.theta0, ground, config.image, config.robot.min_return_range, mode
        )
        return ctx.map(image_scan, tasks, total=len(self.groups), desc=desc, chunksize=4)


def estimate_bytes(ctx: StageContext) -> int:
    """images.npy (one byte per cell of every observation's image) and image_stats.parquet."""
    import pyarrow.parquet as pq

    rows = pq.ParquetFile(ctx.input(TRACK, "observations.parquet")).metadata.num_rows
    return rows * (ctx.config.image.rows * ctx.config.image.cols + len(STATS_COLUMNS) * 8)


def compute(ctx: StageContext) -> StageOutput:
    """Image every observation of 03_track into `images.npy` and `image_stats.parquet`."""
    obs_path = ctx.input(TRACK, "observations.parquet")
    plan = _plan(ctx, read_observations(obs_path), obs_path)
    ground = _track_ground(ctx, plan) if ctx.config.image.ground == "track" else None
    used, occupied, ground = _write_images(ctx, plan, ground)
    stats = pd.DataFrame(
        {
            "obs_id": plan.obs["obs_id"].to_numpy(dtype=np.int64),
            "occupied_cells": occupied,
            "points_used": used,
            "ground_z": ground.astype(np.float64),
        }
    )
    write_parquet(ctx.output("image_stats.parquet"), stats[STATS_COLUMNS])
    counts, skipped = {}, {}
    session_of_group = plan.rows["session"].to_numpy()
    for date in ctx.config.data.sessions:
        mine = (plan.obs["session"] == date).to_numpy()
        counts[date] = {
            "images": int(mine.sum()),
            "empty_images": int((mine & (occupied == 0)).sum()),
            "scans": int((session_of_group == date).sum()),
        }
        bad = int(plan.unreadable[session_of_group == date].sum())
        skipped[date] = {"unreadable scan file (images left empty)": bad} if bad else {}
    return StageOutput(counts=counts, skipped={"counts": skipped})


def _plan(ctx: StageContext, obs: pd.DataFrame, obs_path: Path) -> ImagePlan:
    n = len(obs)
    rows, groups = scan_groups(obs, catalog.scans(ctx.run), obs_path)
    # theta = 0 towards the sensor: the direction from the pole back along the bearing.
    theta0 = obs["bearing"].to_numpy(np.float64) + np.pi if ctx.config.image.theta_ref == "sensor" else np.zeros(n)
    sensor_ground = np.empty(n)
    for i, idx in enumerate(groups):
        sensor_ground[idx] = rows["z"].iat[i]
    return ImagePlan(
        obs,
        rows,
        groups,
        obs[["x", "y"]].to_numpy(np.float64),
        theta0,
        sensor_ground,
        np.zeros(len(groups), dtype=np.int64),
    )


def _track_ground(ctx: StageContext, plan: ImagePlan) -> np.ndarray:
    """A first pass over the scans: every observation's lowest point, then each track's level."""
    lowest = np.full(len(plan.obs), np.nan)
    for i, (_, low, bad) in enumerate(plan.pool(ctx, None, "lowest", "image: ground")):
        plan.unreadable[i] |= bad
        if low is not None:
            lowest[plan.groups[i]] = low
    return ground_levels(plan.obs, lowest, plan.sensor_ground, ctx.config.image.ground_quantile)


def _write_images(ctx: StageContext, plan: ImagePlan, ground: np.ndarray | None):
    """The imaging pass, streamed into images.npy: (points used, occupied cells, ground levels)."""
    params, n = ctx.config.image, len(plan.obs)
    mode = "scan" if params.ground == "scan" else "image"
    if ground is None:
        ground = plan.sensor_ground.copy() if params.ground != "scan" else np.full(n, np.nan)
    used = np.zeros(n, dtype=np.int64)
    occupied = np.zeros(n, dtype=np.int64)
    shape = (n, params.rows, params.cols)
    with atomic_path(ctx.output("images.npy")) as tmp, NpyRowWriter(tmp, shape, np.uint8) as images:
        for i, (batch, used_ground, bad) in enumerate(
            plan.pool(ctx, None if mode == "scan" else ground, mode, "image")
        ):
            plan.unreadable[i] |= bad
            if batch is None:
                continue  # rows never written read as zeros: an unreadable scan's images stay empty (counted)
            idx = plan.groups[i]
            ground[idx] = used_ground
            images.write(idx, batch.images)
            used[idx], occupied[idx] = batch.points_used, batch.occupied_cells
    ground = np.where(np.isfinite(ground), ground, plan.sensor_ground)  # scan mode, unreadable scans
    return used, occupied, ground
