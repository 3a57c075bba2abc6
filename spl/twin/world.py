"""The twin's world: real NCLT poles and path, procedural campus surroundings, terrain.

Everything is drawn from one seed. Static things (terrain, buildings, trunks, walls, fences,
benches, bike racks, pole geometry) are shared by all sessions; what changes between days
(foliage, parked cars, pedestrians, a few poles) is drawn per session.

The third column of `poleparams` (range -14.1..3.6 m) is not a pole height: heights cannot
be negative, and the value is spatially smooth (median difference to the 5 nearest poles
0.57 m against a spread of 4.5 m) and correlated with position (r = 0.64 with x, 0.83 with
y). It reads as the z in W of each pole cluster, i.e. the campus relief (North Campus is
hilly) plus roughly 1 m: the poles nearest the path start, where NCLT's ground truth has
z = 0 on the ground, have 0.9-1.6. The twin therefore builds its terrain from a smooth fit
of that column, shifted to 0 at the path start, and stands each pole on that terrain.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.interpolate import RegularGridInterpolator
from scipy.spatial import cKDTree

from spl.errors import InputFormatError
from spl.twin.config import TwinConfig
from spl.twin.meshes import CLASS_ID, MATERIAL_ID, MeshSoup

POLE_TYPES = ("utility", "lamp", "sign", "column")
#: (radius range m, height range m, shaft material) per pole type
POLE_DIMENSIONS = {
    "utility": ((0.12, 0.18), (7.0, 12.0), "wood"),
    "lamp": ((0.06, 0.12), (4.0, 8.0), "painted_metal"),
    "sign": ((0.03, 0.05), (2.0, 3.5), "metal"),
    "column": ((0.20, 0.35), (3.0, 6.0), "concrete"),
}
#: First object id of non-pole objects; poles use object id = pole_id (1..), terrain 0.
OTHER_ID_BASE = 100_000
TERRAIN_ID = 0


def data_file(name: str) -> Path:
    """Path of a file shipped in spl/data/nclt_polemap."""
    return Path(str(resources.files("spl") / "data" / "nclt_polemap" / name))


def load_array(path: Path, key: str, columns: int) -> np.ndarray:
    """Array `key` of an .npz file, checked to be (N, columns) finite floats."""
    try:
        with np.load(path) as npz:
            if key not in npz.files:
                raise InputFormatError(
                    f"{path}: no array {key!r} (found: {', '.join(npz.files) or 'none'}); "
                    f"expected {key} of shape (N, {columns})"
                )
            array = np.asarray(npz[key], dtype=np.float64)
    except (OSError, ValueError) as exc:
        if isinstance(exc, InputFormatError):
            raise
        raise InputFormatError(f"{path}: not a readable .npz file ({exc})") from exc
    if array.ndim != 2 or array.shape[1] < columns or len(array) == 0:
        raise InputFormatError(f"{path}: {key} has shape {array.shape}, expected (N, {columns})")
    if not np.isfinite(array[:, :columns]).all():
        raise InputFormatError(f"{path}: {key} contains NaN or inf")
    return array


def load_poles(path: Path | None = None) -> np.ndarray:
    """(1205, 3) real NCLT ground-truth poles: x, y in W and the cluster z (see module doc)."""
    return load_array(path or data_file("globalmap_gt_cluster.npz"), "poleparams", 3)


def load_path(path: Path | None = None) -> np.ndarray:
    """(12999, 2) the real robot path in W (`mappos`)."""
    return load_array(path or data_file("extracted_globalmap_8_0.50_0.08_108.npz"), "mappos", 2)[:, :2]


# --------------------------------------------------------------------------- terrain


@dataclass
class Terrain:
    """Ground height z(x, y) in W: real relief (from the poles) plus small roughness."""

    relief: RegularGridInterpolator
    rough_k: np.ndarray  # (n, 2) wave vectors
    rough_phase: np.ndarray
    rough_amp: np.ndarray

    @classmethod
    def fit(cls, poles: np.ndarray, origin: np.ndarray, cfg: TwinConfig, rng: np.random.Generator) -> "Terrain":
        """Kernel-smoothed pole z on a 5 m grid (sigma 20 m), 0 at `origin`, plus waves."""
        lo, hi = poles[:, :2].min(0) - 300, poles[:, :2].max(0) + 300
        gx, gy = np.arange(lo[0], hi[0], 5.0), np.arange(lo[1], hi[1], 5.0)
        grid = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
        tree = cKDTree(poles[:, :2])
        # Gaussian weights of the poles within 60 m; a weak prior on the mean where none are.
        idx = tree.query_ball_point(grid, 60.0)
        z = poles[:, 2]
        mean = float(np.median(z))
        lengths = np.fromiter((len(i) for i in idx), int, len(idx))
        flat = np.concatenate([np.asarray(i, dtype=int) for i in idx]) if lengths.sum() else np.zeros(0, int)
        owner = np.repeat(np.arange(len(grid)), lengths)
        d2 = ((grid[owner] - poles[flat, :2]) ** 2).sum(1)
        w = np.exp(-d2 / (2 * 20.0 ** 2))
        wsum = np.bincount(owner, w, len(grid)) + 0.05
        values = (np.bincount(owner, w * z[flat], len(grid)) + 0.05 * mean) / wsum
        table = values.reshape(len(gx), len(gy)) * cfg.terrain_relief_scale
        relief = RegularGridInterpolator((gx, gy), table, bounds_error=False, fill_value=None)
        table -= relief(origin[None])[0]
        relief = RegularGridInterpolator((gx, gy), table, bounds_error=False, fill_value=None)
        n = 12
        wavelength = rng.uniform(4.0, 30.0, n)
        angle = rng.uniform(0, 2 * np.pi, n)
        k = (2 * np.pi / wavelength)[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
        amp = cfg.terrain_roughness_m * rng.uniform(0.3, 1.0, n) / np.sqrt(n / 2)
        return cls(relief, k, rng.uniform(0, 2 * np.pi, n), amp)

    def height(self, xy: np.ndarray) -> np.ndarray:
        """Ground z at (N, 2) points."""
        xy = np.atleast_2d(xy)
        waves = np.sin(xy @ self.rough_k.T + self.rough_phase) @ self.rough_amp
        return self.relief(xy) + waves


# --------------------------------------------------------------------------- placement helpers


def _frames_along(path: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Distance of each (N, 2) point to the nearest rectangle (0 inside); inf if none."""
        if not len(self.center):
            return np.full(len(xy), np.inf)
        d = xy[:, None, :] - self.center[None]
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        local = np.stack([d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c], -1)
        out = np.maximum(np.abs(local) - self.half[None], 0)
        return np.linalg.norm(out, axis=-1).min(axis=1)


def _rect_points(center, half, yaw, spacing=1.0) -> np.ndarray:
    """Points filling one rectangle on a grid, for its clearance to the path and poles."""
    nx, ny = max(int(2 * half[0] / spacing), 1) + 1, max(int(2 * half[1] / spacing), 1) + 1
    u, v = np.meshgrid(np.linspace(-half[0], half[0], nx), np.linspace(-half[1], half[1], ny))
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([center[0] + u.ravel() * c - v.ravel() * s, center[1] + u.ravel() * s + v.ravel() * c])


# --------------------------------------------------------------------------- world


@dataclass
class World:
    """The static world and the per-session variations, ready to be meshed."""

    cfg: TwinConfig
    sessions: list[str]
    terrain: Terrain
    poles: pd.DataFrame  # poles_gt.csv rows plus geometry extras
    objects: pd.DataFrame  # every non-pole object: object_id, class, x, y, z, size, yaw, sessions
    parts: dict[str, list[dict]]  # mesh batches: 'static' and one list per session
    bounds: np.ndarray  # (2, 2) min/max xy of the meshed area
    corridor_path: np.ndarray  # the driven polylines (union), for terrain culling

    def scene(self, session_index: int) -> dict[str, np.ndarray]:
        """Flat triangle arrays of the scene seen in one session."""
        soup = MeshSoup()
        self._terrain_mesh(soup)
        for batch in self.parts["static"] + self.parts[self.sessions[session_index]]:
            kind = batch.pop("kind")
            getattr(soup, kind)(**batch)
            batch["kind"] = kind
        return soup.arrays()

    def _terrain_mesh(self, soup: MeshSoup) -> None:
        cell = self.cfg.terrain_cell_m
        (x0, y0), (x1, y1) = self.bounds
        gx, gy = np.arange(x0, x1 + cell, cell), np.arange(y0, y1 + cell, cell)
        nx, ny = len(gx), len(gy)
        xy = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
        z = self.terrain.height(xy)
        i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
        i, j = i.ravel(), j.ravel()
        centers = np.column_stack([gx[i] + cell / 2, gy[j] + cell / 2])
        dist, _ = cKDTree(self.corridor_path).query(centers, distance_upper_bound=self.cfg.corridor_m + 25)
        keep = np.isfinite(dist)
        i, j, dist = i[keep], j[keep], dist[keep]
        a, b, c, d = i * ny + j, (i + 1) * ny + j, (i + 1) * ny + j + 1, i * ny + j + 1
        faces = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
        # Paved walkway under and beside the route, grass elsewhere.
        material = np.where(dist < 1.6, MATERIAL_ID["concrete"], MATERIAL_ID["grass"])
        soup.grid(np.column_stack([xy, z]), faces, TERRAIN_ID, CLASS_ID["ground"], np.tile(material, 2))


def build_world(cfg: TwinConfig, sessions: list[str], seed: int, routes_xy: list[np.ndarray],
                poles_raw: np.ndarray, origin: np.ndarray) -> World:
    """Place poles and surroundings about the driven `routes_xy` (one polyline per session)."""
    rng = np.random.default_rng([seed, 1])
    terrain = Terrain.fit(poles_raw, origin, cfg, rng)
    corridor = np.vstack(routes_xy)
    path_tree = cKDTree(corridor)
    parts: dict[str, list[dict]] = {"static": []}
    for s in sessions:
        parts[s] = []
    objects: list[dict] = []
    next_id = [OTHER_ID_BASE]

    def new_id() -> int:
        next_id[0] += 1
        return next_id[0] - 1

    # ---------------------------------------------------------------- poles
    n_poles = len(poles_raw)
    shares = np.asarray(cfg.pole_type_shares, float)
    types = rng.choice(len(POLE_TYPES), n_poles, p=shares / shares.sum())
    radius = np.empty(n_poles)
    height = np.empty(n_poles)
    for t, name in enumerate(POLE_TYPES):
        m = types == t
        (r0, r1), (h0, h1), _ = POLE_DIMENSIONS[name]
        radius[m] = rng.uniform(r0, r1, m.sum())
        height[m] = rng.uniform(h0, h1, m.sum())
    z_base = terrain.height(poles_raw[:, :2])
    # Session presence: a few poles exist in one session only (removed / added).
    presence = np.ones((n_poles, len(sessions)), bool)
    if len(sessions) > 1:
        n_change = int(round(cfg.pole_change_fraction * n_poles))
        changed = rng.choice(n_poles, n_change, replace=False)
        half = n_change // 2
        presence[changed[:half], 1:] = False  # removed after the first session
        presence[changed[half:], 0] = False  # added after the first session
    pole_id = np.arange(1, n_poles + 1)
    poles = pd.DataFrame({
        "pole_id": pole_id, "x": poles_raw[:, 0], "y": poles_raw[:, 1], "z_base": z_base,
        "radius": radius, "height": height, "type": [POLE_TYPES[t] for t in types],
    })
    for k, s in enumerate(sessions):
        poles[f"in_{s}"] = presence[:, k]
    d_path, _ = path_tree.query(poles_raw[:, :2])
    meshed = d_path < cfg.corridor_m + 20
    poles["attachment"] = ""
    _pole_parts(cfg, rng, poles, meshed, presence, sessions, parts, path_tree, corridor)

    pole_xy = poles_raw[:, :2]
    pole_tree = cKDTree(pole_xy)

    # ---------------------------------------------------------------- placement along the path
    s_arc, tangent, normal = _frames_along(corridor)
    route_length = _frames_along(routes_xy[0])[0][-1]  # the first session's route (m)
    clear = cfg.path_clearance_m + cfg.test_lateral_offset_m

    def candidates(n: int, off_lo: float, off_hi: float):
        """n random spots beside the path: xy, local path yaw."""
        k = rng.integers(0, len(corridor), n)
        side = rng.choice([-1.0, 1.0], n)
        off = rng.uniform(off_lo, off_hi, n)
        xy = corridor[k] + (side * off)[:, None] * normal[k]
        yaw = np.arctan2(tangent[k, 1], tangent[k, 0])
        return xy, yaw, side, k

    def free(xy: np.ndarray, path_clear: float, pole_clear: float, foot_clear: float) -> np.ndarray:
        ok = path_tree.query(xy)[0] >= path_clear
        ok &= pole_tree.query(xy)[0] >= pole_clear
        ok &= footprints.distance(xy) >= foot_clear
        return ok

    def count(density: float) -> int:
        return int(rng.poisson(density * route_length / 100.0))

    # Buildings: greedy, each checked against path, poles and earlier buildings.
    footprints = Footprints(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
    b_center, b_half, b_yaw, b_height = [], [], [], []
    n_target = count(cfg.building_density)
    n_b = n_target * 25  # candidates: most are rejected (the real poles are dense near the path)
    cxy, cyaw, cside, ck = candidates(n_b, 0, 1)
    for i in range(n_b):
        half = np.array([rng.uniform(6, 30), rng.uniform(5, 15)])
        setback = cfg.building_setback_m + rng.exponential(14.0)
        center = corridor[ck[i]] + cside[i] * (setback + half[1]) * normal[ck[i]]
        yaw = cyaw[i] + rng.normal(0, 0.08)
        pts = _rect_points(center, half, yaw, 1.0)
        if path_tree.query(pts)[0].min() < cfg.building_setback_m:
            continue
        if pole_tree.query(pts)[0].min() < 1.5:
            continue
        if footprints.distance(pts).min() < 5.0:
            continue
        b_center.append(center), b_half.append(half), b_yaw.append(yaw)
        b_height.append(rng.choice([rng.uniform(4, 9), rng.uniform(9, 18)], p=[0.6, 0.4]))  # 1-2 and 3-5 storeys
        footprints = Footprints(np.array(b_center), np.array(b_half), np.array(b_yaw))
        if len(b_center) >= n_target:
            break
    if b_center:
        bc, bh, by, bz = np.array(b_center), np.array(b_half), np.array(b_yaw), np.array(b_height)
        # Stand each building on the lowest ground under its footprint (no floating corners).
        zb = np.array([terrain.height(_rect_points(c, h, y, 4.0)).min() for c, h, y in zip(bc, bh, by)])
        ids = np.array([new_id() for _ in bc])
        center3 = np.column_stack([bc, zb - 0.5 + (bz + 0.5) / 2])
        parts["static"].append(dict(kind="boxes", center=center3, size=np.column_stack([2 * bh, bz + 0.5]),
                                    yaw=by, object_id=ids, cls=CLASS_ID["building"], material=MATERIAL_ID["facade"]))
        # Roof structures (plant rooms) on some buildings: breaks the flat-box skyline.
        has = rng.random(len(bc)) < 0.5
        roof = np.column_stack([bc[has], zb[has] + bz[has] + 1.25])
        parts["static"].append(dict(kind="boxes", center=roof, size=np.column_stack([bh[has] * rng.uniform(0.3, 0.8, (has.sum(), 2)), np.full(has.sum(), 2.5)]),
                                    yaw=by[has], object_id=ids[has], cls=CLASS_ID["building"], material=MATERIAL_ID["concrete"]))
        for i in range(len(bc)):
            objects.append(dict(object_id=ids[i], cls="building", x=bc[i, 0], y=bc[i, 1], z=zb[i],
                                length=2 * bh[i, 0], width=2 * bh[i, 1], height=bz[i], yaw=by[i], sessions="all"))

    def ground(xy):
        return terrain.height(xy)

    # Trees: trunk + crown of clumps; trunks are pole-like confusers, crowns change by season.
    # Trees grow in groves and rows: cluster centres beside the path, trees scattered about them.
    n = count(cfg.tree_density)
    n_groves = max(1, n // 4) if n else 0
    centre, _, _, _ = candidates(n_groves, 3.0, 45)
    per = rng.poisson(4.0, n_groves) + 1
    xy = np.repeat(centre, per, axis=0) + rng.normal(0, 6.0, (per.sum(), 2))
    xy = xy[rng.permutation(len(xy))]
    xy = xy[free(xy, clear + 1.0, cfg.pole_clearance_m + 1.0, 3.0)][:n]
    xy = xy[_thin(xy, 3.5)]
    n = len(xy)
    ids = np.array([new_id() for _ in range(n)], dtype=np.int64)
    trunk_r = rng.uniform(0.1, 0.35, n)
    trunk_h = rng.uniform(1.8, 3.5, n)
    crown_r = rng.uniform(1.5, 4.0, n)
    zg = ground(xy)
    parts["static"].append(dict(kind="cylinders", base=np.column_stack([xy, zg - 0.2]), radius=trunk_r,
                                height=trunk_h + crown_r * 0.8 + 0.2, object_id=ids, cls=CLASS_ID["tree_trunk"], material=MATERIAL_ID["bark"]))
    n_clump = 10
    clump_dir = rng.normal(size=(n, n_clump, 3))
    clump_dir /= np.linalg.norm(clump_dir, axis=-1, keepdims=True)
    clump_dist = rng.uniform(0.2, 0.65, (n, n_clump))
    clump_size = rng.uniform(0.4, 0.6, (n, n_clump))
    clump_u = rng.random((n, n_clump))  # presence threshold: sessions with density > u keep it
    for k, s in enumerate(sessions):
        scale = cfg.foliage_scale[min(k, len(cfg.foliage_scale) - 1)]
        density = cfg.foliage_density[min(k, len(cfg.foliage_density) - 1)]
        r = crown_r * scale
        centre = np.column_stack([xy, zg + trunk_h + crown_r * 0.8])
        c = centre[:, None, :] + clump_dir * (clump_dist * r[:, None])[..., None] * np.array([1, 1, 0.8])
        radii = (clump_size * r[:, None])[..., None] * np.array([1, 1, 0.85])
        keep = clump_u < density
        keep[:, 0] = True  # every tree keeps a core clump
        parts[s].append(dict(kind="ellipsoids", center=c[keep], radii=radii[keep],
                             object_id=np.repeat(ids[:, None], n_clump, 1)[keep], cls=CLASS_ID["tree_crown"], material=MATERIAL_ID["foliage"]))
    for i in range(n):
        objects.append(dict(object_id=ids[i], cls="tree", x=xy[i, 0], y=xy[i, 1], z=zg[i], length=2 * crown_r[i],
                            width=2 * trunk_r[i], height=trunk_h[i] + 1.8 * crown_r[i], yaw=0.0, sessions="all"))
    tree_xy = xy

    # Bushes (foliage: size by season).
    n = count(cfg.bush_density)
    xy, _, _, _ = candidates(n * 2, 2.2, 20)
    xy = xy[free(xy, clear + 0.6, cfg.pole_clearance_m, 1.5)][:n]
    n = len(xy)
    ids = np.array([new_id() for _ in range(n)], dtype=np.int64)
    br = np.column_stack([rng.uniform(0.4, 1.3, n), rng.uniform(0.4, 1.3, n), rng.uniform(0.3, 0.8, n)])
    zg = ground(xy)
    for k, s in enumerate(sessions):
        scale = cfg.foliage_scale[min(k, len(cfg.foliage_scale) - 1)]
        parts[s].append(dict(kind="ellipsoids", center=np.column_stack([xy, zg + br[:, 2] * scale * 0.7]),
                             radii=br * scale, object_id=ids, cls=CLASS_ID["bush"], material=MATERIAL_ID["foliage"]))
    for i in range(n):
        objects.append(dict(object_id=ids[i], cls="bush", x=xy[i, 0], y=xy[i, 1], z=zg[i], length=2 * br[i, 0],
                            width=2 * br[i, 1], height=2 * br[i, 2], yaw=0.0, sessions="all"))

    # Linear things parallel to the path: low walls and fences.
    for kind, density, (off_lo, off_hi), (len_lo, len_hi) in (
            ("wall", cfg.wall_density, (2.5, 9), (5, 25)), ("fence", cfg.fence_density, (3, 12), (8, 40))):
        n = count(density)
        cxy, cyaw, _, _ = candidates(n * 3, off_lo, off_hi)
        placed = 0
        for i in range(len(cxy)):
            if placed >= n:
                break
            half_len = rng.uniform(len_lo, len_hi) / 2
            pts = _rect_points(cxy[i], (half_len, 0.2), cyaw[i], 0.8)
            if path_tree.query(pts)[0].min() < clear or pole_tree.query(pts)[0].min() < cfg.pole_clearance_m:
                continue
            if footprints.distance(pts).min() < 1.0 or (len(tree_xy) and cKDTree(tree_xy).query(pts)[0].min() < 0.8):
                continue
            placed += 1
            oid = new_id()
            zg = ground(pts).min()
            if kind == "wall":
                h = rng.uniform(0.5, 1.2)
                parts["static"].append(dict(kind="boxes", center=[[*cxy[i], zg - 0.2 + (h + 0.2) / 2]], size=[[2 * half_len, 0.3, h + 0.2]],
                                            yaw=cyaw[i], object_id=oid, cls=CLASS_ID["wall"], material=MATERIAL_ID["concrete"]))
            else:
                h = rng.uniform(1.1, 1.8)
                n_post = int(2 * half_len / 2.5) + 1
                u = np.linspace(-half_len, half_len, n_post)
                dirv = np.array([np.cos(cyaw[i]), np.sin(cyaw[i])])
                posts = cxy[i] + u[:, None] * dirv
                parts["static"].append(dict(kind="cylinders", base=np.column_stack([posts, ground(posts) - 0.1]), radius=0.035,
                                            height=h + 0.1, object_id=oid, cls=CLASS_ID["fence"], material=MATERIAL_ID["metal"]))
                rails = np.array([[*cxy[i], zg + h - 0.05], [*cxy[i], zg + 0.35]])
                parts["static"].append(dict(kind="boxes", center=rails, size=[[2 * half_len, 0.04, 0.05]] * 2, yaw=cyaw[i],
                                            object_id=oid, cls=CLASS_ID["fence"], material=MATERIAL_ID["metal"]))
            footprints = Footprints(np.vstack([footprints.center, cxy[i][None]]),
                                    np.vstack([footprints.half, [[half_len, 0.2]]]), np.append(footprints.yaw, cyaw[i]))
            objects.append(dict(object_id=oid, cls=kind, x=cxy[i, 0], y=cxy[i, 1], z=zg, length=2 * half_len,
                                width=0.3, height=h, yaw=cyaw[i], sessions="all"))

    # Street furniture: benches and bike racks, facing the path.
    for kind, density in (("bench", cfg.bench_density), ("bike_rack", cfg.bike_rack_density)):
        n = count(density)
        xy, yaw, _, _ = candidates(n * 3, 2.2, 6)
        ok = free(xy, clear, cfg.pole_clearance_m + 0.5, 1.0)
        xy, yaw = xy[ok][:n], yaw[ok][:n]
        for i in range(len(xy)):
            oid = new_id()
            zg = ground(xy[i][None])[0]
            dirv = np.array([np.cos(yaw[i]), np.sin(yaw[i])])
            side = np.array([-dirv[1], dirv[0]])
            if kind == "bench":
                parts["static"].append(dict(kind="boxes", center=[[*xy[i], zg + 0.42], [*(xy[i] + 0.22 * side), zg + 0.7]],
                                            size=[[1.8, 0.45, 0.06], [1.8, 0.05, 0.42]], yaw=yaw[i], object_id=oid,
                                            cls=CLASS_ID["bench"], material=MATERIAL_ID["wood"]))
                parts["static"].append(dict(kind="boxes", center=[[*(xy[i] - 0.8 * dirv), zg + 0.2], [*(xy[i] + 0.8 * dirv), zg + 0.2]],
                                            size=[[0.06, 0.45, 0.42]] * 2, yaw=yaw[i], object_id=oid,
                                            cls=CLASS_ID["bench"], material=MATERIAL_ID["metal"]))
                length = 1.8
            else:
                k = int(rng.integers(3, 7))
                u = (np.arange(k) - (k - 1) / 2) * 0.8
                feet = xy[i] + u[:, None] * dirv
                legs = np.vstack([feet + 0.3 * side, feet - 0.3 * side])
                parts["static"].append(dict(kind="boxes", center=np.column_stack([legs, np.full(len(legs), zg + 0.4)]),
                                            size=[0.05, 0.05, 0.8], yaw=yaw[i], object_id=oid,
                                            cls=CLASS_ID["bike_rack"], material=MATERIAL_ID["metal"]))
                parts["static"].append(dict(kind="boxes", center=np.column_stack([feet, np.full(k, zg + 0.8)]),
                                            size=[0.05, 0.65, 0.05], yaw=yaw[i], object_id=oid,
                                            cls=CLASS_ID["bike_rack"], material=MATERIAL_ID["metal"]))
                length = 0.8 * k
            objects.append(dict(object_id=oid, cls=kind, x=xy[i, 0], y=xy[i, 1], z=zg, length=length,
                                width=0.6, height=0.8, yaw=yaw[i], sessions="all"))

    # Per session: parked cars (in rows along the path) and pedestrians, drawn anew each day.
    for k, s in enumerate(sessions):
        srng = np.random.default_rng([seed, 2, k])
        n_rows = int(srng.poisson(cfg.car_density * route_length / 100.0 / 4)) if cfg.car_density > 0 else 0
        centers, yaws = [], []
        for _ in range(n_rows):
            i0 = int(srng.integers(0, len(corridor)))
            side = srng.choice([-1.0, 1.0])
            off = srng.uniform(4.0, 12.0)
            for j in range(int(srng.integers(1, 8))):
                i = min(i0 + int(j * 2.7 / 0.55), len(corridor) - 1)
                if srng.random() < 0.25:
                    continue  # gaps in the row
                centers.append(corridor[i] + side * off * normal[i])
                yaws.append(np.arctan2(tangent[i, 1], tangent[i, 0]) + srng.normal(0, 0.05))
        if centers:
            xy, yaw = np.array(centers), np.array(yaws)
            ok = free(xy, clear + 1.2, cfg.pole_clearance_m + 1.2, 1.5)
            if len(tree_xy):
                ok &= cKDTree(tree_xy).query(xy)[0] > 2.5
            xy, yaw = xy[ok], yaw[ok]
            ids = np.array([new_id() for _ in range(len(xy))], dtype=np.int64)
            zg = ground(xy)
            dirv = np.column_stack([np.cos(yaw), np.sin(yaw)])
            parts[s].append(dict(kind="boxes", center=np.column_stack([xy, zg + 0.65]), size=[4.5, 1.8, 0.8],
                                 yaw=yaw, object_id=ids, cls=CLASS_ID["car"], material=MATERIAL_ID["car_paint"]))
            parts[s].append(dict(kind="boxes", center=np.column_stack([xy - 0.3 * dirv, zg + 1.3]), size=[2.4, 1.6, 0.55],
                                 yaw=yaw, object_id=ids, cls=CLASS_ID["car"], material=MATERIAL_ID["glass"]))
            for i in range(len(xy)):
                objects.append(dict(object_id=ids[i], cls="car", x=xy[i, 0], y=xy[i, 1], z=zg[i], length=4.5,
                                    width=1.8, height=1.6, yaw=yaw[i], sessions=s))
        n = int(srng.poisson(cfg.pedestrian_density * route_length / 100.0))
        k_ = srng.integers(0, len(corridor), n)
        off = srng.choice([-1.0, 1.0], n) * srng.uniform(clear, 10.0, n)
        xy = corridor[k_] + off[:, None] * normal[k_]
        xy = xy[free(xy, clear, cfg.pole_clearance_m, 0.5)]
        ids = np.array([new_id() for _ in range(len(xy))], dtype=np.int64)
        zg = ground(xy)
        yaw = srng.uniform(0, 2 * np.pi, len(xy))
        tall = srng.uniform(0.9, 1.1, len(xy))
        parts[s].append(dict(kind="boxes", center=np.column_stack([xy, zg + 0.45 * tall]), size=np.column_stack([0.32 * tall, 0.22 * tall, 0.9 * tall]),
                             yaw=yaw, object_id=ids, cls=CLASS_ID["pedestrian"], material=MATERIAL_ID["clothing"]))
        parts[s].append(dict(kind="boxes", center=np.column_stack([xy, zg + 1.22 * tall]), size=np.column_stack([0.45 * tall, 0.26 * tall, 0.64 * tall]),
                             yaw=yaw, object_id=ids, cls=CLASS_ID["pedestrian"], material=MATERIAL_ID["clothing"]))
        parts[s].append(dict(kind="ellipsoids", center=np.column_stack([xy, zg + 1.65 * tall]), radii=np.column_stack([0.1 * tall, 0.1 * tall, 0.12 * tall]),
                             object_id=ids, cls=CLASS_ID["pedestrian"], material=MATERIAL_ID["clothing"]))
        for i in range(len(xy)):
            objects.append(dict(object_id=ids[i], cls="pedestrian", x=xy[i, 0], y=xy[i, 1], z=zg[i], length=0.45,
                                width=0.3, height=1.75 * tall[i], yaw=yaw[i], sessions=s))

    margin = cfg.corridor_m + 20
    bounds = np.array([corridor.min(0) - margin, corridor.max(0) + margin])
    frame = pd.DataFrame(objects, columns=["object_id", "cls", "x", "y", "z", "length", "width", "height", "yaw", "sessions"])
    frame = frame.rename(columns={"cls": "class"})
    return World(cfg, list(sessions), terrain, poles, frame, parts, bounds, corridor)


def _thin(xy: np.ndarray, spacing: float) -> np.ndarray:
    """Mask keeping points at least `spacing` apart (first come, first kept)."""
    keep = np.ones(len(xy), bool)
    if len(xy) < 2:
        return keep
    pairs = cKDTree(xy).query_pairs(spacing, output_type="ndarray")
    for i, j in pairs[np.argsort(pairs[:, 1])]:
        if keep[i] and keep[j]:
            keep[j] = False
    return keep


def _pole_parts(cfg, rng, poles, meshed, presence, sessions, parts, path_tree, corridor) -> None:
    """Shafts and attachments of every pole near the route, per session presence."""
    n = len(poles)
    xy = poles[["x", "y"]].to_numpy()
    zb = poles["z_base"].to_numpy()
    r = poles["radius"].to_numpy()
    h = poles["height"].to_numpy()
    ptype = poles["type"].to_numpy()
    ids = poles["pole_id"].to_numpy()
    _, nearest = path_tree.query(xy)
    to_path = corridor[nearest] - xy
    face_yaw = np.arctan2(to_path[:, 1], to_path[:, 0])  # attachments face the path
    u = rng.random((n, 4))
    attach = np.array([""] * n, dtype=object)
    shaft_material = np.array([MATERIAL_ID[POLE_DIMENSIONS[t][2]] for t in ptype])
    # Each batch collects (center, size, yaw, ids, material) for boxes, per pole.
    boxes = {"center": [], "size": [], "yaw": [], "id": [], "mat": [], "pole": [], "cls": []}

    def box(mask, center, size, yaw, material, cls="pole_attachment"):
        k = np.flatnonzero(mask)
        boxes["center"].append(center[k]), boxes["size"].append(np.broadcast_to(size, (n, 3))[k])
        boxes["yaw"].append(yaw[k]), boxes["id"].append(ids[k]), boxes["pole"].append(k)
        boxes["mat"].append(np.full(len(k), MATERIAL_ID[material])), boxes["cls"].append(np.full(len(k), CLASS_ID[cls]))

    fwd = np.column_stack([np.cos(face_yaw), np.sin(face_yaw)])
    top = zb + h
    # utility: cross-arm near the top (most), transformer or box (some)
    m = (ptype == "utility") & (u[:, 0] < 0.7)
    box(m, np.column_stack([xy, top - 0.4]), [0.12, 2.4, 0.12], face_yaw, "wood")
    attach[m] = "crossarm"
    m2 = (ptype == "utility") & (u[:, 1] < cfg.pole_attachment_prob)
    box(m2, np.column_stack([xy + (r + 0.3)[:, None] * fwd, zb + 0.65 * h]), [0.55, 0.55, 0.9], face_yaw, "painted_metal")
    attach[m2] = np.where(attach[m2] == "", "transformer", attach[m2] + "+transformer")
    # lamp: an arm with a head over the path (most), else a post-top lantern
    m = (ptype == "lamp") & (u[:, 0] < 0.6)
    arm = rng.uniform(1.0, 2.0, n)
    box(m, np.column_stack([xy + (arm / 2)[:, None] * fwd, top - 0.05]), np.column_stack([arm, np.full(n, 0.08), np.full(n, 0.08)]), face_yaw, "painted_metal")
    box(m, np.column_stack([xy + arm[:, None] * fwd, top - 0.15]), [0.55, 0.28, 0.16], face_yaw, "painted_metal")
    attach[m] = "arm+head"
    mt = (ptype == "lamp") & ~m
    box(mt, np.column_stack([xy, top + 0.25]), [0.38, 0.38, 0.5], face_yaw, "painted_metal")
    attach[mt] = "lantern"
    # sign: a plate near the top (always), sometimes a second one
    m = ptype == "sign"
    plate_w = rng.uniform(0.45, 0.9, n)
    plate_h = rng.uniform(0.45, 0.9, n)
    side_yaw = face_yaw + np.pi / 2  # plate faces the path: its long axis is across the view line
    box(m, np.column_stack([xy + (r + 0.03)[:, None] * fwd, top - plate_h / 2]), np.column_stack([plate_w, np.full(n, 0.03), plate_h]), side_yaw, "retroreflective")
    attach[m] = "sign"
    m2 = m & (u[:, 2] < 0.3)
    box(m2, np.column_stack([xy + (r + 0.03)[:, None] * fwd, top - plate_h - 0.35]), [0.6, 0.03, 0.3], side_yaw, "retroreflective")
    attach[m2] = "sign+sign"
    # lamp/column/utility: a few carry a sign or an electrical box at head height
    m = (ptype != "sign") & (u[:, 3] < cfg.pole_attachment_prob * 0.6)
    box(m, np.column_stack([xy + (r + 0.12)[:, None] * fwd, zb + rng.uniform(1.2, 1.8, n)]), [0.3, 0.22, 0.5], face_yaw, "painted_metal")
    attach[m] = np.where(attach[m] == "", "box", attach[m] + "+box")
    poles["attachment"] = attach

    cat = {k: np.concatenate(v) if v and len(v[0].shape) else np.zeros(0) for k, v in boxes.items()}
    for k, s in enumerate(sessions):
        here = meshed & presence[:, k]
        parts[s].append(dict(kind="cylinders", base=np.column_stack([xy[here], zb[here] - 0.3]), radius=r[here],
                             height=h[here] + 0.3, object_id=ids[here], cls=CLASS_ID["pole"], material=shaft_material[here]))
        sel = here[cat["pole"].astype(int)]
        parts[s].append(dict(kind="boxes", center=cat["center"][sel], size=cat["size"][sel], yaw=cat["yaw"][sel],
                             object_id=cat["id"][sel], cls=cat["cls"][sel], material=cat["mat"][sel]))
