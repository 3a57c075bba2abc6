"""Frames and poses: NCLT ground truth (north-east-down) to the study's z-up world frame W.

Conventions (see docs/method.md, "Frames, units and the sensor"):

- NCLT ground truth gives the body pose in its local frame O (x north, y east, z down) as
  x, y, z, roll, pitch, yaw with R_o_b = Rz(yaw) @ Ry(pitch) @ Rx(roll) (the dev kit's
  `ssc_to_homo`). The body frame b is x forward, y right, z down.
- The world frame W is z-up: p_w = T_W_O @ p_o with T_W_O = [[0,1,0],[1,0,0],[0,0,-1]].
- The pose the study stores for a scan (scans.parquet: x, y, z, roll, pitch, yaw) is that of
  the body's z-up twin u (x forward, y left, z up; p_u = FLIP_B_U @ p_b, and the flip is
  its own inverse) in W, as ZYX Euler angles: R_w_u = Rz(yaw) Ry(pitch) Rx(roll).
  A level Segway thus has roll = pitch = 0 and yaw = its heading in W, which is what a
  person reading the table expects. `body_to_world` applies the whole chain.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from spl.geometry import libm, sensor

#: NCLT local frame O (north-east-down) to the study's world frame W (z-up).
T_W_O = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

#: Body frame b (x forward, y right, z down) <-> its z-up twin u (x forward, y left, z up).
FLIP_B_U = np.diag([1.0, -1.0, -1.0])


def rotation_from_rpy(rpy: np.ndarray) -> Rotation:
    """Rotation(s) R = Rz(yaw) Ry(pitch) Rx(roll) from (..., 3) roll, pitch, yaw (rad).

    SciPy builds it from NumPy's `sin` and `cos` and products, which round alike on every
    x86-64-v3 CPU (`spl doctor`'s probes); `as_euler` and `Slerp` use its `arctan2`, which does
    not (spl/geometry/libm.py), so the way back and the interpolation are this module's own."""
    rpy = np.asarray(rpy, dtype=np.float64)
    return Rotation.from_euler("ZYX", rpy[..., ::-1])


def rpy_from_matrix(matrix: np.ndarray) -> np.ndarray:
    """(..., 3) roll, pitch, yaw (rad) of (..., 3, 3) rotation matrices R = Rz(yaw) Ry(pitch) Rx(roll),
    pitch in [-pi/2, pi/2]. At pitch +-pi/2 (never a ground robot's) roll is 0 and yaw takes the rest."""
    m = np.asarray(matrix, dtype=np.float64)
    level = libm.hypot(m[..., 2, 1], m[..., 2, 2])
    pitch = libm.arctan2(-m[..., 2, 0], level)
    upright = level > 1e-12
    roll = np.where(upright, libm.arctan2(m[..., 2, 1], m[..., 2, 2]), 0.0)
    yaw = np.where(upright, libm.arctan2(m[..., 1, 0], m[..., 0, 0]), libm.arctan2(-m[..., 0, 1], m[..., 1, 1]))
    return np.stack([roll, pitch, yaw], axis=-1)


def rpy_from_rotation(rot: Rotation) -> np.ndarray:
    """(..., 3) roll, pitch, yaw (rad) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return rpy_from_matrix(rot.as_matrix())


def slerp(times: np.ndarray, rpy: np.ndarray, query: np.ndarray) -> Rotation:
    """Rotations at `query` times (within [times[0], times[-1]], `times` strictly increasing) on
    the shortest arc between the poses `rpy` (N, 3) at the times around each, as SciPy's `Slerp`
    interpolates: R_i (R_i^-1 R_i+1)^u."""
    times, query = np.asarray(times, dtype=np.float64), np.asarray(query, dtype=np.float64)
    rpy = np.asarray(rpy, dtype=np.float64)
    i = np.clip(np.searchsorted(times, query, side="right") - 1, 0, len(times) - 2)
    u = (query - times[i]) / (times[i + 1] - times[i])
    start = rotation_from_rpy(rpy[i])
    delta = (start.inv() * rotation_from_rpy(rpy[i + 1])).as_quat()  # x, y, z, w
    delta[delta[:, 3] < 0] *= -1.0
    x, y, z, w = delta.T
    sin_half = np.sqrt(x * x + y * y + z * z)
    half = libm.arctan2(sin_half, w)
    scale = np.divide(libm.sin(u * half), sin_half, out=np.zeros_like(u), where=sin_half > 0)
    step = np.column_stack([x * scale, y * scale, z * scale, libm.cos(u * half)])
    return start * Rotation.from_quat(step)


def _o_to_w_rotation(r: np.ndarray) -> np.ndarray:
    """T_W_O @ r @ FLIP_B_U for (..., 3, 3) r, by exact row swaps and sign flips (no products to round)."""
    out = r[..., [1, 0, 2], :] * np.array([1.0, 1.0, -1.0])[:, None]
    return out * np.array([1.0, -1.0, -1.0])


def _o_to_w_position(xyz: np.ndarray) -> np.ndarray:
    """xyz @ T_W_O.T, exactly (T_W_O is its own inverse)."""
    return np.asarray(xyz, dtype=np.float64)[..., [1, 0, 2]] * np.array([1.0, 1.0, -1.0])


def nclt_to_world_pose(xyz_o: np.ndarray, rpy_o: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """NCLT ground-truth poses (N, 3) + (N, 3) -> study poses in W: position (N, 3), rpy (N, 3)."""
    r_w_u = _o_to_w_rotation(rotation_from_rpy(rpy_o).as_matrix())
    return _o_to_w_position(xyz_o), rpy_from_matrix(r_w_u)


def world_to_nclt_pose(xyz_w: np.ndarray, rpy_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of `nclt_to_world_pose` (T_W_O and FLIP_B_U are their own inverses)."""
    r_o_b = _o_to_w_rotation(rotation_from_rpy(rpy_w).as_matrix())
    return _o_to_w_position(xyz_w), rpy_from_matrix(r_o_b)


def body_to_world_matrix(xyz_w: np.ndarray, rpy_w: np.ndarray) -> np.ndarray:
    """4x4 transform taking body-frame points (x fwd, y right, z down) to W for one pose."""
    m = np.eye(4)
    m[:3, :3] = rotation_from_rpy(rpy_w).as_matrix() @ FLIP_B_U
    m[:3, 3] = xyz_w
    return m


def transform(points: np.ndarray, rotation: np.ndarray, translation: np.ndarray | None = None) -> np.ndarray:
    """(N, K) `points @ rotation.T + translation` of (N, 3) points and a (K, 3) matrix, in the points'
    dtype, summed in a fixed order from elementwise products, which IEEE arithmetic rounds the same
    on every CPU.

    Not a BLAS product: OpenBLAS rounds a product by its kernel (Haswell, SkylakeX, ...) and its
    thread count, and a last-bit difference in a point moves it across a voxel or a pixel edge
    now and then (`spl doctor`: OpenBLAS's Sandybridge kernels changed 02_detect's detections)."""
    points = np.asarray(points)
    r = np.asarray(rotation, dtype=points.dtype)
    t = None if translation is None else np.asarray(translation, dtype=points.dtype)
    if len(points) < COLUMNWISE_FROM or (t is not None and t.shape != (len(r),)):
        out = points[:, 0, None] * r[:, 0]
        out += points[:, 1, None] * r[:, 1]
        out += points[:, 2, None] * r[:, 2]
        if t is not None:
            out += t
        return out
    # The same products and sums in the same order, one output column at a time: NumPy's loops
    # then run along the points, not along rows of three (x4 on a scan's 21,000 rays)
    x, y, z = (np.ascontiguousarray(points[:, j]) for j in range(3))
    out = np.empty((len(points), len(r)), dtype=points.dtype)
    column, term = np.empty(len(points), dtype=points.dtype), np.empty(len(points), dtype=points.dtype)
    for k in range(len(r)):
        np.multiply(x, r[k, 0], out=column)
        column += np.multiply(y, r[k, 1], out=term)
        column += np.multiply(z, r[k, 2], out=term)
        if t is not None:
            column += t[k]
        out[:, k] = column
    return out


#: Points from which `transform` works column by column (below, rows of three cost less to start).
COLUMNWISE_FROM = 512


def body_to_world(points_body: np.ndarray, xyz_w: np.ndarray, rpy_w: np.ndarray) -> np.ndarray:
    """(N, 3) body-frame points -> (N, 3) float64 points in W for one study pose."""
    m = body_to_world_matrix(xyz_w, rpy_w)
    return transform(np.asarray(points_body, dtype=np.float64), m[:3, :3], m[:3, 3])


# --------------------------------------------------------------------------- the sensor on the robot
# Every stage places the sensor and drops the robot's own returns through these two
# functions, so the three stages that read scans agree on both to the last bit.


def body_rotations(rpy_w: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations taking body-frame vectors (x fwd, y right, z down) to W, one per pose."""
    rpy = np.asarray(rpy_w, dtype=np.float64).reshape(-1, 3)
    if not len(rpy):
        return np.zeros((0, 3, 3))
    return rotation_from_rpy(rpy).as_matrix().reshape(-1, 3, 3) @ FLIP_B_U


def sensor_positions(xyz_w: np.ndarray, rpy_w: np.ndarray) -> np.ndarray:
    """(N, 3) the sensor apex (`spl.geometry.sensor.SENSOR_ORIGIN_BODY`) in W for N study poses."""
    xyz = np.asarray(xyz_w, dtype=np.float64).reshape(-1, 3)
    return body_rotations(rpy_w) @ sensor.SENSOR_ORIGIN_BODY + xyz


def robot_returns(points_body: np.ndarray, min_return_range: float) -> np.ndarray:
    """(N,) True for returns closer than `min_return_range` to the sensor apex: the robot itself
    (its mast and fixture; `robot.min_return_range` in the configuration)."""
    # Column by column in float64: the same sums in the same order as ((d * d).sum(axis=1)),
    # 4x faster than a reduction over rows of three (a third of 04_pole_image's decoding).
    p, o = np.asarray(points_body), sensor.SENSOR_ORIGIN_BODY.astype(np.float64)
    dx, dy, dz = p[:, 0] - o[0], p[:, 1] - o[1], p[:, 2] - o[2]
    return dx * dx + dy * dy + dz * dz < min_return_range**2
