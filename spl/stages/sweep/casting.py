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
from spl.geometry import frames
from spl.stages.sweep import occluders
from spl.stages.sweep.positions import SWEEP_STREAM
from spl.stages.sweep.render import VARIANTS, SweepTarget, cast, observe, pole_returns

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
#: An occluded copy's row: a position's columns, then the share asked, the pole's returns in the
#: clear cast of that position (the true variant's cut) and the share of them the copy kept.
OCCLUDED_COLUMNS = [*OBS_COLUMNS, "kept_share_asked", "clear_points", "kept_share"]
CHUNK = 32  # positions per task: ~1.8 MB of images back per task, small against a task's ~1 s
#: Fewer positions are cast in-process: a worker's start (Open3D, the scene, its BVH) takes seconds.
POOL_MIN_POSITIONS = 512

_WORKER: dict = {}


@dataclass
class PositionChunk:
    """Consecutive positions (from index `first`) and the targets they look at (picklable); the
    chunk's occluded copies are numbered from `first_occluded`."""

    first: int
    positions: pd.DataFrame
    targets: dict[int, SweepTarget]
    first_occluded: int = 0


def occluded_positions(positions: pd.DataFrame, config: Config) -> np.ndarray:
    """Which positions are cast again behind occluders (their bearing among the first `sweep.occluder_bearings`)."""
    if not config.sweep.occluder_kept_shares:
        return np.zeros(len(positions), bool)
    return positions["bearing_index"].to_numpy() < config.sweep.occluder_bearings


def chunks(
    positions: pd.DataFrame, targets: pd.DataFrame, size: int | None = None, occluded: np.ndarray | None = None
) -> list[PositionChunk]:
    """Positions `size` at a time; `occluded` (occluded_positions) numbers each chunk's occluded copies."""
    size = size or CHUNK
    before = np.concatenate([[0], np.cumsum(occluded if occluded is not None else np.zeros(len(positions)))])
    by_landmark = {
        int(t.landmark_id): SweepTarget(int(t.landmark_id), t.x, t.y, t.cut_radius, t.z_min, t.z_max, t.ground_z)
        for t in targets.itertuples(index=False)
    }
    out = []
    for first in range(0, len(positions), size):
        part = positions.iloc[first : first + size]
        mine = {k: by_landmark[k] for k in part["landmark_id"].astype(int).unique()}
        out.append(PositionChunk(first, part, mine, int(before[first])))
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


@dataclass
class ChunkResult:
    """A chunk's observations (2 per position) and its occluded copies (2 per copy), images in row order."""

    first: int
    images: np.ndarray
    rows: list[tuple]
    first_occluded: int
    occluded_images: np.ndarray
    occluded_rows: list[tuple]


def observe_chunk(chunk: PositionChunk) -> ChunkResult:
    """Both variants of every position of a chunk and of its occluded copies (occluders.place)."""
    caster, config = _WORKER["caster"], _WORKER["config"]
    sw = config.sweep
    shape = (0, config.image.rows, config.image.cols)
    images, rows, occluded_images, occluded_rows = [], [], [], []
    copies = occluded_positions(chunk.positions, config)
    j = chunk.first_occluded * len(sw.occluder_kept_shares)
    for (i, p), again in zip(enumerate(chunk.positions.itertuples(index=False), start=chunk.first), copies):
        target = chunk.targets[int(p.landmark_id)]
        pose = np.array([p.x, p.y, p.z, 0.0, 0.0, p.yaw])
        pole = np.array([target.x, target.y])
        stream = [config.seed, SWEEP_STREAM, target.landmark_id, p.distance_index, p.bearing_index]
        body, n_rays, result = cast(caster, pose, pole, sw.neighbourhood_m, np.random.default_rng(stream))
        seen = observe(body, pose, target, config)
        images.append(seen.images)
        rows += [row(2 * i + v, p, name, seen, v, target, n_rays, config) for v, name in enumerate(VARIANTS)]
        if not again:
            continue
        apex = frames.sensor_positions(pose[:3], pose[3:])[0]
        rotation = frames.body_to_world_matrix(pose[:3], pose[3:])[:3, :3]
        mine = pole_returns(body, pose, target, config)
        rays = result["ray"][mine]
        dirs = frames.transform(caster.pattern.dirs_body[rays], rotation)
        grid = (caster.pattern.laser[rays], rays // config.twin.n_lasers)  # the pattern fires column by column
        for s, share in enumerate(sw.occluder_kept_shares):
            side = 1 if (target.landmark_id + p.distance_index + s) % 2 == 0 else -1
            panels, _ = occluders.place(dirs, *grid, apex, pole, share, sw.occluder_gap_m, side)
            # the same stream: every ray the panels leave returns what it returned in the clear cast
            hidden, _, _ = cast(caster, pose, pole, sw.neighbourhood_m, np.random.default_rng(stream), panels)
            behind = observe(hidden, pose, target, config)
            occluded_images.append(behind.images)
            kept = behind.n_points[0] / seen.n_points[0] if seen.n_points[0] else np.nan
            extra = (float(share), int(seen.n_points[0]), float(kept))
            for v, name in enumerate(VARIANTS):
                occluded_rows.append((*row(2 * j + v, p, name, behind, v, target, n_rays, config), *extra))
            j += 1
    return ChunkResult(
        chunk.first,
        np.concatenate(images) if images else np.zeros(shape, np.uint8),
        rows,
        chunk.first_occluded * len(sw.occluder_kept_shares),
        np.concatenate(occluded_images) if occluded_images else np.zeros(shape, np.uint8),
        occluded_rows,
    )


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
