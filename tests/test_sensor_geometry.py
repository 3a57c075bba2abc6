"""Sensor facts established from the real NCLT scan (2012-01-15, utime 1326652795280148).

These tests re-derive every constant of `spl.geometry.sensor` from the data, so a wrong constant,
a wrong decoder or a wrong frame fails here.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from spl.datasets.nclt import read_scan
from spl.geometry import sensor
from spl.runs.fingerprints import file_sha256
from tests.conftest import REAL_SCAN


@pytest.fixture(scope="module")
def real():
    return read_scan(REAL_SCAN)


def test_real_scan_is_the_documented_file(real):
    assert file_sha256(REAL_SCAN) == "56c0aead58880ca33625aa75af52579f2c3bf6e5f2a2f8e698a6113f802351c8"
    assert len(real) == 23_546
    assert real.xyz.dtype == np.float32 and real.xyz.shape == (23_546, 3)
    assert set(np.unique(real.laser)) == set(range(32))


def _elevation_deg(xyz: np.ndarray, origin: np.ndarray) -> np.ndarray:
    d = xyz.astype(np.float64) - origin
    # Body z points down: elevation above the horizontal is atan2(-dz, horizontal distance).
    return np.degrees(np.arctan2(-d[:, 2], np.hypot(d[:, 0], d[:, 1])))


def test_sensor_origin_is_the_common_apex_of_the_laser_cones(real):
    """Fit the point from which every laser sees its returns at one fixed elevation."""

    def residuals(origin):
        el = _elevation_deg(real.xyz, origin)
        medians = np.array([np.median(el[real.laser == k]) for k in range(32)])
        return el - medians[real.laser]

    fit = least_squares(residuals, x0=[0.0, 0.0, -0.5], loss="soft_l1", f_scale=0.01)
    assert np.allclose(fit.x, sensor.SENSOR_ORIGIN_BODY, atol=0.005), fit.x
    # About the fitted apex the cones are sharp: spread of a few thousandths of a degree.
    spread = np.median(np.abs(residuals(fit.x)))
    assert spread < 0.01


def test_lasers_have_the_negated_hdl32e_table_upside_down_mount(real):
    el = _elevation_deg(real.xyz, sensor.SENSOR_ORIGIN_BODY)
    measured = np.array([np.median(el[real.laser == k]) for k in range(32)])
    assert np.allclose(measured, sensor.LASER_ELEVATION_DEG, atol=0.02), measured - sensor.LASER_ELEVATION_DEG
    assert np.allclose(measured, -sensor.HDL32E_NOMINAL_DEG, atol=0.02)
    # Upside down: laser 0, the HDL-32E's lowest beam (-30.67 deg), looks up here.
    assert measured[0] == pytest.approx(30.67, abs=0.02)
    assert measured[31] == pytest.approx(-10.67, abs=0.02)
    # Per-laser spread stays at the quantisation level for every laser.
    spread = [np.percentile(np.abs(el[real.laser == k] - measured[k]), 90) for k in range(32)]
    assert max(spread) < 0.05


def test_ground_lies_at_body_z_zero(real):
    """Flat ground seen by the downward lasers: body z (down) of those returns peaks near 0."""
    el = sensor.LASER_ELEVATION_DEG[real.laser]
    down = el < -5  # beams reaching the ground within ~12 m
    z = real.xyz[down, 2].astype(np.float64)
    hist, edges = np.histogram(z, bins=np.arange(-2.0, 1.0, 0.05))
    ground_z = edges[np.argmax(hist)] + 0.025
    assert abs(ground_z) <= 0.1, ground_z
    # The sensor height above that ground is the apex depth.
    assert sensor.SENSOR_HEIGHT == pytest.approx(-sensor.SENSOR_ORIGIN_BODY[2])
    assert sensor.SENSOR_HEIGHT - (-ground_z) == pytest.approx(1.03, abs=0.1)


def test_real_scan_statistics_for_the_twin_calibration(real):
    """Numbers the twin is calibrated against; pinned so they are visibly data, not guesses."""
    d = real.xyz.astype(np.float64) - sensor.SENSOR_ORIGIN_BODY
    horizontal = np.hypot(d[:, 0], d[:, 1])
    assert np.median(horizontal) == pytest.approx(13.33, abs=0.05)
    up_share = np.mean(sensor.LASER_ELEVATION_DEG[real.laser] > 0)
    assert up_share == pytest.approx(0.328, abs=0.002)
