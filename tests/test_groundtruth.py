"""groundtruth_<date>.csv: parsing, validation and pose interpolation."""

from __future__ import annotations

import numpy as np
import pytest

from spl.datasets.nclt import read_groundtruth, write_groundtruth
from spl.errors import GroundTruthError
from spl.geometry import frames


def _write(tmp_path, text, name="groundtruth_2012-05-26.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_reads_the_download_format_and_a_header(tmp_path):
    rows = "1000,1,2,3,0.1,0.2,0.3\n2000,2,3,4,0.1,0.2,0.4\n"
    gt = read_groundtruth(_write(tmp_path, rows))
    np.testing.assert_array_equal(gt.utime, [1000, 2000])
    assert gt.utime.dtype == np.int64
    np.testing.assert_array_equal(gt.xyz, [[1, 2, 3], [2, 3, 4]])
    np.testing.assert_array_equal(gt.rpy[:, 2], [0.3, 0.4])
    with_header = read_groundtruth(_write(tmp_path, "utime,x,y,z,roll,pitch,yaw\n" + rows, "h.csv"))
    np.testing.assert_array_equal(with_header.utime, gt.utime)


def test_nan_rows_are_dropped_and_counted(tmp_path):
    gt = read_groundtruth(_write(tmp_path, "1000,nan,nan,nan,nan,nan,nan\n2000,1,1,1,0,0,0\n3000,2,2,2,0,0,0\n"))
    assert len(gt) == 2 and gt.n_nan_rows == 1


def test_identical_duplicates_are_dropped_and_counted(tmp_path):
    gt = read_groundtruth(_write(tmp_path, "1000,1,1,1,0,0,0\n1000,1,1,1,0,0,0\n2000,2,2,2,0,0,0\n"))
    assert len(gt) == 2 and gt.n_duplicate_rows == 1


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1000,1,2,3,0.1,0.2\n", "6 columns, expected 7"),
        ("1000,1,1,1,0,0,0\n1000,2,2,2,0,0,0\n", "rows 1 and 2 give different poses for the same utime 1000"),
        ("2000,1,1,1,0,0,0\n1000,2,2,2,0,0,0\n", "row 2 .utime 1000. comes before row 1"),
        ("1000,1,1,1,0,0,0\n2000,abc,1,1,0,0,0\n", "row 2, column 'x': 'abc' is not a number"),
        ("", "empty file"),
        ("1000,nan,1,1,0,0,0\n", "no pose without NaN"),
    ],
)
def test_bad_ground_truth_names_the_file_and_row(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(GroundTruthError, match=message) as info:
        read_groundtruth(path)
    assert str(path) in str(info.value)


def test_interpolation_is_linear_in_position_and_slerp_in_rotation(tmp_path):
    path = tmp_path / "gt.csv"
    # In NCLT's frame: from (0,0,0) heading north to (2,4,0) heading east (yaw 0 -> 90 deg).
    write_groundtruth(path, [0, 1_000_000], [[0, 0, 0], [2, 4, 0]], [[0, 0, 0], [0, 0, np.pi / 2]])
    gt = read_groundtruth(path)
    inside, xyz_w, rpy_w = gt.interpolate(np.array([-1, 250_000, 500_000, 1_000_000, 1_000_001]))
    np.testing.assert_array_equal(inside, [False, True, True, True, False])
    # Positions in W: x_w = east = y_o, y_w = north = x_o.
    np.testing.assert_allclose(xyz_w, [[1.0, 0.5, 0], [2.0, 1.0, 0], [4.0, 2.0, 0]], atol=1e-9)
    # NCLT yaw 0 (north) = W yaw 90 deg; yaw 90 (east) = W yaw 0; slerp halfway = 45 deg.
    np.testing.assert_allclose(np.degrees(rpy_w[:, 2]), [67.5, 45.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(rpy_w[:, :2], 0.0, atol=1e-12)


def test_slerp_takes_the_short_way_across_plus_minus_pi(tmp_path):
    path = tmp_path / "gt.csv"
    write_groundtruth(path, [0, 1000], [[0, 0, 0]] * 2, [[0, 0, np.radians(170)], [0, 0, np.radians(-170)]])
    _, _, rpy_w = read_groundtruth(path).interpolate(np.array([500]))
    # NCLT yaw 180 deg (south) -> W heading -y, i.e. yaw -90 deg.
    r = frames.rotation_from_rpy(rpy_w[0]).as_matrix()
    np.testing.assert_allclose(r[:, 0], [0, -1, 0], atol=1e-9)
