"""The twin's placement steps: where each kind of object goes and how it is meshed.

`build_world` (spl/twin/world.py) runs them in a fixed order: poles, buildings, trees,
bushes, walls and fences, street furniture, then per session parked cars and pedestrians.
Every step draws from the world's one random generator, so the order is part of the world;
sizes and densities are named in `spl/twin/layout.py` or are `TwinConfig` fields.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from spl.twin import layout
from spl.twin.meshes import CLASS_ID, MATERIAL_ID

if TYPE_CHECKING:  # annotations only
    from spl.config import TwinConfig
    from spl.twin.world import Terrain

# --------------------------------------------------------------------------- placement helpers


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


def _rect_points(center, half, yaw, spacing=1.0) -> np.ndarray:
    """Points filling one rectangle on a grid, for its clearance to the path and poles."""
    nx, ny = max(int(2 * half[0] / spacing), 1) + 1, max(int(2 * half[1] / spacing), 1) + 1
    u, v = np.meshgrid(np.linspace(-half[0], half[0], nx), np.linspace(-half[1], half[1], ny))
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([center[0] + u.ravel() * c - v.ravel() * s, center[1] + u.ravel() * s + v.ravel() * c])


# --------------------------------------------------------------------------- placement context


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


# --------------------------------------------------------------------------- poles


def _pole_presence(cfg: TwinConfig, rng: np.random.Generator, n_poles: int, n_sessions: int) -> np.ndarray:
    """(poles, sessions) presence: at each session k > 0 a share of the poles not changed before
    changes, half removed from k on, half added at k (absent before)."""
    presence = np.ones((n_poles, n_sessions), bool)
    unchanged = np.arange(n_poles)
    for k in range(1, n_sessions):
        n_change = min(int(round(cfg.session_value("pole_change_fraction", k) * n_poles)), len(unchanged))
        changed = rng.choice(unchanged, n_change, replace=False)
        half = n_change // 2
        presence[changed[:half], k:] = False  # removed from session k on
        presence[changed[half:], :k] = False  # added at session k
        unchanged = np.setdiff1d(unchanged, changed)
    return presence


def place_poles(p: Placement, poles_raw: np.ndarray) -> pd.DataFrame:
    """The real poles: a type and size drawn for each, a few present in one session only."""
    cfg, rng = p.cfg, p.rng
    n_poles = len(poles_raw)
    shares = np.asarray(cfg.pole_type_shares, float)
    types = rng.choice(len(layout.POLE_TYPES), n_poles, p=shares / shares.sum())
    radius = np.empty(n_poles)
    height = np.empty(n_poles)
    for t, name in enumerate(layout.POLE_TYPES):
        m = types == t
        (r0, r1), (h0, h1), _ = layout.POLE_DIMENSIONS[name]
        radius[m] = rng.uniform(r0, r1, m.sum())
        height[m] = rng.uniform(h0, h1, m.sum())
    z_base = p.terrain.height(poles_raw[:, :2])
    presence = _pole_presence(cfg, rng, n_poles, len(p.sessions))
    poles = pd.DataFrame(
        {
            "pole_id": np.arange(1, n_poles + 1),
            "x": poles_raw[:, 0],
            "y": poles_raw[:, 1],
            "z_base": z_base,
            "radius": radius,
            "height": height,
            "type": [layout.POLE_TYPES[t] for t in types],
        }
    )
    for k, s in enumerate(p.sessions):
        poles[f"in_{s}"] = presence[:, k]
    d_path, _ = p.path_tree.query(poles_raw[:, :2])
    meshed = d_path < cfg.corridor_m + layout.MESH_MARGIN_M
    poles["attachment"] = ""
    frame = _PoleFrame.of(p, poles)
    # Rule order matters twice: the rules draw from rng in turn, and labels accumulate.
    _utility_attachments(cfg, frame)
    _lamp_attachments(rng, frame)
    _sign_attachments(rng, frame)
    _head_height_boxes(cfg, rng, frame)
    poles["attachment"] = frame.attach
    _mesh_poles(p, frame, meshed, presence)
    p.pole_tree = cKDTree(poles_raw[:, :2])
    return poles


@dataclass
class _PoleFrame:
    """Per-pole arrays the attachment rules read, and the boxes and labels they add."""

    xy: np.ndarray
    zb: np.ndarray  # ground under the pole
    r: np.ndarray
    h: np.ndarray
    top: np.ndarray
    ptype: np.ndarray
    ids: np.ndarray
    face_yaw: np.ndarray  # towards the nearest path point: attachments face the path
    fwd: np.ndarray  # unit vector of face_yaw
    u: np.ndarray  # (n, 4) uniforms, one column per attachment rule's coin
    attach: np.ndarray  # label per pole, "" or "a+b+..."
    boxes: dict[str, list]  # per batch of attachment boxes: center, size, yaw, id, mat, pole, cls

    @classmethod
    def of(cls, p: Placement, poles: pd.DataFrame) -> _PoleFrame:
        """The frame of the `poles` table, drawing the rules' coins from `p.rng`."""
        xy = poles[["x", "y"]].to_numpy()
        zb = poles["z_base"].to_numpy()
        h = poles["height"].to_numpy()
        _, nearest = p.path_tree.query(xy)
        to_path = p.corridor[nearest] - xy
        face_yaw = np.arctan2(to_path[:, 1], to_path[:, 0])
        n = len(poles)
        return cls(
            xy,
            zb,
            poles["radius"].to_numpy(),
            h,
            zb + h,
            poles["type"].to_numpy(),
            poles["pole_id"].to_numpy(),
            face_yaw,
            np.column_stack([np.cos(face_yaw), np.sin(face_yaw)]),
            p.rng.random((n, 4)),
            np.array([""] * n, dtype=object),
            {"center": [], "size": [], "yaw": [], "id": [], "mat": [], "pole": [], "cls": []},
        )

    def box(self, mask, center, size, yaw, material, cls="pole_attachment") -> None:
        """One box on each masked pole; `center`, `yaw` (and `size` unless one for all) per pole."""
        n = len(self.xy)
        k = np.flatnonzero(mask)
        b = self.boxes
        b["center"].append(center[k]), b["size"].append(np.broadcast_to(size, (n, 3))[k])
        b["yaw"].append(yaw[k]), b["id"].append(self.ids[k]), b["pole"].append(k)
        b["mat"].append(np.full(len(k), MATERIAL_ID[material])), b["cls"].append(np.full(len(k), CLASS_ID[cls]))

    def label(self, mask, name: str) -> None:
        """Add `name` to the masked poles' attachment labels."""
        self.attach[mask] = np.where(self.attach[mask] == "", name, self.attach[mask] + "+" + name)


def _utility_attachments(cfg: TwinConfig, f: _PoleFrame) -> None:
    """Utility poles: a cross-arm near the top (most), a transformer (some)."""
    utility = f.ptype == "utility"
    m = utility & (f.u[:, 0] < layout.CROSSARM_PROB)
    f.box(m, np.column_stack([f.xy, f.top - layout.CROSSARM_DROP_M]), layout.CROSSARM_SIZE_M, f.face_yaw, "wood")
    f.label(m, "crossarm")
    m = utility & (f.u[:, 1] < cfg.pole_attachment_prob)
    center = np.column_stack(
        [f.xy + (f.r + layout.TRANSFORMER_GAP_M)[:, None] * f.fwd, f.zb + layout.TRANSFORMER_HEIGHT_FRACTION * f.h]
    )
    f.box(m, center, layout.TRANSFORMER_SIZE_M, f.face_yaw, "painted_metal")
    f.label(m, "transformer")


def _lamp_attachments(rng: np.random.Generator, f: _PoleFrame) -> None:
    """Lamp poles: an arm with a head over the path (most), else a post-top lantern."""
    n = len(f.xy)
    lamp = f.ptype == "lamp"
    m = lamp & (f.u[:, 0] < layout.LAMP_ARM_PROB)
    arm = rng.uniform(*layout.LAMP_ARM_LENGTH_M, n)
    section = np.full(n, layout.LAMP_ARM_SECTION_M)
    f.box(
        m,
        np.column_stack([f.xy + (arm / 2)[:, None] * f.fwd, f.top - layout.LAMP_ARM_DROP_M]),
        np.column_stack([arm, section, section]),
        f.face_yaw,
        "painted_metal",
    )
    f.box(
        m,
        np.column_stack([f.xy + arm[:, None] * f.fwd, f.top - layout.LAMP_HEAD_DROP_M]),
        layout.LAMP_HEAD_SIZE_M,
        f.face_yaw,
        "painted_metal",
    )
    f.label(m, "arm+head")
    m = lamp & ~m
    f.box(
        m,
        np.column_stack([f.xy, f.top + layout.LANTERN_SIZE_M[2] / 2]),
        layout.LANTERN_SIZE_M,
        f.face_yaw,
        "painted_metal",
    )
    f.label(m, "lantern")


def _sign_attachments(rng: np.random.Generator, f: _PoleFrame) -> None:
    """Sign poles: a plate near the top (always), sometimes a second one below it."""
    n = len(f.xy)
    m = f.ptype == "sign"
    plate_w = rng.uniform(*layout.SIGN_PLATE_SIDE_M, n)
    plate_h = rng.uniform(*layout.SIGN_PLATE_SIDE_M, n)
    side_yaw = f.face_yaw + np.pi / 2  # plate faces the path: its long axis is across the view line
    front = f.xy + (f.r + layout.SIGN_PLATE_GAP_M)[:, None] * f.fwd
    plate = np.column_stack([plate_w, np.full(n, layout.SIGN_PLATE_THICKNESS_M), plate_h])
    f.box(m, np.column_stack([front, f.top - plate_h / 2]), plate, side_yaw, "retroreflective")
    f.label(m, "sign")
    m = m & (f.u[:, 2] < layout.SECOND_SIGN_PROB)
    f.box(
        m,
        np.column_stack([front, f.top - plate_h - layout.SECOND_SIGN_DROP_M]),
        layout.SECOND_SIGN_SIZE_M,
        side_yaw,
        "retroreflective",
    )
    f.label(m, "sign")


def _head_height_boxes(cfg: TwinConfig, rng: np.random.Generator, f: _PoleFrame) -> None:
    """Lamp, column and utility poles: a few carry a sign or an electrical box at head height."""
    m = (f.ptype != "sign") & (f.u[:, 3] < cfg.pole_attachment_prob * layout.POLE_BOX_PROB_SCALE)
    center = np.column_stack(
        [f.xy + (f.r + layout.POLE_BOX_GAP_M)[:, None] * f.fwd, f.zb + rng.uniform(*layout.POLE_BOX_Z_M, len(f.xy))]
    )
    f.box(m, center, layout.POLE_BOX_SIZE_M, f.face_yaw, "painted_metal")
    f.label(m, "box")


def _mesh_poles(p: Placement, f: _PoleFrame, meshed: np.ndarray, presence: np.ndarray) -> None:
    """Shafts and attachment boxes of the meshed poles, in each session where they stand."""
    shaft_material = np.array([MATERIAL_ID[layout.POLE_DIMENSIONS[t][2]] for t in f.ptype])
    cat = {k: np.concatenate(v) if v and len(v[0].shape) else np.zeros(0) for k, v in f.boxes.items()}
    for k, s in enumerate(p.sessions):
        here = meshed & presence[:, k]
        p.parts[s].append(
            dict(
                kind="cylinders",
                base=np.column_stack([f.xy[here], f.zb[here] - layout.POLE_FOOTING_M]),
                radius=f.r[here],
                height=f.h[here] + layout.POLE_FOOTING_M,
                object_id=f.ids[here],
                cls=CLASS_ID["pole"],
                material=shaft_material[here],
            )
        )
        sel = here[cat["pole"].astype(int)]
        p.parts[s].append(
            dict(
                kind="boxes",
                center=cat["center"][sel],
                size=cat["size"][sel],
                yaw=cat["yaw"][sel],
                object_id=cat["id"][sel],
                cls=cat["cls"][sel],
                material=cat["mat"][sel],
            )
        )


# --------------------------------------------------------------------------- buildings


def place_buildings(p: Placement) -> None:
    """Greedy: each candidate is checked against path, poles and the buildings before it."""
    n_target = p.count(p.cfg.building_density)
    n_cand = n_target * layout.BUILDING_CANDIDATES_PER_TARGET
    _, cyaw, cside, ck = p.candidates(n_cand, *layout.BUILDING_CANDIDATE_OFFSET_M)
    placed = []  # (center, half, yaw, height) per building
    for i in range(n_cand):
        half = np.array([p.rng.uniform(*layout.BUILDING_HALF_LENGTH_M), p.rng.uniform(*layout.BUILDING_HALF_WIDTH_M)])
        setback = p.cfg.building_setback_m + p.rng.exponential(layout.BUILDING_EXTRA_SETBACK_MEAN_M)
        center = p.corridor[ck[i]] + cside[i] * (setback + half[1]) * p.normal[ck[i]]
        yaw = cyaw[i] + p.rng.normal(0, layout.BUILDING_YAW_SIGMA_RAD)
        if not _building_fits(p, center, half, yaw):
            continue
        height = p.rng.choice(
            [p.rng.uniform(*layout.BUILDING_LOW_HEIGHT_M), p.rng.uniform(*layout.BUILDING_TALL_HEIGHT_M)],
            p=layout.BUILDING_HEIGHT_CLASS_PROB,
        )
        placed.append((center, half, yaw, height))
        p.footprints = p.footprints.added(center, half, yaw)
        if len(placed) >= n_target:
            break
    if placed:
        _mesh_buildings(p, *(np.array(column) for column in zip(*placed)))


def _building_fits(p: Placement, center: np.ndarray, half: np.ndarray, yaw: float) -> bool:
    """Whether the whole footprint keeps the setback from the path and clears poles and buildings."""
    pts = _rect_points(center, half, yaw, layout.BUILDING_SAMPLE_SPACING_M)
    too_close = (
        p.path_tree.query(pts)[0].min() < p.cfg.building_setback_m
        or p.pole_tree.query(pts)[0].min() < layout.BUILDING_POLE_CLEAR_M
        or p.footprints.distance(pts).min() < layout.BUILDING_GAP_M
    )
    return not too_close


def _mesh_buildings(p: Placement, bc: np.ndarray, bh: np.ndarray, by: np.ndarray, bz: np.ndarray) -> None:
    """Boxes (and some roof structures) for the buildings: centres, half sizes, yaws, heights."""
    # Stand each building on the lowest ground under its footprint (no floating corners).
    zb = np.array(
        [p.terrain.height(_rect_points(c, h, y, layout.BUILDING_GROUND_SAMPLE_M)).min() for c, h, y in zip(bc, bh, by)]
    )
    ids = np.array([p.new_id() for _ in bc])
    center3 = np.column_stack([bc, zb - layout.BUILDING_FOOTING_M + (bz + layout.BUILDING_FOOTING_M) / 2])
    p.parts["static"].append(
        dict(
            kind="boxes",
            center=center3,
            size=np.column_stack([2 * bh, bz + layout.BUILDING_FOOTING_M]),
            yaw=by,
            object_id=ids,
            cls=CLASS_ID["building"],
            material=MATERIAL_ID["facade"],
        )
    )
    has = p.rng.random(len(bc)) < layout.ROOF_STRUCTURE_PROB
    roof = np.column_stack([bc[has], zb[has] + bz[has] + layout.ROOF_STRUCTURE_HEIGHT_M / 2])
    size = np.column_stack(
        [
            bh[has] * p.rng.uniform(*layout.ROOF_STRUCTURE_SCALE, (has.sum(), 2)),
            np.full(has.sum(), layout.ROOF_STRUCTURE_HEIGHT_M),
        ]
    )
    p.parts["static"].append(
        dict(
            kind="boxes",
            center=roof,
            size=size,
            yaw=by[has],
            object_id=ids[has],
            cls=CLASS_ID["building"],
            material=MATERIAL_ID["concrete"],
        )
    )
    for i in range(len(bc)):
        p.objects.append(
            dict(
                object_id=ids[i],
                cls="building",
                x=bc[i, 0],
                y=bc[i, 1],
                z=zb[i],
                length=2 * bh[i, 0],
                width=2 * bh[i, 1],
                height=bz[i],
                yaw=by[i],
                sessions="all",
            )
        )


# --------------------------------------------------------------------------- trees and bushes


def place_trees(p: Placement) -> None:
    """Trunk + crown of clumps; trunks are pole-like confusers, crowns change by season.

    Trees grow in groves and rows: cluster centres beside the path, trees scattered about them.
    """
    cfg, rng = p.cfg, p.rng
    n = p.count(cfg.tree_density)
    n_groves = max(1, n // layout.TREES_PER_GROVE) if n else 0
    centre, _, _, _ = p.candidates(n_groves, *layout.GROVE_OFFSET_M)
    per = rng.poisson(layout.GROVE_EXTRA_TREES_MEAN, n_groves) + 1
    xy = np.repeat(centre, per, axis=0) + rng.normal(0, layout.GROVE_SPREAD_M, (per.sum(), 2))
    xy = xy[rng.permutation(len(xy))]
    ok = p.free(
        xy,
        p.clear + layout.TREE_PATH_EXTRA_CLEAR_M,
        cfg.pole_clearance_m + layout.TREE_POLE_EXTRA_CLEAR_M,
        layout.TREE_FOOTPRINT_CLEAR_M,
    )
    xy = xy[ok][:n]
    xy = xy[_thin(xy, layout.TREE_SPACING_M)]
    n = len(xy)
    ids = np.array([p.new_id() for _ in range(n)], dtype=np.int64)
    trunk_r = rng.uniform(*layout.TRUNK_RADIUS_M, n)
    trunk_h = rng.uniform(*layout.TRUNK_HEIGHT_M, n)
    crown_r = rng.uniform(*layout.CROWN_RADIUS_M, n)
    zg = p.ground(xy)
    p.parts["static"].append(
        dict(
            kind="cylinders",
            base=np.column_stack([xy, zg - layout.TRUNK_FOOTING_M]),
            radius=trunk_r,
            height=trunk_h + crown_r * layout.CROWN_CENTRE_RISE + layout.TRUNK_FOOTING_M,
            object_id=ids,
            cls=CLASS_ID["tree_trunk"],
            material=MATERIAL_ID["bark"],
        )
    )
    _tree_crowns(p, ids, np.column_stack([xy, zg + trunk_h + crown_r * layout.CROWN_CENTRE_RISE]), crown_r)
    for i in range(n):
        p.objects.append(
            dict(
                object_id=ids[i],
                cls="tree",
                x=xy[i, 0],
                y=xy[i, 1],
                z=zg[i],
                length=2 * crown_r[i],
                width=2 * trunk_r[i],
                height=trunk_h[i] + layout.CROWN_TOP_RISE * crown_r[i],
                yaw=0.0,
                sessions="all",
            )
        )
    p.trunk_tree = cKDTree(xy) if n else None


def _tree_crowns(p: Placement, ids: np.ndarray, centre: np.ndarray, crown_r: np.ndarray) -> None:
    """Per session, the crown clumps of each tree, sized and thinned by the season."""
    n = len(ids)
    clump_dir = p.rng.normal(size=(n, layout.CROWN_CLUMPS, 3))
    clump_dir /= np.linalg.norm(clump_dir, axis=-1, keepdims=True)
    clump_dist = p.rng.uniform(*layout.CLUMP_DISTANCE, (n, layout.CROWN_CLUMPS))
    clump_size = p.rng.uniform(*layout.CLUMP_SIZE, (n, layout.CROWN_CLUMPS))
    clump_u = p.rng.random((n, layout.CROWN_CLUMPS))  # presence threshold: sessions with density > u keep it
    for k, s in enumerate(p.sessions):
        r = crown_r * p.cfg.session_value("foliage_scale", k)
        c = centre[:, None, :] + clump_dir * (clump_dist * r[:, None])[..., None] * np.array(layout.CLUMP_OFFSET_SQUASH)
        radii = (clump_size * r[:, None])[..., None] * np.array(layout.CLUMP_RADII_SQUASH)
        density = p.cfg.session_value("foliage_density", k)
        keep = clump_u < density
        keep[:, 0] = density > 0  # a tree in leaf keeps its core clump; a bare one has no crown
        p.parts[s].append(
            dict(
                kind="ellipsoids",
                center=c[keep],
                radii=radii[keep],
                object_id=np.repeat(ids[:, None], layout.CROWN_CLUMPS, 1)[keep],
                cls=CLASS_ID["tree_crown"],
                material=MATERIAL_ID["foliage"],
            )
        )


def place_bushes(p: Placement) -> None:
    """Bushes: foliage, so their size follows the season."""
    cfg, rng = p.cfg, p.rng
    n = p.count(cfg.bush_density)
    xy, _, _, _ = p.candidates(n * layout.BUSH_CANDIDATES_PER_TARGET, *layout.BUSH_OFFSET_M)
    xy = xy[p.free(xy, p.clear + layout.BUSH_PATH_EXTRA_CLEAR_M, cfg.pole_clearance_m, layout.BUSH_FOOTPRINT_CLEAR_M)][
        :n
    ]
    n = len(xy)
    ids = np.array([p.new_id() for _ in range(n)], dtype=np.int64)
    br = np.column_stack(
        [
            rng.uniform(*layout.BUSH_RADIUS_XY_M, n),
            rng.uniform(*layout.BUSH_RADIUS_XY_M, n),
            rng.uniform(*layout.BUSH_RADIUS_Z_M, n),
        ]
    )  # x, y, z radii
    zg = p.ground(xy)
    for k, s in enumerate(p.sessions):
        scale = cfg.session_value("foliage_scale", k)
        center = np.column_stack([xy, zg + br[:, 2] * scale * layout.BUSH_CENTRE_RISE])
        p.parts[s].append(
            dict(
                kind="ellipsoids",
                center=center,
                radii=br * scale,
                object_id=ids,
                cls=CLASS_ID["bush"],
                material=MATERIAL_ID["foliage"],
            )
        )
    for i in range(n):
        p.objects.append(
            dict(
                object_id=ids[i],
                cls="bush",
                x=xy[i, 0],
                y=xy[i, 1],
                z=zg[i],
                length=2 * br[i, 0],
                width=2 * br[i, 1],
                height=2 * br[i, 2],
                yaw=0.0,
                sessions="all",
            )
        )


# --------------------------------------------------------------------------- walls and fences


def place_linear(p: Placement) -> None:
    """Low walls and fences parallel to the path; each becomes a footprint later objects avoid."""
    for kind, density, offset, length in (
        ("wall", p.cfg.wall_density, layout.WALL_OFFSET_M, layout.WALL_LENGTH_M),
        ("fence", p.cfg.fence_density, layout.FENCE_OFFSET_M, layout.FENCE_LENGTH_M),
    ):
        n = p.count(density)
        cxy, cyaw, _, _ = p.candidates(n * layout.LINEAR_CANDIDATES_PER_TARGET, *offset)
        mesh = _mesh_wall if kind == "wall" else _mesh_fence
        placed = 0
        for i in range(len(cxy)):
            if placed >= n:
                break
            half = (p.rng.uniform(*length) / 2, layout.LINEAR_FOOTPRINT_HALF_WIDTH_M)
            pts = _rect_points(cxy[i], half, cyaw[i], layout.LINEAR_SAMPLE_SPACING_M)
            if not _linear_fits(p, pts):
                continue
            placed += 1
            oid = p.new_id()
            zg = p.ground(pts).min()
            h = mesh(p, oid, cxy[i], cyaw[i], half[0], zg)
            p.footprints = p.footprints.added(cxy[i], half, cyaw[i])
            p.objects.append(
                dict(
                    object_id=oid,
                    cls=kind,
                    x=cxy[i, 0],
                    y=cxy[i, 1],
                    z=zg,
                    length=2 * half[0],
                    width=layout.LINEAR_WIDTH_M,
                    height=h,
                    yaw=cyaw[i],
                    sessions="all",
                )
            )


def _linear_fits(p: Placement, pts: np.ndarray) -> bool:
    """Whether a wall's or fence's footprint points clear the path, poles, footprints and trunks."""
    too_close = (
        p.path_tree.query(pts)[0].min() < p.clear
        or p.pole_tree.query(pts)[0].min() < p.cfg.pole_clearance_m
        or p.footprints.distance(pts).min() < layout.LINEAR_FOOTPRINT_CLEAR_M
        or p.trunk_distance(pts).min() < layout.LINEAR_TREE_CLEAR_M
    )
    return not too_close


def _mesh_wall(p: Placement, oid: int, xy: np.ndarray, yaw: float, half_len: float, zg: float) -> float:
    """One wall box standing on the lowest ground `zg` along it; returns its drawn height."""
    h = p.rng.uniform(*layout.WALL_HEIGHT_M)
    p.parts["static"].append(
        dict(
            kind="boxes",
            center=[[*xy, zg - layout.WALL_FOOTING_M + (h + layout.WALL_FOOTING_M) / 2]],
            size=[[2 * half_len, layout.LINEAR_WIDTH_M, h + layout.WALL_FOOTING_M]],
            yaw=yaw,
            object_id=oid,
            cls=CLASS_ID["wall"],
            material=MATERIAL_ID["concrete"],
        )
    )
    return h


def _mesh_fence(p: Placement, oid: int, xy: np.ndarray, yaw: float, half_len: float, zg: float) -> float:
    """Posts on their own ground and two rails from the lowest ground `zg`; returns the height."""
    h = p.rng.uniform(*layout.FENCE_HEIGHT_M)
    n_post = int(2 * half_len / layout.FENCE_POST_SPACING_M) + 1
    u = np.linspace(-half_len, half_len, n_post)
    posts = xy + u[:, None] * np.array([np.cos(yaw), np.sin(yaw)])
    base = np.column_stack([posts, p.ground(posts) - layout.FENCE_POST_FOOTING_M])
    p.parts["static"].append(
        dict(
            kind="cylinders",
            base=base,
            radius=layout.FENCE_POST_RADIUS_M,
            height=h + layout.FENCE_POST_FOOTING_M,
            object_id=oid,
            cls=CLASS_ID["fence"],
            material=MATERIAL_ID["metal"],
        )
    )
    rails = np.array([[*xy, zg + h - layout.FENCE_TOP_RAIL_DROP_M], [*xy, zg + layout.FENCE_LOW_RAIL_Z_M]])
    p.parts["static"].append(
        dict(
            kind="boxes",
            center=rails,
            size=[[2 * half_len, *layout.FENCE_RAIL_SECTION_M]] * 2,
            yaw=yaw,
            object_id=oid,
            cls=CLASS_ID["fence"],
            material=MATERIAL_ID["metal"],
        )
    )
    return h


# --------------------------------------------------------------------------- street furniture


def place_furniture(p: Placement) -> None:
    """Benches and bike racks by the walkway, along the path."""
    cfg = p.cfg
    for kind, density in (("bench", cfg.bench_density), ("bike_rack", cfg.bike_rack_density)):
        n = p.count(density)
        xy, yaw, _, _ = p.candidates(n * layout.FURNITURE_CANDIDATES_PER_TARGET, *layout.FURNITURE_OFFSET_M)
        ok = p.free(
            xy, p.clear, cfg.pole_clearance_m + layout.FURNITURE_POLE_EXTRA_CLEAR_M, layout.FURNITURE_FOOTPRINT_CLEAR_M
        )
        xy, yaw = xy[ok][:n], yaw[ok][:n]
        mesh = _mesh_bench if kind == "bench" else _mesh_bike_rack
        for i in range(len(xy)):
            oid = p.new_id()
            zg = p.ground(xy[i][None])[0]
            length = mesh(p, oid, xy[i], yaw[i], zg)
            p.objects.append(
                dict(
                    object_id=oid,
                    cls=kind,
                    x=xy[i, 0],
                    y=xy[i, 1],
                    z=zg,
                    length=length,
                    width=layout.FURNITURE_WIDTH_M,
                    height=layout.FURNITURE_HEIGHT_M,
                    yaw=yaw[i],
                    sessions="all",
                )
            )


def _mesh_bench(p: Placement, oid: int, xy: np.ndarray, yaw: float, zg: float) -> float:
    """Seat, backrest and two end legs; returns the bench's length."""
    along = np.array([np.cos(yaw), np.sin(yaw)])
    side = np.array([-along[1], along[0]])
    seat_and_back = [
        [*xy, zg + layout.BENCH_SEAT_Z_M],
        [*(xy + layout.BENCH_BACK_OFFSET_M * side), zg + layout.BENCH_BACK_Z_M],
    ]
    p.parts["static"].append(
        dict(
            kind="boxes",
            center=seat_and_back,
            size=[layout.BENCH_SEAT_SIZE_M, layout.BENCH_BACK_SIZE_M],
            yaw=yaw,
            object_id=oid,
            cls=CLASS_ID["bench"],
            material=MATERIAL_ID["wood"],
        )
    )
    legs = [
        [*(xy - layout.BENCH_LEG_OFFSET_M * along), zg + layout.BENCH_LEG_Z_M],
        [*(xy + layout.BENCH_LEG_OFFSET_M * along), zg + layout.BENCH_LEG_Z_M],
    ]
    p.parts["static"].append(
        dict(
            kind="boxes",
            center=legs,
            size=[layout.BENCH_LEG_SIZE_M] * 2,
            yaw=yaw,
            object_id=oid,
            cls=CLASS_ID["bench"],
            material=MATERIAL_ID["metal"],
        )
    )
    return layout.BENCH_SEAT_SIZE_M[0]


def _mesh_bike_rack(p: Placement, oid: int, xy: np.ndarray, yaw: float, zg: float) -> float:
    """A row of inverted-U loops along the rack; returns the rack's length."""
    along = np.array([np.cos(yaw), np.sin(yaw)])
    side = np.array([-along[1], along[0]])
    k = int(p.rng.integers(*layout.BIKE_RACK_LOOPS))
    u = (np.arange(k) - (k - 1) / 2) * layout.BIKE_RACK_LOOP_SPACING_M
    feet = xy + u[:, None] * along
    legs = np.vstack([feet + layout.BIKE_RACK_LEG_OFFSET_M * side, feet - layout.BIKE_RACK_LEG_OFFSET_M * side])
    legs = np.column_stack([legs, np.full(len(legs), zg + layout.BIKE_RACK_LEG_Z_M)])
    p.parts["static"].append(
        dict(
            kind="boxes",
            center=legs,
            size=layout.BIKE_RACK_LEG_SIZE_M,
            yaw=yaw,
            object_id=oid,
            cls=CLASS_ID["bike_rack"],
            material=MATERIAL_ID["metal"],
        )
    )
    p.parts["static"].append(
        dict(
            kind="boxes",
            center=np.column_stack([feet, np.full(k, zg + layout.BIKE_RACK_BAR_Z_M)]),
            size=layout.BIKE_RACK_BAR_SIZE_M,
            yaw=yaw,
            object_id=oid,
            cls=CLASS_ID["bike_rack"],
            material=MATERIAL_ID["metal"],
        )
    )
    return layout.BIKE_RACK_LOOP_SPACING_M * k


# --------------------------------------------------------------------------- per session: cars, pedestrians


def place_session_cars_and_pedestrians(p: Placement, seed: int) -> None:
    """Parked cars and pedestrians, drawn anew each day from that session's own stream."""
    for k, s in enumerate(p.sessions):
        srng = np.random.default_rng([seed, layout.RNG_STREAM_SESSION, k])
        _place_cars(p, s, srng, p.cfg.session_value("car_density", k))
        _place_pedestrians(p, s, srng, p.cfg.session_value("pedestrian_density", k))


def _car_slots(p: Placement, srng: np.random.Generator, density: float) -> tuple[list, list]:
    """Centres and yaws of parked cars in rows along the path, before the clearance tests."""
    n_rows = 0
    if density > 0:
        n_rows = int(srng.poisson(density * p.route_length / layout.DENSITY_LENGTH_M / layout.CAR_ROW_MEAN_CARS))
    centers, yaws = [], []
    for _ in range(n_rows):
        i0 = int(srng.integers(0, len(p.corridor)))
        side = srng.choice([-1.0, 1.0])
        off = srng.uniform(*layout.CAR_ROW_OFFSET_M)
        for j in range(int(srng.integers(*layout.CAR_ROW_CARS))):
            i = min(i0 + int(j * layout.CAR_SPACING_M / layout.PATH_STEP_M), len(p.corridor) - 1)
            if srng.random() < layout.CAR_GAP_PROB:
                continue
            centers.append(p.corridor[i] + side * off * p.normal[i])
            yaws.append(np.arctan2(p.tangent[i, 1], p.tangent[i, 0]) + srng.normal(0, layout.CAR_YAW_SIGMA_RAD))
    return centers, yaws


def _place_cars(p: Placement, s: str, srng: np.random.Generator, density: float) -> None:
    """Session `s`'s parked cars: a body box and a glass cabin box each."""
    centers, yaws = _car_slots(p, srng, density)
    if not centers:
        return
    xy, yaw = np.array(centers), np.array(yaws)
    ok = p.free(
        xy,
        p.clear + layout.CAR_PATH_EXTRA_CLEAR_M,
        p.cfg.pole_clearance_m + layout.CAR_POLE_EXTRA_CLEAR_M,
        layout.CAR_FOOTPRINT_CLEAR_M,
    )
    ok &= p.trunk_distance(xy) > layout.CAR_TREE_CLEAR_M
    xy, yaw = xy[ok], yaw[ok]
    ids = np.array([p.new_id() for _ in range(len(xy))], dtype=np.int64)
    zg = p.ground(xy)
    along = np.column_stack([np.cos(yaw), np.sin(yaw)])
    p.parts[s].append(
        dict(
            kind="boxes",
            center=np.column_stack([xy, zg + layout.CAR_BODY_Z_M]),
            size=layout.CAR_BODY_SIZE_M,
            yaw=yaw,
            object_id=ids,
            cls=CLASS_ID["car"],
            material=MATERIAL_ID["car_paint"],
        )
    )
    p.parts[s].append(
        dict(
            kind="boxes",
            center=np.column_stack([xy - layout.CAR_CABIN_BACK_M * along, zg + layout.CAR_CABIN_Z_M]),
            size=layout.CAR_CABIN_SIZE_M,
            yaw=yaw,
            object_id=ids,
            cls=CLASS_ID["car"],
            material=MATERIAL_ID["glass"],
        )
    )
    for i in range(len(xy)):
        p.objects.append(
            dict(
                object_id=ids[i],
                cls="car",
                x=xy[i, 0],
                y=xy[i, 1],
                z=zg[i],
                length=layout.CAR_BODY_SIZE_M[0],
                width=layout.CAR_BODY_SIZE_M[1],
                height=layout.CAR_HEIGHT_M,
                yaw=yaw[i],
                sessions=s,
            )
        )


def _place_pedestrians(p: Placement, s: str, srng: np.random.Generator, density: float) -> None:
    """Session `s`'s pedestrians: legs, torso and head, all scaled by one body size."""
    n = int(srng.poisson(density * p.route_length / layout.DENSITY_LENGTH_M))
    k = srng.integers(0, len(p.corridor), n)
    off = srng.choice([-1.0, 1.0], n) * srng.uniform(p.clear, layout.PEDESTRIAN_MAX_OFFSET_M, n)
    xy = p.corridor[k] + off[:, None] * p.normal[k]
    xy = xy[p.free(xy, p.clear, p.cfg.pole_clearance_m, layout.PEDESTRIAN_FOOTPRINT_CLEAR_M)]
    ids = np.array([p.new_id() for _ in range(len(xy))], dtype=np.int64)
    zg = p.ground(xy)
    yaw = srng.uniform(0, 2 * np.pi, len(xy))
    tall = srng.uniform(*layout.PEDESTRIAN_SCALE, len(xy))

    def scaled(dims):
        return np.column_stack([d * tall for d in dims])

    body = dict(object_id=ids, cls=CLASS_ID["pedestrian"], material=MATERIAL_ID["clothing"])
    p.parts[s].append(
        dict(
            kind="boxes",
            center=np.column_stack([xy, zg + layout.PEDESTRIAN_LEGS_Z_M * tall]),
            size=scaled(layout.PEDESTRIAN_LEGS_SIZE_M),
            yaw=yaw,
            **body,
        )
    )
    p.parts[s].append(
        dict(
            kind="boxes",
            center=np.column_stack([xy, zg + layout.PEDESTRIAN_TORSO_Z_M * tall]),
            size=scaled(layout.PEDESTRIAN_TORSO_SIZE_M),
            yaw=yaw,
            **body,
        )
    )
    p.parts[s].append(
        dict(
            kind="ellipsoids",
            center=np.column_stack([xy, zg + layout.PEDESTRIAN_HEAD_Z_M * tall]),
            radii=scaled(layout.PEDESTRIAN_HEAD_RADII_M),
            **body,
        )
    )
    for i in range(len(xy)):
        p.objects.append(
            dict(
                object_id=ids[i],
                cls="pedestrian",
                x=xy[i, 0],
                y=xy[i, 1],
                z=zg[i],
                length=layout.PEDESTRIAN_TORSO_SIZE_M[0],
                width=layout.PEDESTRIAN_WIDTH_M,
                height=layout.PEDESTRIAN_HEIGHT_M * tall[i],
                yaw=yaw[i],
                sessions=s,
            )
        )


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
