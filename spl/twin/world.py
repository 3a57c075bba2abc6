"""The twin's world: real NCLT poles and path, procedural campus surroundings, terrain.

Everything is drawn from one seed. Static things (terrain, buildings, trunks, walls, fences,
benches, bike racks, pole geometry) are shared by all sessions; what changes between days
(foliage, parked cars, pedestrians, a few poles) is drawn per session.

`build_world` runs one placement step per object kind (spl/twin/objects/: `place_poles`, then
`objects.STEPS`: buildings, trees, bushes, walls and fences, street furniture, then per session
parked cars and pedestrians), on the terrain of spl/twin/terrain.py. The steps share a `Placement` context: the
static steps draw in turn from one generator, so their order is part of the world (moving a
step, or a draw within one, changes every later object), and later steps keep clear of what
earlier ones placed: the poles, the footprints of buildings, walls and fences, and (for walls,
fences and cars) the tree trunks. Their sizes, ranges and probabilities are named in
`spl/twin/layout.py`; densities and the shared clearances are TwinConfig fields.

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
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from spl.errors import InputFormatError
from spl.geometry import libm

# The placement numbers, by object kind; POLE_TYPES, POLE_DIMENSIONS, OTHER_ID_BASE and
# TERRAIN_ID are also part of this module's interface.
from spl.twin import layout
from spl.twin.layout import POLE_DIMENSIONS, POLE_TYPES  # noqa: F401 (part of this module's interface)
from spl.twin.meshes import CLASS_ID, MATERIAL_ID, MeshSoup
from spl.twin.objects import STEPS, Placement, frames_along, place_poles, place_session_cars_and_pedestrians
from spl.twin.terrain import Terrain

if TYPE_CHECKING:  # annotations only: keeps this module importable wherever TwinConfig lives
    from spl.config import TwinConfig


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


def load_real_route(name: str) -> np.ndarray:
    """(N, 2) NCLT's recorded route of one session in W (`twin.session_route` "real:<date>"): the
    ground-truth positions of its Polex local maps, one per ~1.5 m (spl/data/nclt_polex/<date>/)."""
    date = name.removeprefix("real:")
    path = Path(str(resources.files("spl") / "data" / "nclt_polex" / date / "globalmap_3_6_7.npz"))
    return load_array(path, "mappos", 2)[:, :2]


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
    seed: int = 0  # the world's seed (each session's lost ground draws from it)

    def scene(self, session_index: int) -> dict[str, np.ndarray]:
        """Flat triangle arrays of the scene seen in one session."""
        soup = MeshSoup()
        self._terrain_mesh(soup, session_index)
        for batch in self.parts["static"] + self.parts[self.sessions[session_index]]:
            kind = batch.pop("kind")
            getattr(soup, kind)(**batch)
            batch["kind"] = kind
        return soup.arrays()

    def _terrain_mesh(self, soup: MeshSoup, session_index: int) -> None:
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
        share = self.cfg.session_value("ground_loss_share", session_index)
        if share > 0:
            sigma = self.cfg.ground_loss_patch_m / cell
            lost = lost_ground((nx - 1, ny - 1), (i, j), share, sigma, self.seed, session_index)
            material = np.where(lost, MATERIAL_ID["no_return"], material)
        soup.grid(np.column_stack([xy, z]), faces, layout.TERRAIN_ID, CLASS_ID["ground"], np.tile(material, 2))


def build_world(
    cfg: TwinConfig,
    sessions: list[str],
    seed: int,
    routes_xy: list[np.ndarray],
    poles_raw: np.ndarray,
    origin: np.ndarray,
) -> World:
    """Place poles and surroundings about the driven `routes_xy` (one polyline per session)."""
    rng = np.random.default_rng([seed, layout.RNG_STREAM_STATIC])
    terrain = Terrain.fit(poles_raw, origin, cfg, rng)
    corridor = np.vstack(routes_xy)
    _, tangent, normal = frames_along(corridor)
    p = Placement(
        cfg=cfg,
        rng=rng,
        terrain=terrain,
        sessions=sessions,
        corridor=corridor,
        tangent=tangent,
        normal=normal,
        path_tree=cKDTree(corridor),
        route_length=frames_along(routes_xy[0])[0][-1],
        clear=cfg.path_clearance_m + max(abs(v) for v in cfg.lateral_offset_m),
        parts={"static": [], **{s: [] for s in sessions}},
        seed=seed,
    )
    # The order is part of the world: each step draws from `rng` after the one before.
    poles = place_poles(p, poles_raw)
    for step in STEPS:
        step(p)
    place_session_cars_and_pedestrians(p, seed)

    margin = cfg.corridor_m + layout.MESH_MARGIN_M
    bounds = np.array([corridor.min(0) - margin, corridor.max(0) + margin])
    frame = pd.DataFrame(
        p.objects, columns=["object_id", "cls", "x", "y", "z", "length", "width", "height", "yaw", "sessions"]
    )
    frame = frame.rename(columns={"cls": "class"})
    return World(cfg, list(sessions), terrain, poles, frame, p.parts, bounds, corridor, seed)


def lost_ground(
    shape: tuple[int, int], cells: tuple[np.ndarray, np.ndarray], share: float, sigma_cells: float, seed: int, k: int
) -> np.ndarray:
    """(len(cells[0]),) bool: which of the meshed terrain `cells` (indices into a grid of `shape`)
    return nothing in session k: white noise on the grid, smoothed by a Gaussian of `sigma_cells`,
    below its `share` quantile over the meshed cells (so `share` of them, in patches)."""
    rng = np.random.default_rng([seed, layout.RNG_STREAM_GROUND_LOSS, k])
    field = libm.gaussian_filter(rng.standard_normal(shape), sigma_cells)[cells]
    return field < np.quantile(field, share)
