"""Trees: trunks along the path and their crowns of ellipsoid clumps (per session: the foliage)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from spl.twin import layout
from spl.twin.meshes import CLASS_ID, MATERIAL_ID
from spl.twin.objects.context import Placement, thin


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
    xy = xy[thin(xy, layout.TREE_SPACING_M)]
    n = len(xy)
    ids = np.array([p.new_id() for _ in range(n)], dtype=np.int64)
    trunk_r = rng.uniform(*layout.TRUNK_RADIUS_M, n)
    trunk_h = rng.uniform(*layout.TRUNK_HEIGHT_M, n)
    crown_r = rng.uniform(*layout.CROWN_RADIUS_M, n)
    zg = p.ground(xy)
    p.mesh(
        "static",
        "cylinders",
        ids,
        CLASS_ID["tree_trunk"],
        MATERIAL_ID["bark"],
        base=np.column_stack([xy, zg - layout.TRUNK_FOOTING_M]),
        radius=trunk_r,
        height=trunk_h + crown_r * layout.CROWN_CENTRE_RISE + layout.TRUNK_FOOTING_M,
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
        p.mesh(
            s,
            "ellipsoids",
            np.repeat(ids[:, None], layout.CROWN_CLUMPS, 1)[keep],
            CLASS_ID["tree_crown"],
            MATERIAL_ID["foliage"],
            center=c[keep],
            radii=radii[keep],
        )
