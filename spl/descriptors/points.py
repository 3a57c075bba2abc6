"""Descriptors made from an observation's points rather than its Pole-Image (`reads = "points"`:
`fpfh`, and any such descriptor a user registers).

06_range_analysis (and 08_localize) ask for the descriptors of the observation rows their draws use;
the first request for a row reads that row's scan (as 04_pole_image does: one pool task per scan, every
observation of the scan at once), cuts the Pole-Image's neighbourhood about the pole centre at
the ground level 04 used (`image_stats.parquet` ground_z), describes it, and keeps it for the
rest of the stage. A scan that cannot be read leaves its observations' descriptors zero, like
its empty images, and is counted (`unreadable_scans`). `start(rows)` sets the pool to work on rows
and returns at once: the stage ranks the other methods while the workers read the scans.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from spl.compute import parallel
from spl.descriptors.base import Descriptor, PointBatch
from spl.errors import ScanFormatError
from spl.poles.imaging import neighbours
from spl.poles.scan_images import scan_groups, scan_points_world
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.stages import TRACK


@dataclass
class PointTask:
    """One scan and the observations to describe from it (picklable: one pool task)."""

    path: str
    pose: np.ndarray  # (6,) the scan's pose in W (scans.parquet)
    centres: np.ndarray  # (K, 2) pole centres in W
    ground: np.ndarray  # (K,) ground levels in W (04's)
    radius: float  # the Pole-Image's neighbourhood
    below_ground: float
    min_return_range: float
    descriptors: tuple[Descriptor, ...]  # the point descriptors to describe them with


def pole_frame_clouds(points: np.ndarray, task: PointTask) -> tuple[list[np.ndarray], np.ndarray]:
    """Each observation's cut of one scan's points (`scan_points_world`: W about the scan's
    position) in its pole frame, and the robot's position in each frame ((K, 3))."""
    origin = task.pose[:3]
    centres = task.centres - origin[:2]
    ground = task.ground - origin[2]
    obs, idx = neighbours(points[:, :2], centres, task.radius)
    # in scan order within each observation: the order neighbours() finds points in depends on the
    # other centres of the task, and Open3D's sums (normals) depend on the order
    order = np.lexsort((idx, obs))
    obs, idx = obs[order], idx[order]
    local = points[idx].astype(np.float64) - np.column_stack([centres[obs], ground[obs]])
    keep = local[:, 2] >= -task.below_ground
    obs, local = obs[keep], local[keep]
    bounds = np.searchsorted(obs, np.arange(len(centres) + 1))  # neighbours() groups by observation
    clouds = [local[bounds[k] : bounds[k + 1]] for k in range(len(centres))]
    return clouds, -np.column_stack([centres, ground])


def describe_scan(task: PointTask) -> tuple[list[np.ndarray], int]:
    """(each descriptor's (K, ...) descriptors of one scan's observations, 1 if the scan is
    unreadable: then those of K observations without points)."""
    try:
        points = scan_points_world(task.path, task.pose, task.min_return_range)
    except (ScanFormatError, OSError):
        k = len(task.centres)
        batch = PointBatch([np.zeros((0, 3))] * k, np.zeros((k, 3)))
        return [np.asarray(d.describe(batch)) for d in task.descriptors], 1
    batch = PointBatch(*pole_frame_clouds(points, task))
    return [np.asarray(d.describe(batch)) for d in task.descriptors], 0


def point_tasks(run: Run, obs: pd.DataFrame, ground: np.ndarray, descriptors=()) -> tuple[list[np.ndarray], Iterator]:
    """(positions in `obs` of each scan's observations, one `PointTask` per scan) for the cuts of
    `obs` (rows of 03's observations) at their ground levels, as 04 imaged them."""
    config, image = run.config, run.config.image
    scans, groups = scan_groups(obs, catalog.scans(run), Path(run.input(TRACK, "observations.parquet")))
    centres = obs[["x", "y"]].to_numpy(np.float64)
    poses = scans[["x", "y", "z", "roll", "pitch", "yaw"]].to_numpy(np.float64)
    tasks = (
        PointTask(
            path,
            pose,
            centres[idx],
            ground[idx],
            image.radius,
            image.below_ground,
            config.robot.min_return_range,
            tuple(descriptors),
        )
        for path, pose, idx in zip(scans["path"], poses, groups)
    )
    return groups, tasks


class PointDescriptors:
    """The point descriptors' values of observation rows of one run, computed on first request,
    every descriptor from one read of each scan."""

    def __init__(
        self,
        run: Run,
        descriptors: list[Descriptor],
        progress: bool | None = False,
        observations=None,
        mapper=None,
    ):
        """`mapper(fn, items, total=, desc=, chunksize=)` reads the scans: a stage's `ctx.map`
        (None: `spl.compute.parallel.imap` at the run's workers and backend)."""
        self.run, self.progress, self.mapper = run, progress, mapper
        self.descriptors = tuple(descriptors)
        self.observations = catalog.observations(run) if observations is None else observations
        self.values: dict[str, np.ndarray] = {}  # name -> (observations, ...), made with the first result
        self.done = np.zeros(len(self.observations), dtype=bool)
        self.unreadable_scans = 0
        self._ground: np.ndarray | None = None
        self._pending: tuple | None = None  # (rows, groups, results) that `start` set going

    def start(self, rows: np.ndarray) -> None:
        """Describe `rows` on the pool in the background (the local pool works through every scan
        unasked; Dask's keeps `parallel.max_in_flight` chunks going); `get` collects them."""
        self._finish()
        missing = self._missing(rows)
        if len(missing):
            groups, results = self._launch(missing)
            self._pending = (missing, groups, _started(results))

    def get(self, name: str, rows: np.ndarray) -> np.ndarray:
        self._finish()
        rows = np.asarray(rows, dtype=np.int64)
        missing = self._missing(rows)
        if len(missing):
            self._collect(missing, *self._launch(missing))
        if name not in self.values:
            if name not in (d.name for d in self.descriptors):
                raise KeyError(f"{name} is not one of this store's point descriptors")
            return np.zeros((len(rows), 0), dtype=np.float32)  # nothing described yet (no rows)
        return self.values[name][rows]

    def _missing(self, rows: np.ndarray) -> np.ndarray:
        rows = np.asarray(rows, dtype=np.int64)
        return np.unique(rows[~self.done[rows]])

    def _finish(self) -> None:
        if self._pending is not None:
            pending, self._pending = self._pending, None
            self._collect(*pending)

    def _launch(self, rows: np.ndarray) -> tuple[list[np.ndarray], Iterator[tuple[list[np.ndarray], int]]]:
        """(row positions per scan, the scans' results as the pool yields them) of `rows`."""
        config = self.run.config
        if self._ground is None:
            self._ground = catalog.image_stats(self.run)["ground_z"].to_numpy(np.float64)
        groups, tasks = point_tasks(self.run, self.observations.iloc[rows], self._ground[rows], self.descriptors)
        if self.mapper is not None:
            results = self.mapper(describe_scan, tasks, total=len(groups), desc="point descriptors", chunksize=4)
        else:
            results = parallel.imap(
                describe_scan,
                tasks,
                workers=config.workers,
                backend=config.parallel,
                total=len(groups),
                desc="point descriptors",
                chunksize=4,
                progress=self.progress,
            )
        return groups, results

    def _collect(self, rows: np.ndarray, groups: list[np.ndarray], results) -> None:
        for idx, (described, bad) in zip(groups, results):
            for d, values in zip(self.descriptors, described):
                if d.name not in self.values:
                    self.values[d.name] = np.zeros((len(self.observations), *values.shape[1:]), values.dtype)
                self.values[d.name][rows[idx]] = values
            self.unreadable_scans += bad
        self.done[rows] = True


def _started(results: Iterator):
    """`results` run up to its first item, so that the pool behind it starts (and goes on working)."""
    try:
        first = next(results)
    except StopIteration:
        return iter(())
    return itertools.chain([first], results)
