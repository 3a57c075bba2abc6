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
    if cfg.branches_per_tree > 0:
        _tree_branches(p, ids, np.column_stack([xy, zg + trunk_h]), crown_r)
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


def _tree_branches(p: Placement, ids: np.ndarray, top: np.ndarray, crown_r: np.ndarray) -> None:
    """Every tree's branches, in the static world (they stay when the leaves go): `branches_per_tree`
    primaries spreading up and out from the trunk's top metre (the trunk itself runs on up to the
    crown centre), two secondaries on each. From their own random stream."""
    n, b = len(ids), p.cfg.branches_per_tree
    if not n:
        return
    rng = np.random.default_rng([p.seed, layout.RNG_STREAM_BRANCHES])
    azimuth = (np.arange(b)[None, :] + rng.uniform(-0.35, 0.35, (n, b))) * 2 * np.pi / b + rng.uniform(
        0, 2 * np.pi, (n, 1)
    )
    elevation = np.radians(rng.uniform(*layout.BRANCH_ELEVATION_DEG, (n, b)))
    length = rng.uniform(*layout.BRANCH_LENGTH_CROWN_RADII, (n, b)) * crown_r[:, None]
    radius = rng.uniform(*layout.BRANCH_RADIUS_M, (n, b))
    start = top[:, None, :] - np.array([0, 0, 1.0]) * rng.uniform(*layout.BRANCH_START_BELOW_TOP_M, (n, b))[..., None]
    end = start + _direction(azimuth, elevation) * length[..., None]
    d_az, d_el = np.radians(layout.SECONDARY_DEVIATION_DEG)
    along = rng.uniform(*layout.SECONDARY_ALONG, (n, b, 2))
    s_start = start[:, :, None, :] + (end - start)[:, :, None, :] * along[..., None]
    s_dir = _direction(
        azimuth[..., None] + rng.uniform(-d_az, d_az, (n, b, 2)),
        np.clip(elevation[..., None] + rng.uniform(-d_el, d_el, (n, b, 2)), 0.0, np.radians(85)),
    )
    s_end = s_start + s_dir * (0.5 * length)[..., None, None]
    p.mesh(
        "static",
        "segments",
        np.concatenate([np.repeat(ids, b), np.repeat(ids, 2 * b)]),
        CLASS_ID["tree_branch"],
        MATERIAL_ID["bark"],
        start=np.concatenate([start.reshape(-1, 3), s_start.reshape(-1, 3)]),
        end=np.concatenate([end.reshape(-1, 3), s_end.reshape(-1, 3)]),
        radius=np.concatenate([radius.ravel(), np.repeat(0.5 * radius.ravel(), 2)]),
    )


def _direction(azimuth: np.ndarray, elevation: np.ndarray) -> np.ndarray:
    """Unit vectors (..., 3) at these azimuths and elevations (rad; z up)."""
    return np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)], -1)
