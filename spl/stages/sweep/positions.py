"""Where the range sweep puts its virtual sensors: free ground at chosen distances from each pole.

For a pole at P and a distance d the candidates lie on the circle of radius d about P, at
`sweep.candidate_bearings` directions from a phase seeded per landmark; d is the horizontal
distance from the sensor apex to the pole's centre, the `range` 03_track measures. A candidate is

- *free ground* when every downward ray from 2.5 m above the terrain, at its centre and on two
  rings (half the clearance and the clearance, 8 rays each), meets the ground first (no car,
  bush, bench, fence or pedestrian over the robot's footprint), every upward ray from 0.1 m
  above the ground there meets nothing or only a tree crown or lamp attachment (not inside a
  building or wall, which the terrain runs under), and no pole or tree trunk stands within
  `sweep.clearance_m` (thin trunks can slip between the rays);
- *occluded* by the share of its sight lines, from the sensor apex to the pole's axis at 8
  heights between 0.2 m and 90 % of the pole's height, that meet something other than the pole
  first (0: a clear line of sight to the whole pole, its foot included).

The robot stands level on the terrain (body origin on the ground, apex `sensor.SENSOR_ORIGIN_BODY`
above it), heading along the test session's path at the nearest route instant, turned round
when the pole would be behind it: a robot driving past a pole sees it ahead or beside, never in
the rear blind sector.

The circle is cut into `sweep.bearings` equal sectors; each keeps its least occluded free
candidate (ties broken by a seeded key), and a sector with none lends its place to the next
best free candidate elsewhere. A landmark and distance with fewer free candidates than bearings
gets fewer positions (counted as unplaced).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from spl.config import SweepConfig
from spl.geometry import frames

#: The sweep's random streams: default_rng([seed, SWEEP_STREAM, ...]).
SWEEP_STREAM = 11
PROBE_HEIGHT_M = 2.5  # downward free-ground rays start this high above the terrain
RING_RAYS = 8
SIGHT_LINES = 8
NO_HIT = np.uint32(0xFFFFFFFF)

POSITION_COLUMNS = [
    "landmark_id",
    "pole_id",
    "distance",
    "distance_index",
    "bearing_index",
    "x",
    "y",
    "z",
    "yaw",
    "bearing",
    "occluded_share",
]


class Probe:
    """First hits of arbitrary rays in a session's scene (the ray caster's scene and labels)."""

    def __init__(self, caster):
        import open3d as o3d

        self._o3d = o3d
        self.scene = caster.scene
        self.tri_object = caster.tri_object
        self.tri_class = caster.tri_class

    def first_hits(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(distance, object id, class) of each ray's first hit; inf, -1, -1 where it hits nothing."""
        rays = np.hstack([origins, dirs]).astype(np.float32)
        hit = self.scene.cast_rays(self._o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy().astype(np.float64)
        prim = hit["primitive_ids"].numpy()
        found = np.isfinite(t) & (prim != NO_HIT)
        safe = np.where(found, prim, 0)
        obj = np.where(found, self.tri_object[safe].astype(np.int64), -1)
        cls = np.where(found, self.tri_class[safe].astype(np.int64), -1)
        return t, obj, cls


@dataclass(frozen=True)
class Surroundings:
    """What placement checks against: the scene, the terrain, upright obstacles, the test route."""

    probe: Probe
    terrain: object  # spl.twin.terrain.Terrain: .height(xy)
    ground_class: int
    uprights: cKDTree  # pole and tree-trunk centres (xy)
    route_xy: np.ndarray  # (M, 2) the test session's route
    route_yaw: np.ndarray  # (M,)
    overhead_classes: tuple[int, ...] = ()  # what may hang over a free position (crowns, lamp heads)

    @cached_property
    def route_tree(self) -> cKDTree:
        """The route's instants, indexed once: every candidate circle looks up its nearest."""
        return cKDTree(self.route_xy)


def free_ground(env: Surroundings, xy: np.ndarray, clearance: float) -> np.ndarray:
    """(N,) True where a robot standing at xy has `clearance` free around it (module doc)."""
    angles = np.arange(RING_RAYS) * (2 * np.pi / RING_RAYS)
    ring = np.column_stack([np.cos(angles), np.sin(angles)])
    offsets = np.vstack([[0.0, 0.0], 0.5 * clearance * ring, clearance * ring])  # (17, 2)
    points = (xy[:, None, :] + offsets[None]).reshape(-1, 2)
    terrain = env.terrain.height(points)
    top = np.column_stack([points, terrain + PROBE_HEIGHT_M])
    _, _, below = env.probe.first_hits(top, np.broadcast_to([0.0, 0.0, -1.0], top.shape))
    # The terrain runs on under buildings and walls, so looking down from inside one sees ground:
    # looking up from just above the ground must meet nothing, or only a crown or lamp overhead.
    low = np.column_stack([points, terrain + 0.1])
    _, _, above = env.probe.first_hits(low, np.broadcast_to([0.0, 0.0, 1.0], low.shape))
    open_sky = np.isin(above, [-1, *env.overhead_classes])
    ground = ((below == env.ground_class) & open_sky).reshape(len(xy), len(offsets)).all(axis=1)
    if clearance > 0 and env.uprights.n:
        near = env.uprights.query(xy, distance_upper_bound=clearance)[0]
        ground &= ~np.isfinite(near)
    return ground


def occluded_share(env: Surroundings, apex: np.ndarray, pole: pd.Series) -> np.ndarray:
    """(N,) share of the sight lines from each apex to the pole's axis that meet something else first."""
    heights = pole.z_base + np.linspace(0.2, max(0.9 * pole.height, 0.3), SIGHT_LINES)
    axis = np.column_stack([np.full(SIGHT_LINES, pole.x), np.full(SIGHT_LINES, pole.y), heights])
    delta = axis[None, :, :] - apex[:, None, :]  # (N, S, 3)
    length = np.linalg.norm(delta, axis=2)
    dirs = delta / length[..., None]
    origins = np.broadcast_to(apex[:, None, :], delta.shape)
    t, obj, _ = env.probe.first_hits(origins.reshape(-1, 3), dirs.reshape(-1, 3))
    seen = (obj == int(pole.pole_id)) & (t <= length.ravel() + 1e-3)
    return 1.0 - seen.reshape(len(apex), SIGHT_LINES).mean(axis=1)


def headings(env: Surroundings, xy: np.ndarray, pole_xy: np.ndarray) -> np.ndarray:
    """(N,) yaw along the test route at its nearest instant, turned to face the pole's half-plane."""
    _, nearest = env.route_tree.query(xy)
    yaw = env.route_yaw[nearest]
    towards = np.arctan2(pole_xy[1] - xy[:, 1], pole_xy[0] - xy[:, 0])
    behind = np.cos(towards - yaw) < 0
    return np.angle(np.exp(1j * np.where(behind, yaw + np.pi, yaw)))


def pick_bearings(free: np.ndarray, share: np.ndarray, key: np.ndarray, bearings: int) -> np.ndarray:
    """Indices of up to `bearings` candidates (one circle of K): the least occluded free one per
    sector (ties by `key`), sectors without one filled by the best remaining free candidates."""
    k = len(free)
    sector = (np.arange(k) * bearings) // k
    order = np.lexsort((key, share))  # least occluded first, then the seeded key
    order = order[free[order]]
    first = [order[sector[order] == s][:1] for s in range(bearings)]
    chosen = np.concatenate(first).astype(np.int64) if first else np.zeros(0, np.int64)
    rest = order[~np.isin(order, chosen)]
    chosen = np.concatenate([chosen, rest[: bearings - len(chosen)]])
    return np.sort(chosen)


def place_sensors(env: Surroundings, targets: pd.DataFrame, cfg: SweepConfig, seed: int) -> tuple[pd.DataFrame, int]:
    """(one row per virtual sensor, POSITION_COLUMNS; how many wanted positions found no free ground)."""
    k = cfg.candidate_bearings
    rows, unplaced = [], 0
    for pole in targets.itertuples(index=False):
        rng = np.random.default_rng([seed, SWEEP_STREAM, int(pole.landmark_id)])
        angles = rng.uniform(0, 2 * np.pi) + np.arange(k) * (2 * np.pi / k)  # pole -> sensor
        key = rng.random((len(cfg.distances_m), k))
        centre = np.array([pole.x, pole.y])
        for di, distance in enumerate(cfg.distances_m):
            xy = centre + distance * np.column_stack([np.cos(angles), np.sin(angles)])
            free = free_ground(env, xy, cfg.clearance_m)
            z = env.terrain.height(xy)
            yaw = headings(env, xy, centre)
            rpy = np.column_stack([np.zeros((k, 2)), yaw])
            apex = frames.sensor_positions(np.column_stack([xy, z]), rpy)
            share = np.where(free, occluded_share(env, apex, pole), 1.0)
            chosen = pick_bearings(free, share, key[di], cfg.bearings)
            unplaced += cfg.bearings - len(chosen)
            for b, j in enumerate(chosen):
                rows.append(
                    (
                        int(pole.landmark_id),
                        int(pole.pole_id),
                        float(distance),
                        di,
                        b,
                        xy[j, 0],
                        xy[j, 1],
                        z[j],
                        yaw[j],
                        float(np.arctan2(-np.sin(angles[j]), -np.cos(angles[j]))),  # sensor -> pole
                        share[j],
                    )
                )
    frame = pd.DataFrame(rows, columns=POSITION_COLUMNS)
    return frame.astype(
        {"landmark_id": "int64", "pole_id": "int64", "distance_index": "int64", "bearing_index": "int64"}
    ), unplaced
