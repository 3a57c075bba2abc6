"""Bushes: low ellipsoids beside the path, clear of poles, footprints and trunks."""

from __future__ import annotations

import numpy as np

from spl.twin import layout
from spl.twin.meshes import CLASS_ID, MATERIAL_ID
from spl.twin.objects.context import Placement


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
        p.mesh(s, "ellipsoids", ids, CLASS_ID["bush"], MATERIAL_ID["foliage"], center=center, radii=br * scale)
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
