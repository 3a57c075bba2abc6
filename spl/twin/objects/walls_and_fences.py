"""Walls and fences: straight runs along the path (a fence: posts and rails), with footprints."""

from __future__ import annotations

import numpy as np

from spl.twin import layout
from spl.twin.meshes import CLASS_ID, MATERIAL_ID
from spl.twin.objects.context import Placement, rect_points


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
            pts = rect_points(cxy[i], half, cyaw[i], layout.LINEAR_SAMPLE_SPACING_M)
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
    p.mesh(
        "static",
        "boxes",
        oid,
        CLASS_ID["wall"],
        MATERIAL_ID["concrete"],
        center=[[*xy, zg - layout.WALL_FOOTING_M + (h + layout.WALL_FOOTING_M) / 2]],
        size=[[2 * half_len, layout.LINEAR_WIDTH_M, h + layout.WALL_FOOTING_M]],
        yaw=yaw,
    )
    return h


def _mesh_fence(p: Placement, oid: int, xy: np.ndarray, yaw: float, half_len: float, zg: float) -> float:
    """Posts on their own ground and two rails from the lowest ground `zg`; returns the height."""
    h = p.rng.uniform(*layout.FENCE_HEIGHT_M)
    n_post = int(2 * half_len / layout.FENCE_POST_SPACING_M) + 1
    u = np.linspace(-half_len, half_len, n_post)
    posts = xy + u[:, None] * np.array([np.cos(yaw), np.sin(yaw)])
    base = np.column_stack([posts, p.ground(posts) - layout.FENCE_POST_FOOTING_M])
    p.mesh(
        "static",
        "cylinders",
        oid,
        CLASS_ID["fence"],
        MATERIAL_ID["metal"],
        base=base,
        radius=layout.FENCE_POST_RADIUS_M,
        height=h + layout.FENCE_POST_FOOTING_M,
    )
    rails = np.array([[*xy, zg + h - layout.FENCE_TOP_RAIL_DROP_M], [*xy, zg + layout.FENCE_LOW_RAIL_Z_M]])
    p.mesh(
        "static",
        "boxes",
        oid,
        CLASS_ID["fence"],
        MATERIAL_ID["metal"],
        center=rails,
        size=[[2 * half_len, *layout.FENCE_RAIL_SECTION_M]] * 2,
        yaw=yaw,
    )
    return h
