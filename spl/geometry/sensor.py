"""The NCLT Velodyne HDL-32E as it appears in `velodyne_sync` files: one place for its constants.

Every number here was measured on the real scan shipped in `spl/data/nclt_sample`
(session 2012-01-15, utime 1326652795280148); `tests/test_sensor_geometry.py` re-derives
each one from that file, so a wrong constant fails a test rather than a study.

Findings (body frame: x forward, y right, z down):

- The rays of all 32 lasers meet at SENSOR_ORIGIN_BODY = (0.000, 0.000, -1.030) m: every
  laser's returns lie on a cone about the body z axis with an apex there (per-laser
  elevation spread 0.005-0.016 deg, about the 5 mm quantisation). NCLT's calibration
  file gives the Velodyne at (0.002, -0.004, -0.957) m; in `velodyne_sync` the points are
  already expressed about an apex 1.03 m above the body origin with no residual tilt, so
  the study uses the measured value.
- The HDL-32E is mounted upside down: laser id k has elevation -HDL32E_NOMINAL_DEG[k]
  as seen from the sensor (id 0 looks 30.67 deg up, id 31 10.67 deg down), i.e. the
  nominal table with its sign flipped, to within 0.005 deg.
- The ground lies near body z = 0 (the body origin is at ground level).
"""

from __future__ import annotations

import numpy as np

#: Velodyne HDL-32E vertical angles (deg) by laser id, from the manufacturer's manual,
#: in the sensor's own frame (positive = towards the sensor's top).
HDL32E_NOMINAL_DEG = np.array(
    [
        -30.67,
        -9.33,
        -29.33,
        -8.00,
        -28.00,
        -6.66,
        -26.66,
        -5.33,
        -25.33,
        -4.00,
        -24.00,
        -2.67,
        -22.67,
        -1.33,
        -21.33,
        0.00,
        -20.00,
        1.33,
        -18.67,
        2.67,
        -17.33,
        4.00,
        -16.00,
        5.33,
        -14.67,
        6.67,
        -13.33,
        8.00,
        -12.00,
        9.33,
        -10.67,
        10.67,
    ],
)

N_LASERS = 32

#: Elevation above the horizontal (deg, positive up in the world) of each laser id as
#: mounted on the NCLT Segway (upside down): the nominal table negated.
LASER_ELEVATION_DEG = -HDL32E_NOMINAL_DEG

#: Apex of the laser cones in the body frame (m; x forward, y right, z down).
SENSOR_ORIGIN_BODY = np.array([0.0, 0.0, -1.030])

#: Height of the sensor above the ground (m): the body origin sits on the ground.
SENSOR_HEIGHT = 1.030

#: `velodyne_sync` quantisation: metres = uint16 * SCALE + OFFSET.
SCALE = 0.005
OFFSET = -100.0

#: HDL-32E rotation rate in NCLT (Hz) and the scan interval it implies (µs).
SCAN_RATE_HZ = 10.0
SCAN_INTERVAL_US = 100_000
