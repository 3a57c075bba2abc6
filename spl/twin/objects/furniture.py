"""Street furniture: benches and bike racks beside the path."""

from __future__ import annotations

import numpy as np

from spl.twin import layout
from spl.twin.meshes import CLASS_ID, MATERIAL_ID
from spl.twin.objects.context import Placement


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
    p.mesh(
        "static",
        "boxes",
        oid,
        CLASS_ID["bench"],
        MATERIAL_ID["wood"],
        center=seat_and_back,
        size=[layout.BENCH_SEAT_SIZE_M, layout.BENCH_BACK_SIZE_M],
        yaw=yaw,
    )
    legs = [
        [*(xy - layout.BENCH_LEG_OFFSET_M * along), zg + layout.BENCH_LEG_Z_M],
        [*(xy + layout.BENCH_LEG_OFFSET_M * along), zg + layout.BENCH_LEG_Z_M],
    ]
    p.mesh(
        "static",
        "boxes",
        oid,
        CLASS_ID["bench"],
        MATERIAL_ID["metal"],
        center=legs,
        size=[layout.BENCH_LEG_SIZE_M] * 2,
        yaw=yaw,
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
    p.mesh(
        "static",
        "boxes",
        oid,
        CLASS_ID["bike_rack"],
        MATERIAL_ID["metal"],
        center=legs,
        size=layout.BIKE_RACK_LEG_SIZE_M,
        yaw=yaw,
    )
    p.mesh(
        "static",
        "boxes",
        oid,
        CLASS_ID["bike_rack"],
        MATERIAL_ID["metal"],
        center=np.column_stack([feet, np.full(k, zg + layout.BIKE_RACK_BAR_Z_M)]),
        size=layout.BIKE_RACK_BAR_SIZE_M,
        yaw=yaw,
    )
    return layout.BIKE_RACK_LOOP_SPACING_M * k
