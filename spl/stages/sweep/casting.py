"""The sweep's scans, cast and observed a chunk of positions at a time, in a worker or in-process.

A worker is set up once (`start_worker`: the test session's scene from the file 07 wrote, one
BLAS and one ray-casting thread, as every pool worker) or, without a pool, handed the stage's
own caster (`use_caster`). `observe_chunk` then casts each position of a chunk with the random
stream of that position alone (seed, landmark, distance, bearing), so a position's points,
images and row are the same bytes whichever process casts it and however positions are chunked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from spl.config import Config
from spl.stages.sweep.positions import SWEEP_STREAM
from spl.stages.sweep.render import VARIANTS, SweepTarget, cast, observe

OBS_COLUMNS = [
    "obs_id",
    "landmark_id",
    "pole_id",
    "variant",
    "distance",
    "distance_index",
    "bearing_index",
    "bearing",
    "sensor_x",
    "sensor_y",
    "yaw",
    "centre_x",
    "centre_y",
    "n_points",
    "is_spl",
    "occluded_share",
    "detected",
    "centre_error",
    "ground_z",
    "occupied_cells",
    "rays",
]
CHUNK = 32  # positions per task: ~1.8 MB of images back per task, small against a task's ~1 s
#: Fewer positions are cast in-process: a worker's start (Open3D, the scene, its BVH) takes seconds.
POOL_MIN_POSITIONS = 512

_WORKER: dict = {}


@dataclass
class PositionChunk:
    """Consecutive positions (from index `first`) and the targets they look at (picklable)."""

    first: int
    positions: pd.DataFrame
    targets: dict[int, SweepTarget]


def chunks(positions: pd.DataFrame, targets: pd.DataFrame, size: int | None = None) -> list[PositionChunk]:
    size = size or CHUNK
    by_landmark = {
        int(t.landmark_id): SweepTarget(int(t.landmark_id), t.x, t.y, t.cut_radius, t.z_min, t.z_max, t.ground_z)
        for t in targets.itertuples(index=False)
    }
    out = []
    for first in range(0, len(positions), size):
        part = positions.iloc[first : first + size]
        out.append(PositionChunk(first, part, {k: by_landmark[k] for k in part["landmark_id"].astype(int).unique()}))
    return out


def start_worker(scene_path: str, config: Config) -> None:
    """Pool initializer: this worker's caster, from the scene file (one thread each, as every pool worker)."""
    from spl.compute.parallel import one_thread_per_worker
    from spl.twin.sensor_model import Caster

    one_thread_per_worker()
    with np.load(scene_path) as npz:
        scene = {k: npz[k] for k in npz.files}
    use_caster(Caster(scene, config.twin, nthreads=1), config)


def use_caster(caster, config: Config) -> None:
    _WORKER.update(caster=caster, config=config)


def observe_chunk(chunk: PositionChunk) -> tuple[int, np.ndarray, list[tuple]]:
    """(first position, (2 k, rows, cols) images, 2 k OBS_COLUMNS rows) of a chunk of k positions."""
    caster, config = _WORKER["caster"], _WORKER["config"]
    images, rows = [], []
    for i, p in enumerate(chunk.positions.itertuples(index=False), start=chunk.first):
        target = chunk.targets[int(p.landmark_id)]
        pose = np.array([p.x, p.y, p.z, 0.0, 0.0, p.yaw])
        rng = np.random.default_rng([config.seed, SWEEP_STREAM, target.landmark_id, p.distance_index, p.bearing_index])
        body, n_rays, _ = cast(caster, pose, np.array([target.x, target.y]), config.sweep.neighbourhood_m, rng)
        seen = observe(body, pose, target, config)
        images.append(seen.images)
        rows += [row(2 * i + v, p, name, seen, v, target, n_rays, config) for v, name in enumerate(VARIANTS)]
    return chunk.first, np.concatenate(images) if images else np.zeros((0, 0, 0), np.uint8), rows


def row(obs_id, p, variant, seen, v, target: SweepTarget, n_rays: int, config: Config) -> tuple:
    centre = seen.centres[v]
    return (
        obs_id,
        int(p.landmark_id),
        int(p.pole_id),
        variant,
        float(p.distance),
        int(p.distance_index),
        int(p.bearing_index),
        float(p.bearing),
        float(p.x),
        float(p.y),
        float(p.yaw),
        float(centre[0]),
        float(centre[1]),
        int(seen.n_points[v]),
        bool(np.isfinite(centre[0]) and seen.n_points[v] < config.track.spl_max_points),  # a miss is no observation
        float(p.occluded_share),
        bool(seen.detected),
        float(np.hypot(seen.centres[1, 0] - target.x, seen.centres[1, 1] - target.y)),
        float(seen.ground_z[v]),
        int(seen.occupied_cells[v]),
        int(n_rays),
    )
