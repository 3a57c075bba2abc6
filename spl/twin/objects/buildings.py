"""Buildings: footprints beside the path clear of it and of the poles, walls and roofs meshed."""

from __future__ import annotations

import numpy as np

from spl.twin import layout
from spl.twin.meshes import CLASS_ID, MATERIAL_ID
from spl.twin.objects.context import Placement, rect_points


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
    pts = rect_points(center, half, yaw, layout.BUILDING_SAMPLE_SPACING_M)
    too_close = (
        _nearer_than(p.path_tree, pts, p.cfg.building_setback_m)
        or _nearer_than(p.pole_tree, pts, layout.BUILDING_POLE_CLEAR_M)
        or p.footprints.distance(pts).min() < layout.BUILDING_GAP_M
    )
    return not too_close


def _nearer_than(tree, pts: np.ndarray, clearance: float) -> bool:
    """Whether any point has a tree point nearer than `clearance`: the nearest distances as a full
    search gives them, searched only a little beyond the clearance (a 2-ms search per candidate
    footprint over the whole corridor otherwise, 9.6 s of the paper world's 13.6 s)."""
    distance = tree.query(pts, distance_upper_bound=clearance * (1 + 1e-9) + 1e-9)[0]
    return bool(distance.min() < clearance)  # beyond the bound: inf


def _mesh_buildings(p: Placement, bc: np.ndarray, bh: np.ndarray, by: np.ndarray, bz: np.ndarray) -> None:
    """Boxes (and some roof structures) for the buildings: centres, half sizes, yaws, heights."""
    # Stand each building on the lowest ground under its footprint (no floating corners).
    zb = np.array(
        [p.terrain.height(rect_points(c, h, y, layout.BUILDING_GROUND_SAMPLE_M)).min() for c, h, y in zip(bc, bh, by)]
    )
    ids = np.array([p.new_id() for _ in bc])
    center3 = np.column_stack([bc, zb - layout.BUILDING_FOOTING_M + (bz + layout.BUILDING_FOOTING_M) / 2])
    p.mesh(
        "static",
        "boxes",
        ids,
        CLASS_ID["building"],
        MATERIAL_ID["facade"],
        center=center3,
        size=np.column_stack([2 * bh, bz + layout.BUILDING_FOOTING_M]),
        yaw=by,
    )
    has = p.rng.random(len(bc)) < layout.ROOF_STRUCTURE_PROB
    roof = np.column_stack([bc[has], zb[has] + bz[has] + layout.ROOF_STRUCTURE_HEIGHT_M / 2])
    size = np.column_stack(
        [
            bh[has] * p.rng.uniform(*layout.ROOF_STRUCTURE_SCALE, (has.sum(), 2)),
            np.full(has.sum(), layout.ROOF_STRUCTURE_HEIGHT_M),
        ]
    )
    p.mesh(
        "static", "boxes", ids[has], CLASS_ID["building"], MATERIAL_ID["concrete"], center=roof, size=size, yaw=by[has]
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
