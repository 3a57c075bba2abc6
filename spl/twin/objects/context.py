"""What every placement step shares: the `Placement` context (the world's generator, the path
corridor, what earlier steps placed, the mesh batches), footprints for clearance tests, and a few
geometric helpers."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from spl.twin import layout

if TYPE_CHECKING:  # annotations only
    from spl.config import TwinConfig
    from spl.twin.terrain import Terrain


def frames_along(path: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arc length, unit tangent and left normal at each path point."""
    step = np.diff(path, axis=0)
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(step, axis=1))])
    tangent = np.gradient(path, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    return s, tangent, normal


@dataclass
class Footprints:
    """Oriented rectangles (buildings, walls...) for clearance tests."""

    center: np.ndarray  # (n, 2)
    half: np.ndarray  # (n, 2) half length along yaw, half width
    yaw: np.ndarray

    @classmethod
    def empty(cls) -> Footprints:
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))

    def added(self, center: np.ndarray, half, yaw: float) -> Footprints:
        """These rectangles and one more."""
        return Footprints(
            np.vstack([self.center, np.asarray(center)[None]]), np.vstack([self.half, [half]]), np.append(self.yaw, yaw)
        )

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Distance of each (N, 2) point to the nearest rectangle (0 inside); inf if none."""
        if not len(self.center):
            return np.full(len(xy), np.inf)
        d = xy[:, None, :] - self.center[None]
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        local = np.stack([d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c], -1)
        out = np.maximum(np.abs(local) - self.half[None], 0)
        return np.linalg.norm(out, axis=-1).min(axis=1)


def rect_points(center, half, yaw, spacing=1.0) -> np.ndarray:
    """Points filling one rectangle on a grid, for its clearance to the path and poles."""
    nx, ny = max(int(2 * half[0] / spacing), 1) + 1, max(int(2 * half[1] / spacing), 1) + 1
    u, v = np.meshgrid(np.linspace(-half[0], half[0], nx), np.linspace(-half[1], half[1], ny))
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([center[0] + u.ravel() * c - v.ravel() * s, center[1] + u.ravel() * s + v.ravel() * c])


@dataclass
class Placement:
    """What the placement steps share; each step reads what the earlier ones placed."""

    cfg: TwinConfig
    rng: np.random.Generator  # the static world's stream; sessions draw from their own
    terrain: Terrain
    sessions: list[str]
    corridor: np.ndarray  # the driven polylines, stacked: objects are placed beside them
    tangent: np.ndarray  # unit path direction at each corridor point
    normal: np.ndarray  # left normal at each corridor point
    path_tree: cKDTree
    route_length: float  # the first session's route (m): every density refers to it
    clear: float  # object clearance from the path, widened by the test route's lateral offset
    parts: dict[str, list[dict]]  # mesh batches: 'static' and one list per session
    objects: list[dict] = field(default_factory=list)  # rows of World.objects
    pole_tree: cKDTree | None = None  # set by place_poles
    footprints: Footprints = field(default_factory=Footprints.empty)  # buildings, walls, fences
    trunk_tree: cKDTree | None = None  # tree trunks, set by place_trees (None: no trees)
    next_id: int = layout.OTHER_ID_BASE
    seed: int = 0  # the twin's seed, for the steps that draw from their own stream

    def new_id(self) -> int:
        self.next_id += 1
        return self.next_id - 1

    def count(self, density: float) -> int:
        """Number of objects for a per-100 m density along the route (Poisson)."""
        return int(self.rng.poisson(density * self.route_length / layout.DENSITY_LENGTH_M))

    def candidates(self, n: int, off_lo: float, off_hi: float):
        """n random spots beside the path: xy, local path yaw, side (+-1), corridor index."""
        k = self.rng.integers(0, len(self.corridor), n)
        side = self.rng.choice([-1.0, 1.0], n)
        off = self.rng.uniform(off_lo, off_hi, n)
        xy = self.corridor[k] + (side * off)[:, None] * self.normal[k]
        yaw = np.arctan2(self.tangent[k, 1], self.tangent[k, 0])
        return xy, yaw, side, k

    def free(self, xy: np.ndarray, path_clear: float, pole_clear: float, foot_clear: float) -> np.ndarray:
        """Mask of the points at least these far from the path, the poles and the footprints."""
        ok = self.path_tree.query(xy)[0] >= path_clear
        ok &= self.pole_tree.query(xy)[0] >= pole_clear
        ok &= self.footprints.distance(xy) >= foot_clear
        return ok

    def trunk_distance(self, xy: np.ndarray) -> np.ndarray:
        """Distance of each (N, 2) point to the nearest tree trunk; inf if there are none."""
        if self.trunk_tree is None:
            return np.full(len(xy), np.inf)
        return self.trunk_tree.query(xy)[0]

    def ground(self, xy: np.ndarray) -> np.ndarray:
        """Ground z at (N, 2) points."""
        return self.terrain.height(xy)

    def mesh(self, batch: str, kind: str, object_id, cls, material, **geometry) -> None:
        """One batch of solids for `MeshSoup.<kind>` (boxes, cylinders, ellipsoids, grid; spl/twin/
        meshes.py) with its geometry arrays and each solid's object id, class and material, in the
        static world (`batch` "static") or in one session's."""
        self.parts[batch].append(dict(kind=kind, object_id=object_id, cls=cls, material=material, **geometry))


def thin(xy: np.ndarray, spacing: float) -> np.ndarray:
    """Mask keeping points at least `spacing` apart (first come, first kept)."""
    keep = np.ones(len(xy), bool)
    if len(xy) < 2:
        return keep
    pairs = cKDTree(xy).query_pairs(spacing, output_type="ndarray")
    for i, j in pairs[np.argsort(pairs[:, 1])]:
        if keep[i] and keep[j]:
            keep[j] = False
    return keep
