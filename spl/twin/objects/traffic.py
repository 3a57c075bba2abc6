"""Per session: parked cars and pedestrians, each session from its own random stream."""

from __future__ import annotations

import numpy as np

from spl.twin import layout
from spl.twin.meshes import CLASS_ID, MATERIAL_ID
from spl.twin.objects.context import Placement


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
    p.mesh(
        s,
        "boxes",
        ids,
        CLASS_ID["car"],
        MATERIAL_ID["car_paint"],
        center=np.column_stack([xy, zg + layout.CAR_BODY_Z_M]),
        size=layout.CAR_BODY_SIZE_M,
        yaw=yaw,
    )
    p.mesh(
        s,
        "boxes",
        ids,
        CLASS_ID["car"],
        MATERIAL_ID["glass"],
        center=np.column_stack([xy - layout.CAR_CABIN_BACK_M * along, zg + layout.CAR_CABIN_Z_M]),
        size=layout.CAR_CABIN_SIZE_M,
        yaw=yaw,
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

    p.mesh(
        s,
        "boxes",
        ids,
        CLASS_ID["pedestrian"],
        MATERIAL_ID["clothing"],
        center=np.column_stack([xy, zg + layout.PEDESTRIAN_LEGS_Z_M * tall]),
        size=scaled(layout.PEDESTRIAN_LEGS_SIZE_M),
        yaw=yaw,
    )
    p.mesh(
        s,
        "boxes",
        ids,
        CLASS_ID["pedestrian"],
        MATERIAL_ID["clothing"],
        center=np.column_stack([xy, zg + layout.PEDESTRIAN_TORSO_Z_M * tall]),
        size=scaled(layout.PEDESTRIAN_TORSO_SIZE_M),
        yaw=yaw,
    )
    p.mesh(
        s,
        "ellipsoids",
        ids,
        CLASS_ID["pedestrian"],
        MATERIAL_ID["clothing"],
        center=np.column_stack([xy, zg + layout.PEDESTRIAN_HEAD_Z_M * tall]),
        radii=scaled(layout.PEDESTRIAN_HEAD_RADII_M),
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
