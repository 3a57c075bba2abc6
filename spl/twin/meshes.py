"""Batched triangle meshes of simple solids, each triangle tagged with object, class, material.

Every builder takes arrays (one row per solid) and returns vertices and triangles for the
whole batch at once, so a world of thousands of objects is assembled without a Python loop
over solids. `MeshSoup` collects the batches into the arrays the ray caster needs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# --------------------------------------------------------------------------- vocabularies

#: Point classes written to the labels (uint8 code -> name).
CLASSES = (
    "ground",
    "pole",
    "pole_attachment",
    "building",
    "tree_trunk",
    "tree_crown",
    "bush",
    "wall",
    "fence",
    "bench",
    "bike_rack",
    "car",
    "pedestrian",
    "robot",
    "tree_branch",
)
CLASS_ID = {name: i for i, name in enumerate(CLASSES)}

#: Surface materials and their diffuse reflectivity at 905 nm (relative; retroreflective
#: sign sheeting returns several times a white diffuse surface).
MATERIALS = {
    "asphalt": 0.35,
    "concrete": 0.65,
    "grass": 0.55,
    "wood": 0.6,
    "metal": 0.75,
    "painted_metal": 0.8,
    "retroreflective": 3.0,
    "facade": 0.8,
    "glass": 0.25,
    "foliage": 0.6,
    "car_paint": 0.85,
    "clothing": 0.5,
    "bark": 0.5,
    "snow_free_soil": 0.45,
    "no_return": 0.0,  # lost ground (`TwinConfig.ground_loss_share`): a surface that sends nothing back
}
MATERIAL_ID = {name: i for i, name in enumerate(MATERIALS)}
REFLECTIVITY = np.array(list(MATERIALS.values()), dtype=np.float64)


# --------------------------------------------------------------------------- unit solids


def _unit_box() -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box [-0.5, 0.5]^3 with outward-wound triangles."""
    v = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    f = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],  # x- / x+
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],  # y- / y+
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],  # z- / z+
        ]
    )
    return v, f


def _unit_cylinder(sides: int) -> tuple[np.ndarray, np.ndarray]:
    """Capped cylinder of radius 1 from z=0 to z=1 with `sides` facets."""
    a = np.arange(sides) * 2 * np.pi / sides
    ring = np.column_stack([np.cos(a), np.sin(a)])
    v = np.vstack(
        [np.column_stack([ring, np.zeros(sides)]), np.column_stack([ring, np.ones(sides)]), [[0, 0, 0], [0, 0, 1]]]
    )
    i = np.arange(sides)
    j = (i + 1) % sides
    side = np.vstack([np.column_stack([i, j, j + sides]), np.column_stack([i, j + sides, i + sides])])
    bottom = np.column_stack([np.full(sides, 2 * sides), j, i])
    top = np.column_stack([np.full(sides, 2 * sides + 1), i + sides, j + sides])
    return v, np.vstack([side, bottom, top])


def _unit_sphere() -> tuple[np.ndarray, np.ndarray]:
    """Icosphere of radius 1 (one subdivision, 80 triangles)."""
    t = (1 + 5**0.5) / 2
    v = np.array(
        [
            [-1, t, 0],
            [1, t, 0],
            [-1, -t, 0],
            [1, -t, 0],
            [0, -1, t],
            [0, 1, t],
            [0, -1, -t],
            [0, 1, -t],
            [t, 0, -1],
            [t, 0, 1],
            [-t, 0, -1],
            [-t, 0, 1],
        ],
        float,
    )
    f = np.array(
        [
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ]
    )
    verts = list(v)
    cache: dict[tuple[int, int], int] = {}

    def mid(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in cache:
            verts.append((verts[a] + verts[b]) / 2)
            cache[key] = len(verts) - 1
        return cache[key]

    faces = []
    for a, b, c in f:
        ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
        faces += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
    verts = np.array(verts)
    return verts / np.linalg.norm(verts, axis=1, keepdims=True), np.array(faces)


UNIT_BOX = _unit_box()
UNIT_CYLINDER = _unit_cylinder(12)
UNIT_SPHERE = _unit_sphere()
UNIT_BRANCH = _unit_cylinder(6)  # thin: six facets are enough for a 3-7 cm branch


def _rot_to(direction: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations taking +z to each unit `direction` (n, 3)."""
    helper = np.where(np.abs(direction[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    u = np.cross(helper, direction)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(direction, u)
    return np.stack([u, v, direction], axis=2)


def _rot_z(yaw: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    r = np.zeros((len(yaw), 3, 3))
    r[:, 0, 0], r[:, 0, 1], r[:, 1, 0], r[:, 1, 1], r[:, 2, 2] = c, -s, s, c, 1
    return r


def _instances(
    unit: tuple[np.ndarray, np.ndarray], scale: np.ndarray, rot: np.ndarray, offset: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(n*V, 3) vertices and (n*F, 3) local triangles of n scaled, rotated, moved copies."""
    v, f = unit
    n = len(offset)
    verts = np.einsum("nij,nvj->nvi", rot, v[None] * scale[:, None, :]) + offset[:, None, :]
    faces = f[None] + (np.arange(n) * len(v))[:, None, None]
    return verts.reshape(-1, 3), faces.reshape(-1, 3)


# --------------------------------------------------------------------------- soup


@dataclass
class MeshSoup:
    """Triangles of a scene with per-triangle object id, class and material."""

    vertices: list = field(default_factory=list)
    triangles: list = field(default_factory=list)
    objects: list = field(default_factory=list)
    classes: list = field(default_factory=list)
    materials: list = field(default_factory=list)
    n_vertices: int = 0

    def _add(self, n, verts, faces, per_solid_faces, object_id, cls, material) -> None:
        self.vertices.append(verts.astype(np.float32))
        self.triangles.append((faces + self.n_vertices).astype(np.uint32))
        self.n_vertices += len(verts)
        for store, value in ((self.objects, object_id), (self.classes, cls), (self.materials, material)):
            store.append(np.repeat(np.broadcast_to(np.asarray(value), (n,)), per_solid_faces))

    def boxes(self, center, size, yaw, object_id, cls, material) -> None:
        """Boxes centred at `center` (n,3) with edge lengths `size` (n,3), rotated by `yaw` about z."""
        center = np.atleast_2d(center).astype(float)
        if not len(center):
            return
        size = np.broadcast_to(np.atleast_2d(size), center.shape).astype(float)
        yaw = np.broadcast_to(np.asarray(yaw, float), (len(center),))
        verts, faces = _instances(UNIT_BOX, size, _rot_z(yaw), center)
        self._add(len(center), verts, faces, len(UNIT_BOX[1]), object_id, cls, material)

    def cylinders(self, base, radius, height, object_id, cls, material) -> None:
        """Vertical capped cylinders standing on `base` (n,3)."""
        base = np.atleast_2d(base).astype(float)
        if not len(base):
            return
        n = len(base)
        radius = np.broadcast_to(np.asarray(radius, float), (n,))
        height = np.broadcast_to(np.asarray(height, float), (n,))
        scale = np.column_stack([radius, radius, height])
        verts, faces = _instances(UNIT_CYLINDER, scale, _rot_z(np.zeros(n)), base)
        self._add(n, verts, faces, len(UNIT_CYLINDER[1]), object_id, cls, material)

    def segments(self, start, end, radius, object_id, cls, material) -> None:
        """Thin capped cylinders from `start` to `end` (n,3) of `radius` (n,), in any direction."""
        start, end = np.atleast_2d(start).astype(float), np.atleast_2d(end).astype(float)
        if not len(start):
            return
        n = len(start)
        axis = end - start
        length = np.linalg.norm(axis, axis=1)
        radius = np.broadcast_to(np.asarray(radius, float), (n,))
        scale = np.column_stack([radius, radius, length])
        verts, faces = _instances(UNIT_BRANCH, scale, _rot_to(axis / length[:, None]), start)
        self._add(n, verts, faces, len(UNIT_BRANCH[1]), object_id, cls, material)

    def ellipsoids(self, center, radii, object_id, cls, material) -> None:
        """Axis-aligned ellipsoids (low-poly icospheres) at `center` (n,3) with `radii` (n,3)."""
        center = np.atleast_2d(center).astype(float)
        if not len(center):
            return
        radii = np.broadcast_to(np.atleast_2d(radii), center.shape).astype(float)
        verts, faces = _instances(UNIT_SPHERE, radii, _rot_z(np.zeros(len(center))), center)
        self._add(len(center), verts, faces, len(UNIT_SPHERE[1]), object_id, cls, material)

    def grid(self, verts: np.ndarray, faces: np.ndarray, object_id, cls, material) -> None:
        """A ready-made mesh (e.g. the terrain); object/class/material per triangle or scalar."""
        n = len(faces)
        self.vertices.append(verts.astype(np.float32))
        self.triangles.append((faces + self.n_vertices).astype(np.uint32))
        self.n_vertices += len(verts)
        self.objects.append(np.broadcast_to(np.asarray(object_id), (n,)))
        self.classes.append(np.broadcast_to(np.asarray(cls), (n,)))
        self.materials.append(np.broadcast_to(np.asarray(material), (n,)))

    def arrays(self) -> dict[str, np.ndarray]:
        """The scene as flat arrays: vertices, triangles, tri_object, tri_class, tri_material."""
        return {
            "vertices": np.concatenate(self.vertices),
            "triangles": np.concatenate(self.triangles),
            "tri_object": np.concatenate(self.objects).astype(np.uint32),
            "tri_class": np.concatenate(self.classes).astype(np.uint8),
            "tri_material": np.concatenate(self.materials).astype(np.uint8),
        }
