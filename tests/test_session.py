"""NCLT session folders: discovery, listing, poses, streaming and bad layouts."""

from __future__ import annotations

import numpy as np
import pytest

from spl.datasets import DATASETS
from spl.datasets.nclt import NCLTSession, discover_sessions
from spl.errors import MissingInputError
from tests.conftest import T0, write_fixture_session


@pytest.mark.parametrize("layout", ["ground_truth", "session", "root"])
def test_ground_truth_is_found_in_each_documented_place(tmp_path, layout):
    info = write_fixture_session(tmp_path, "2012-05-26", n_scans=3, gt_layout=layout)
    session = NCLTSession(tmp_path, "2012-05-26")
    assert session.groundtruth_path == info["groundtruth"]
    assert len(session) == 3


def test_scans_are_sorted_indexed_and_posed(tmp_path):
    info = write_fixture_session(tmp_path, "2012-05-26", n_scans=5, speed=2.0)
    session = DATASETS["nclt"](tmp_path, "2012-05-26")
    np.testing.assert_array_equal(session.utimes, info["utimes"])
    scan = session[3]
    assert scan.utime == T0 + 300_000
    # Straight drive along +x of W at 2 m/s: 0.3 s after T0 the body is at x = 0.6 m.
    np.testing.assert_allclose(scan.xyz_w, [0.6, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(scan.rpy_w, 0.0, atol=1e-12)
    assert session[-1].utime == info["utimes"][-1]
    with pytest.raises(IndexError):
        session[5]
    # The sensor sits 1.03 m above the body origin, which is on the ground.
    np.testing.assert_allclose(scan.sensor_world, [0.6, 0.0, 1.03], atol=1e-9)


def test_points_in_world_follow_the_pose(tmp_path):
    write_fixture_session(tmp_path, "2012-05-26", n_scans=2, speed=1.0)
    scan = NCLTSession(tmp_path, "2012-05-26")[1]
    pts = scan.read()
    world = scan.points_world(pts)
    # Level heading +x of W: x_w = x_b + 0.1, y_w = -y_b, z_w = -z_b.
    expected = np.column_stack([pts.xyz[:, 0] + 0.1, -pts.xyz[:, 1], -pts.xyz[:, 2]])
    np.testing.assert_allclose(world, expected, atol=1e-6)


def test_iteration_streams_without_decoding(tmp_path, monkeypatch):
    write_fixture_session(tmp_path, "2012-05-26", n_scans=4)
    session = NCLTSession(tmp_path, "2012-05-26")
    import spl.datasets.nclt as nclt

    calls = []
    monkeypatch.setattr(nclt, "read_scan", lambda p: calls.append(p))
    assert [s.utime for s in session] == list(session.utimes)
    assert calls == []  # listing and posing never reads a point


def test_stray_files_and_scans_outside_ground_truth_are_skipped_and_counted(tmp_path):
    info = write_fixture_session(tmp_path, "2012-05-26", n_scans=3)
    (info["scan_dir"] / "notes.txt").write_text("x")
    (info["scan_dir"] / "12abc.bin").write_bytes(b"\0" * 8)
    (info["scan_dir"] / ".1335.bin.tmp-99").write_bytes(b"\0")  # an interrupted writer's file
    late = info["utimes"][-1] + 10_000_000
    (info["scan_dir"] / f"{late}.bin").write_bytes(b"\0" * 8)
    session = NCLTSession(tmp_path, "2012-05-26")
    assert len(session) == 3
    assert session.skipped == {"file name is not <utime>.bin": 2, "outside ground-truth time span": 1}
    assert session.skipped_examples["outside ground-truth time span"] == [str(late)]


def test_missing_velodyne_sync_and_ground_truth_list_where_we_looked(tmp_path):
    (tmp_path / "2012-05-26").mkdir()
    with pytest.raises(MissingInputError, match="velodyne_sync"):
        NCLTSession(tmp_path, "2012-05-26")
    (tmp_path / "2012-05-26" / "velodyne_sync").mkdir()
    with pytest.raises(MissingInputError) as info:
        NCLTSession(tmp_path, "2012-05-26")
    message = str(info.value)
    for place in ("2012-05-26/groundtruth_2012-05-26.csv", "ground_truth/groundtruth_2012-05-26.csv"):
        assert place in message


def test_discover_sessions(tmp_path):
    write_fixture_session(tmp_path, "2012-08-04")
    write_fixture_session(tmp_path, "2012-05-26")
    (tmp_path / "not-a-session").mkdir()
    assert discover_sessions(tmp_path) == ["2012-05-26", "2012-08-04"]
