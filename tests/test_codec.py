"""velodyne_sync codec: exact bytes, round trips (property tests) and bad files."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from spl.datasets.nclt import COORD_MAX, COORD_MIN, decode_scan, encode_scan, read_scan, write_scan
from spl.errors import ScanFormatError


def test_decodes_hand_built_records_exactly():
    # x = 20000 -> 0.000 m, y = 20200 -> 1.000 m, z = 19800 -> -1.000 m, intensity 7, laser 31
    record = np.array([20000, 20200, 19800], "<u2").tobytes() + bytes([7, 31])
    record2 = np.array([0, 65535, 20001], "<u2").tobytes() + bytes([255, 0])
    scan = decode_scan(record + record2)
    assert scan.xyz.dtype == np.float32
    np.testing.assert_array_equal(scan.xyz, np.float32([[0.0, 1.0, -1.0], [-100.0, 227.675, 0.005]]))
    np.testing.assert_array_equal(scan.intensity, [7, 255])
    np.testing.assert_array_equal(scan.laser, [31, 0])


grid_points = arrays(np.int64, st.tuples(st.integers(1, 50), st.just(3)), elements=st.integers(0, 65535))


@settings(max_examples=60, deadline=None)
@given(grid_points, st.data())
def test_points_on_the_5mm_grid_survive_a_round_trip(words, data):
    n = len(words)
    xyz = words * 0.005 - 100.0
    intensity = np.array(data.draw(st.lists(st.integers(0, 255), min_size=n, max_size=n)))
    laser = np.array(data.draw(st.lists(st.integers(0, 31), min_size=n, max_size=n)))
    scan = decode_scan(encode_scan(xyz, intensity, laser))
    np.testing.assert_array_equal(scan.xyz, xyz.astype(np.float32))
    np.testing.assert_array_equal(scan.intensity, intensity)
    np.testing.assert_array_equal(scan.laser, laser)


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 50), st.just(3)), elements=st.floats(COORD_MIN, COORD_MAX - 0.0025)))
def test_any_point_in_range_is_quantised_to_within_half_a_step(xyz):
    scan = decode_scan(encode_scan(xyz, np.zeros(len(xyz)), np.zeros(len(xyz))))
    assert np.max(np.abs(scan.xyz - xyz)) <= 0.0025 + 1e-5


def test_encode_rejects_unrepresentable_input():
    with pytest.raises(ValueError, match="representable range"):
        encode_scan(np.array([[300.0, 0, 0]]), [0], [0])
    with pytest.raises(ValueError, match="NaN"):
        encode_scan(np.array([[np.nan, 0, 0]]), [0], [0])
    with pytest.raises(ValueError, match="laser ids"):
        encode_scan(np.zeros((1, 3)), [0], [32])


def test_write_scan_is_atomic_and_readable(tmp_path):
    path = tmp_path / "1.bin"
    write_scan(path, np.zeros((3, 3)), [1, 2, 3], [0, 1, 2])
    assert [p.name for p in tmp_path.iterdir()] == ["1.bin"]
    assert len(read_scan(path)) == 3


@pytest.mark.parametrize(
    ("payload", "message"),
    [
        (b"", "empty scan file"),
        (b"\x00" * 12, "not a multiple of 8"),
        (np.array([1, 2, 3], "<u2").tobytes() + bytes([0, 40]), "laser id 40"),
    ],
)
def test_bad_scan_files_name_the_file_and_the_problem(tmp_path, payload, message):
    path = tmp_path / "1335000000000000.bin"
    path.write_bytes(payload)
    with pytest.raises(ScanFormatError, match=message) as info:
        read_scan(path)
    assert str(path) in str(info.value)
