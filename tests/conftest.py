"""Shared fixtures: small NCLT-layout sessions written with the documented byte format."""

from __future__ import annotations

import os

# The suite computes in the portable mode (spl/compute/machine.py) where the CPU allows, so that the pinned
# bytes are one set on every x86-64-v3 machine; SPL_PORTABLE=0 runs it on native kernels. Set
# before anything loads NumPy: `import spl` applies it.
os.environ.setdefault("SPL_PORTABLE", "1")
import spl  # noqa: E402, F401, I001

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from spl.datasets.nclt import write_groundtruth, write_scan
from spl.geometry.frames import world_to_nclt_pose

REPO = Path(__file__).resolve().parent.parent
REAL_SCAN = REPO / "spl" / "data" / "nclt_sample" / "2012-01-15" / "velodyne_sync" / "1326652795280148.bin"
T0 = 1_335_000_000_000_000  # µs, an NCLT-era utime


def write_fixture_session(
    root: Path,
    date: str,
    n_scans: int = 5,
    n_points: int = 200,
    speed: float = 1.0,
    gt_layout: str = "ground_truth",
    seed: int = 0,
) -> dict:
    """A straight drive along +x of W at `speed` m/s, 10 Hz scans of random points.

    Ground truth is written at 50 Hz from 0.2 s before the first scan to 0.2 s after the
    last, in NCLT's frame, so every scan is inside the span. Returns what was written.
    """
    rng = np.random.default_rng(seed)
    scan_dir = root / date / "velodyne_sync"
    scan_dir.mkdir(parents=True, exist_ok=True)
    utimes = T0 + np.arange(n_scans, dtype=np.int64) * 100_000
    for u in utimes:
        xyz = rng.uniform(-20, 20, size=(n_points, 3)).round(3)
        write_scan(scan_dir / f"{u}.bin", xyz, rng.integers(0, 256, n_points), rng.integers(0, 32, n_points))
    gt_t = np.arange(utimes[0] - 200_000, utimes[-1] + 200_001, 20_000, dtype=np.int64)
    xyz_w = np.column_stack([(gt_t - T0) * 1e-6 * speed, np.zeros(len(gt_t)), np.zeros(len(gt_t))])
    xyz_o, rpy_o = world_to_nclt_pose(xyz_w, np.zeros((len(gt_t), 3)))
    gt_dir = {"ground_truth": root / "ground_truth", "session": root / date, "root": root}[gt_layout]
    gt_dir.mkdir(parents=True, exist_ok=True)
    write_groundtruth(gt_dir / f"groundtruth_{date}.csv", gt_t, xyz_o, rpy_o)
    return {"utimes": utimes, "scan_dir": scan_dir, "groundtruth": gt_dir / f"groundtruth_{date}.csv"}


@pytest.fixture
def nclt_root(tmp_path: Path) -> Path:
    """Two fixture sessions (the study's default dates) under one NCLT-layout root."""
    root = tmp_path / "nclt"
    write_fixture_session(root, "2012-05-26", n_scans=6, seed=1)
    write_fixture_session(root, "2012-08-04", n_scans=4, seed=2)
    return root


@pytest.fixture(scope="session")
def small_twin(tmp_path_factory) -> Path:
    """A few hundred metres of the quick twin (80 scans per session), written once per test session."""
    from spl.config import load_config
    from spl.twin import synth

    root = tmp_path_factory.mktemp("small_twin")
    cfg = load_config("quick", overrides={"twin.max_scans": 80})
    synth(cfg.twin, root, cfg.data.sessions, seed=cfg.seed, workers=1, progress=False)
    return root
