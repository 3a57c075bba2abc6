"""The fidelity scorecard: every twin session against the real NCLT scan."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spl import stages
from spl.config import load_config
from spl.datasets import fidelity
from spl.datasets.fidelity import REAL_SCAN
from spl.datasets.nclt import ScanPoints, read_scan
from spl.geometry import sensor
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.pipeline import run_stage

LOWEST = int(np.argmin(sensor.LASER_ELEVATION_DEG))  # the most downward laser


def points(rows) -> ScanPoints:
    """ScanPoints from (x, y, z, intensity, laser) rows in the body frame."""
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 5)
    return ScanPoints(a[:, :3].astype(np.float32), a[:, 3].astype(np.uint8), a[:, 4].astype(np.uint8))


def test_a_hand_made_scan_has_the_statistics_counted_by_hand():
    up = int(np.argmax(sensor.LASER_ELEVATION_DEG))  # 30.67 deg: above 15 deg
    scan = points(
        [
            (5.0, 0.0, 0.0, 255, LOWEST),  # ahead, on the ground
            (0.0, 5.0, -0.1, 200, LOWEST),  # right, on the ground (0.1 m up)
            (-5.0, 0.0, 0.0, 100, LOWEST),  # behind: the blocked sector, not in any share
            (3.0, 0.0, -4.0, 255, up),  # ahead, 4 m up
        ]
    )
    stats = fidelity.scan_statistics(scan)
    firings = fidelity.firings_per_laser()
    assert firings == pytest.approx(2951 * 320 / 360)
    assert stats["points per scan"] == 4
    assert stats["upward-laser share"] == 0.25
    assert stats["returns above 15 deg per scan"] == 1
    assert stats["ground-return share"] == 0.75
    assert stats["return share, all lasers"] == pytest.approx(3 / firings / 32)
    assert stats["return share, two lowest lasers"] == pytest.approx(2 / firings / 2)
    upward = int((sensor.LASER_ELEVATION_DEG > 0).sum())
    assert stats["return share, upward lasers"] == pytest.approx(1 / firings / upward)
    assert stats["intensity median"] == 227.5 and stats["intensity share at 255"] == 0.5
    ranges = np.linalg.norm(scan.xyz.astype(np.float64) - sensor.SENSOR_ORIGIN_BODY, axis=1)
    assert stats["range p50 (m)"] == pytest.approx(np.median(ranges))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 400), st.integers(0, 2**32 - 1))
def test_laser_shares_count_each_lasers_comparable_returns_as_a_loop_would(n, seed):
    rng = np.random.default_rng(seed)
    scan = points(
        np.column_stack(
            [rng.normal(0, 10, (n, 2)), rng.normal(0, 2, n), rng.integers(0, 256, n), rng.integers(0, 32, n)]
        )
    )
    expected = np.zeros(32)
    low, high = fidelity.EXCLUDED_AZIMUTH_DEG
    for (x, y, _), laser in zip(scan.xyz, scan.laser):
        azimuth = np.degrees(np.arctan2(y, x)) % 360
        if not low <= azimuth <= high:
            expected[laser] += 1
    assert np.allclose(fidelity.laser_shares(scan) * fidelity.firings_per_laser(), expected)


def test_01_on_the_twin_writes_the_scorecard_against_the_real_scan(small_twin, tmp_path):
    config = load_config("quick", overrides={"data.root": str(small_twin), "output_root": str(tmp_path), "workers": 1})
    run = Run.create(config)
    run_stage(stages.DECODE, run, progress=False, figures=False)
    card, lasers = catalog.fidelity(run)
    assert list(card["statistic"].unique()) == list(fidelity.STATISTICS)
    assert set(card["session"]) == set(config.data.sessions) == set(lasers["session"])
    real = fidelity.scan_statistics(read_scan(REAL_SCAN))
    by_name = card[card["session"] == config.data.sessions[0]].set_index("statistic")
    for name, value in real.items():
        assert by_name.loc[name, "real"] == pytest.approx(value)
        assert by_name.loc[name, "ratio"] == pytest.approx(by_name.loc[name, "twin"] / value)
        assert by_name.loc[name, "twin_q25"] <= by_name.loc[name, "twin"] <= by_name.loc[name, "twin_q75"]
    assert (card["scans"] == 40).all()  # 80 scans a session: 40 evenly spaced
    assert len(lasers) == 32 * len(config.data.sessions) and lasers["real"].between(0, 1).all()


def test_real_sessions_have_no_scorecard(tmp_path, nclt_root):
    overrides = {"data.source": "nclt", "data.root": str(nclt_root), "output_root": str(tmp_path), "workers": 1}
    run = Run.create(load_config("nclt", overrides=overrides))
    run_stage(stages.DECODE, run, progress=False, figures=False)
    assert catalog.fidelity(run) is None
    assert not run.path(stages.DECODE, "fidelity_per_laser.csv").exists()
