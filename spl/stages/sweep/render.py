"""One sweep position: cast its scan, then observe and image the pole exactly as the study does.

The scan is the twin's `Caster.scan` at the virtual robot's pose (the sessions' sensor model:
ray pattern, rear blind sector and fixture, range noise, signal loss, dropout, foliage), then
quantised to NCLT's 5 mm grid and decoded (`encode_scan` / `decode_scan`), so its points are
what 03_track and 04_pole_image read from a session's `.bin` file.

Only the rays that can pass within `sweep.neighbourhood_m` of the pole are cast: a ray at
azimuth offset a from the pole's direction, seen from distance d, passes no closer than
d sin(a) to it, so rays with |a| > asin(neighbourhood / d) (plus one azimuth step) cannot reach
the observation cut, the Pole-Image (radius `image.radius`) or anything the detector looks at to
accept or reject this pole (its free ring, canopy annulus and ground cells, all within ~4 m).
Each ray's noise and dropout are drawn independently, so the subset is distributed as the same
rays of a whole scan (tested against whole scans with noise off).

Two variants of each observation (`VARIANTS`):

- `true`: the cut and image centred on the pole's true centre;
- `detected`: centred on the detection the extractor (02_detect's `detect.methods.extract`, on this one
  scan as its local map) reports nearest the pole within the tracker's gate
  (`track.gate_base + track.gate_per_metre * distance`), a detection under a canopy counting as
  none (the session-wide tree vote on a single view); no such detection: a miss, with an empty
  image and no points.

Both use the cut of 03_track (`cut_points`: the test-session track's cylinder, radius + cut
margin, its z range) and the imaging of 04_pole_image (`image_cloud`, the same ground rule:
the test track's level for `image.ground: track`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spl.config import Config
from spl.datasets.nclt import decode_scan, encode_scan
from spl.extractors.methods import extract
from spl.geometry import frames, sensor
from spl.poles.observations import CutTask, cut_points
from spl.poles.scan_images import ImageTask, image_cloud, world_points

VARIANTS = ("true", "detected")


@dataclass(frozen=True)
class SweepTarget:
    """What one landmark's observations need: its true pole and its test-session track."""

    landmark_id: int
    x: float
    y: float
    cut_radius: float  # test track radius + track.cut_margin
    z_min: float  # the test track's vertical extent in W
    z_max: float
    ground_z: float  # the test track's ground level in 04_pole_image (image.ground: track)


@dataclass
class Observed:
    """Both variants of one position: per variant the points cut, its image and its centre."""

    n_points: np.ndarray  # (2,) int64
    images: np.ndarray  # (2, rows, cols) uint8
    centres: np.ndarray  # (2, 2), NaN for an undetected `detected` variant
    detected: bool
    ground_z: np.ndarray  # (2,)
    occupied_cells: np.ndarray  # (2,)


def sector_rays(
    azimuth: np.ndarray,
    pole_azimuth: float,
    distance: float,
    neighbourhood: float,
    step: float,
    by_azimuth: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Indices of the rays (body-frame azimuths, firing columns `step` apart) that can pass within
    `neighbourhood` of a pole at `distance` in direction `pole_azimuth` (all of them when the
    sensor is that close). `by_azimuth`: (the rays in order of azimuth, their sorted azimuths), to
    look at the few rays near the sector only (a pattern's `by_azimuth`; the same rays)."""
    if distance <= neighbourhood:
        return np.arange(len(azimuth))
    half = np.arcsin(neighbourhood / distance) + step
    near = np.arange(len(azimuth)) if by_azimuth is None else _around(*by_azimuth, pole_azimuth, half + 1e-6)
    # A real remainder finds the few candidates; the complex wrap decides among them, as it
    # decided over every ray (the two wraps differ in the last bits, never by 1e-9 rad)
    near = near[np.abs(np.remainder(azimuth[near] - pole_azimuth + np.pi, 2 * np.pi) - np.pi) <= half + 1e-9]
    offset = np.angle(np.exp(1j * (azimuth[near] - pole_azimuth)))
    return near[np.abs(offset) <= half]


def _around(order: np.ndarray, sorted_azimuth: np.ndarray, centre: float, width: float) -> np.ndarray:
    """Indices (increasing) of every ray whose azimuth (in [-pi, pi]) lies within `width` of `centre`
    on the circle, and maybe a few more: a sorted search on each side of the wrap."""
    if width >= np.pi:
        return np.arange(len(order))
    spans = [(centre - width, centre + width)]
    if centre - width < -np.pi:
        spans.append((centre - width + 2 * np.pi, np.inf))
    if centre + width > np.pi:
        spans.append((-np.inf, centre + width - 2 * np.pi))
    found = [
        order[np.searchsorted(sorted_azimuth, a, "left") : np.searchsorted(sorted_azimuth, b, "right")]
        for a, b in spans
    ]
    return np.sort(np.concatenate(found))  # the spans never overlap: together under a whole turn


def cast(caster, pose: np.ndarray, pole_xy: np.ndarray, neighbourhood: float, rng: np.random.Generator, occluders=None):
    """(float32 body-frame points on NCLT's grid, rays cast, the caster's raw result) of one position,
    with `occluders` (`Caster.scan`'s) in the scene if given."""
    rotation = frames.body_to_world_matrix(pose[:3], pose[3:])[:3, :3]
    apex = rotation @ sensor.SENSOR_ORIGIN_BODY + pose[:3]
    towards = frames.transform(np.array([[pole_xy[0] - apex[0], pole_xy[1] - apex[1], 0.0]]), rotation.T)[0]
    distance = float(np.hypot(*(pole_xy - apex[:2])))
    pattern = caster.pattern  # its azimuths and column step are computed once per caster
    pole_azimuth = float(np.arctan2(towards[1], towards[0]))
    rays = sector_rays(pattern.azimuth, pole_azimuth, distance, neighbourhood, pattern.azimuth_step, pattern.by_azimuth)
    result = caster.scan(pose[:3], pose[3:], rng, rays=rays, occluders=occluders)
    if not len(result["xyz"]):  # nothing came back (all beyond range or lost): an empty scan, not an error
        return np.zeros((0, 3), np.float32), len(rays), result
    xyz = decode_scan(encode_scan(result["xyz"], result["intensity"], result["laser"])).xyz
    return xyz, len(rays), result


def pole_returns(body: np.ndarray, pose: np.ndarray, target: SweepTarget, config: Config) -> np.ndarray:
    """Which of a scan's returns the true variant cuts (03_track's cylinder about the true centre)."""
    rotation = frames.body_to_world_matrix(pose[:3], pose[3:])[:3, :3]
    world = frames.transform(body.astype(np.float64), rotation, pose[:3])
    inside = np.hypot(world[:, 0] - target.x, world[:, 1] - target.y) <= target.cut_radius
    inside &= (world[:, 2] >= target.z_min) & (world[:, 2] <= target.z_max)
    return inside & ~frames.robot_returns(body.astype(np.float64), config.robot.min_return_range)


def detect_centre(body: np.ndarray, pose: np.ndarray, target: SweepTarget, config: Config) -> np.ndarray | None:
    """The detection nearest the pole within the tracker's gate (not canopied), or None."""
    rotation = frames.body_to_world_matrix(pose[:3], pose[3:])[:3, :3]
    kept = body[~frames.robot_returns(body, config.robot.min_return_range)].astype(np.float64)
    world = frames.transform(kept, rotation, pose[:3])
    origin = frames.sensor_positions(pose[:3], pose[3:])[0]
    apex = origin[:2]
    found = extract(world, np.broadcast_to(origin, (len(world), 3)), apex, pose[2], pose[5], config.detect)
    if not len(found["x"]):
        return None
    distance = float(np.hypot(target.x - apex[0], target.y - apex[1]))
    gate = config.track.gate_base + config.track.gate_per_metre * distance
    offsets = np.hypot(found["x"] - target.x, found["y"] - target.y)
    offsets[found["canopied"]] = np.inf
    best = int(np.argmin(offsets))
    return np.array([found["x"][best], found["y"][best]]) if offsets[best] <= gate else None


def observe(body: np.ndarray, pose: np.ndarray, target: SweepTarget, config: Config) -> Observed:
    """Both variants of one position's observation of its pole (module doc)."""
    found = detect_centre(body, pose, target, config)
    centres = np.array([[target.x, target.y], found if found is not None else [np.nan, np.nan]])
    rows, cols = config.image.rows, config.image.cols
    n_points = np.zeros(2, np.int64)
    images = np.zeros((2, rows, cols), np.uint8)
    ground = np.full(2, np.nan)
    occupied = np.zeros(2, np.int64)
    use = np.flatnonzero(np.isfinite(centres[:, 0]))
    rotation = frames.body_to_world_matrix(pose[:3], pose[3:])[:3, :3]
    for v in use:  # one cut per variant: the two centres are one pole, not two tracks sharing points
        cylinder = np.array([[*centres[v], target.cut_radius, target.z_min, target.z_max]])
        task = CutTask("", rotation, pose[:3], np.array([v]), cylinder, config.robot.min_return_range)
        n_points[v] = int(cut_points(body, task)[1].sum())
    apex = frames.sensor_positions(pose[:3], pose[3:])[0, :2]
    bearing = np.arctan2(centres[use, 1] - apex[1], centres[use, 0] - apex[0])
    theta0 = bearing + np.pi if config.image.theta_ref == "sensor" else np.zeros(len(use))
    mode = "scan" if config.image.ground == "scan" else "image"
    level = {"track": target.ground_z, "sensor": pose[2]}.get(config.image.ground, np.nan)
    if config.image.ground == "track" and not np.isfinite(level):
        level = pose[2]  # as 04: a track without any point falls back to the ground under the robot
    image_task = ImageTask(
        "", pose, centres[use], theta0, np.full(len(use), level), config.image, config.robot.min_return_range, mode
    )
    batch, used_ground = image_cloud(world_points(body, pose, config.robot.min_return_range), image_task)
    images[use], occupied[use], ground[use] = batch.images, batch.occupied_cells, used_ground
    return Observed(n_points, images, centres, found is not None, ground, occupied)
