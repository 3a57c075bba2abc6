"""The pole extractors a local map can be given (`detect.method`), behind one call, and the extent
(`detect.extent`) every one of them reports within."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from spl.config import DetectConfig
from spl.extractors import extractor, polex
from spl.geometry.extent import Extent


def extract(
    points: np.ndarray,
    origins: np.ndarray,
    sensor_xy: np.ndarray,
    ground_z: float,
    heading: float,
    params: DetectConfig,
) -> dict[str, np.ndarray]:
    """Poles of one local map (DETECTION_COLUMNS) inside its extent about `sensor_xy`.

    points: (N, 3) returns in W; origins: (N, 3) each return's sensor origin in W; sensor_xy: the
    map's reference sensor; ground_z and heading: the robot's ground-level z and yaw there.
    """
    extent = Extent.of(params)
    if params.method == "polex":
        side = params.square_m if extent.kind == "square" else 2 * extent.size
        found = polex.extract_poles(points, origins, sensor_xy, ground_z, heading, side, params)
    else:
        # The spl extractor reports within its max_range: the extent's reach, then the extent.
        within = params if extent.kind == "disc" else replace(params, max_range=extent.reach)
        found = extractor.extract_poles(points, np.asarray(origins)[:, :2], sensor_xy, within)
    inside = extent.contains(found["x"] - sensor_xy[0], found["y"] - sensor_xy[1], heading)
    return {key: value[inside] for key, value in found.items()}
