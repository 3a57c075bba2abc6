"""Frames: NCLT north-east-down ground truth to the z-up world W, and body points to W."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.spatial.transform import Rotation

from spl.geometry import frames, sensor

angles = st.tuples(
    st.floats(-np.pi + 1e-3, np.pi - 1e-3),  # roll
    st.floats(-np.pi / 2 + 1e-2, np.pi / 2 - 1e-2),  # pitch, away from gimbal lock
    st.floats(-np.pi + 1e-3, np.pi - 1e-3),  # yaw
)
positions = st.tuples(*[st.floats(-1e3, 1e3)] * 3)


def test_t_w_o_swaps_north_east_and_flips_down():
    np.testing.assert_array_equal(frames.T_W_O @ [1, 2, 3], [2, 1, -3])
    assert np.linalg.det(frames.T_W_O) == 1.0


def test_a_level_robot_heading_north_faces_plus_y_of_w():
    # NCLT yaw 0 = heading north (x of O) = +y of W; level: roll = pitch = 0 in W.
    xyz_w, rpy_w = frames.nclt_to_world_pose(np.array([[10.0, 20.0, -1.0]]), np.zeros((1, 3)))
    np.testing.assert_allclose(xyz_w, [[20.0, 10.0, 1.0]])
    np.testing.assert_allclose(rpy_w, [[0.0, 0.0, np.pi / 2]], atol=1e-12)
    # A point 1 m ahead, 1 m right and 1 m down of the body, in W.
    p = frames.body_to_world(np.array([[1.0, 1.0, 1.0]]), xyz_w[0], rpy_w[0])
    # Ahead = +y of W; right of north = east = +x of W; down = -z.
    np.testing.assert_allclose(p, [[21.0, 11.0, 0.0]], atol=1e-12)


def test_nclt_yaw_east_is_w_yaw_zero():
    _, rpy_w = frames.nclt_to_world_pose(np.zeros((1, 3)), np.array([[0.0, 0.0, np.pi / 2]]))
    np.testing.assert_allclose(rpy_w, [[0.0, 0.0, 0.0]], atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(positions, angles)
def test_nclt_world_round_trip(xyz, rpy):
    xyz_o, rpy_o = np.array([xyz]), np.array([rpy])
    back_xyz, back_rpy = frames.world_to_nclt_pose(*frames.nclt_to_world_pose(xyz_o, rpy_o))
    np.testing.assert_allclose(back_xyz, xyz_o, atol=1e-9)
    r0 = frames.rotation_from_rpy(rpy_o).as_matrix()
    r1 = frames.rotation_from_rpy(back_rpy).as_matrix()
    np.testing.assert_allclose(r1, r0, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(positions, angles, st.tuples(*[st.floats(-50, 50)] * 3))
def test_body_to_world_equals_the_nclt_chain(xyz, rpy, point):
    """W point = T_W_O (R_o_b p + t_o), with R_o_b = Rz(yaw) Ry(pitch) Rx(roll) written out."""
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    expected = frames.T_W_O @ (rz @ ry @ rx @ np.array(point) + np.array(xyz))
    xyz_w, rpy_w = frames.nclt_to_world_pose(np.array([xyz]), np.array([rpy]))
    got = frames.body_to_world(np.array([point]), xyz_w[0], rpy_w[0])[0]
    np.testing.assert_allclose(got, expected, atol=1e-7)


def test_rpy_helpers_are_inverse():
    rot = Rotation.from_euler("xyz", [0.1, -0.2, 0.3])
    np.testing.assert_allclose(
        frames.rotation_from_rpy(frames.rpy_from_rotation(rot)).as_matrix(), rot.as_matrix(), atol=1e-12
    )


@settings(max_examples=60, deadline=None)
@given(
    points=hnp.arrays(np.float32, st.tuples(st.integers(0, 50), st.just(3)), elements=st.floats(-40, 40, width=32)),
    radius=st.floats(0.5, 30.0),
)
def test_robot_returns_equal_the_distance_to_the_apex(points, radius):
    """Column by column, the same float64 sums as the plain row reduction (bit for bit)."""
    d = points.astype(np.float64) - sensor.SENSOR_ORIGIN_BODY
    expected = (d * d).sum(axis=1) < radius**2
    np.testing.assert_array_equal(frames.robot_returns(points, radius), expected)
    np.testing.assert_array_equal(frames.robot_returns(points.astype(np.float64), radius), expected)


def _transform_by_loop(points, rotation, translation):
    """frames.transform's sums written out point by point: ((x r0 + y r1) + z r2) + t, each rounded."""
    dtype = points.dtype.type
    r = rotation.astype(points.dtype)
    t = None if translation is None else translation.astype(points.dtype)
    out = np.empty((len(points), len(r)), dtype=points.dtype)
    for i, (x, y, z) in enumerate(points):
        for k in range(len(r)):
            value = dtype(dtype(dtype(x * r[k, 0]) + dtype(y * r[k, 1])) + dtype(z * r[k, 2]))
            out[i, k] = value if t is None else dtype(value + t[k])
    return out


@settings(max_examples=25, deadline=None)
@given(
    st.sampled_from([3, 40, frames.COLUMNWISE_FROM - 1, frames.COLUMNWISE_FROM, 1500]),
    st.sampled_from([np.float32, np.float64]),
    st.integers(2, 3),
    st.booleans(),
    st.integers(0, 2**31),
)
def test_transform_rounds_as_the_sums_written_out_on_both_sides_of_its_switch(n, dtype, k, translated, seed):
    rng = np.random.default_rng(seed)
    points = (rng.normal(size=(n, 3)) * rng.choice([1e-3, 1.0, 1e3])).astype(dtype)
    rotation = Rotation.random(random_state=seed).as_matrix()[:k] / rng.uniform(0.01, 1.0)
    translation = rng.normal(size=k) * 100 if translated else None
    expected = _transform_by_loop(points, rotation, translation)
    got = frames.transform(points, rotation, translation)
    assert got.dtype == points.dtype and got.flags.c_contiguous
    np.testing.assert_array_equal(got, expected)


def test_transform_broadcasts_any_other_translation_as_before():
    points = np.random.default_rng(3).normal(size=(frames.COLUMNWISE_FROM + 88, 3))
    rotation = Rotation.from_euler("z", 0.3).as_matrix()
    for translation in (np.array(2.5), np.array([2.5]), np.arange(len(points) * 3.0).reshape(-1, 3)):
        expected = _transform_by_loop(points, rotation, None) + translation
        np.testing.assert_array_equal(frames.transform(points, rotation, translation), expected)


@settings(max_examples=100, deadline=None)
@given(angles)
def test_rpy_from_matrix_is_scipys_zyx_euler(rpy):
    matrix = frames.rotation_from_rpy(np.array(rpy)).as_matrix()
    expected = Rotation.from_matrix(matrix).as_euler("ZYX")[::-1]
    np.testing.assert_allclose(frames.rpy_from_matrix(matrix), expected, atol=1e-12)


def test_rpy_from_matrix_at_gimbal_lock_puts_the_turn_in_yaw():
    matrix = frames.rotation_from_rpy(np.array([0.0, np.pi / 2, 0.4])).as_matrix()
    roll, pitch, yaw = frames.rpy_from_matrix(matrix)
    assert roll == 0.0 and abs(pitch - np.pi / 2) < 1e-7
    np.testing.assert_allclose(frames.rotation_from_rpy(np.array([roll, pitch, yaw])).as_matrix(), matrix, atol=1e-7)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(angles, min_size=2, max_size=6),
    st.lists(st.floats(0.0, 1.0), min_size=1, max_size=8),
    st.integers(0, 2**31 - 1),
)
def test_slerp_is_scipys(rpys, fractions, seed):
    """The shortest-arc interpolation SciPy's Slerp gives, within float rounding (its rotation
    vectors go through NumPy's arctan2, this through libm's)."""
    from scipy.spatial.transform import Slerp

    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.01, 1.0, len(rpys)))
    query = times[0] + np.asarray(fractions) * (times[-1] - times[0])
    rpy = np.asarray(rpys)
    got = frames.slerp(times, rpy, query).as_matrix()
    expected = Slerp(times, frames.rotation_from_rpy(rpy))(query).as_matrix()
    np.testing.assert_allclose(got, expected, atol=1e-9)
    at_knots = frames.slerp(times, rpy, times).as_matrix()
    np.testing.assert_allclose(at_knots, frames.rotation_from_rpy(rpy).as_matrix(), atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(hnp.arrays(np.float64, (4, 3, 3), elements=st.floats(-1e3, 1e3)))
def test_the_frame_swaps_are_the_matrix_products_exactly(r):
    np.testing.assert_array_equal(frames._o_to_w_rotation(r), frames.T_W_O @ r @ frames.FLIP_B_U)
    np.testing.assert_array_equal(frames._o_to_w_position(r[:, 0]), r[:, 0] @ frames.T_W_O.T)
