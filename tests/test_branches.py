"""Bare branches: a leafless tree with branches returns above its trunk, one
without returns nothing there; branches draw from their own stream, so nothing else moves."""

from __future__ import annotations

import numpy as np
import pytest

from spl.config import load_config
from spl.datasets.nclt import NCLTSession
from spl.geometry import sensor
from spl.twin import synth
from spl.twin.meshes import CLASS_ID, MeshSoup

SESSION = "2012-05-26"


def test_a_segment_runs_from_its_start_to_its_end_with_its_radius():
    soup = MeshSoup()
    start, end = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]]), np.array([[1.0, 2.0, 5.0], [3.0, 4.0, 0.0]])
    soup.segments(start, end, np.array([0.05, 0.1]), np.array([7, 8]), 1, 0)
    verts = soup.vertices[0].astype(np.float64).reshape(2, -1, 3)
    for v, a, b, r in zip(verts, start, end, (0.05, 0.1)):
        axis = (b - a) / np.linalg.norm(b - a)
        along = (v - a) @ axis
        radial = np.linalg.norm((v - a) - along[:, None] * axis, axis=1)
        assert along.min() == pytest.approx(0, abs=1e-5) and along.max() == pytest.approx(
            np.linalg.norm(b - a), abs=1e-5
        )
        assert set(np.round(radial, 5)) <= {0.0, r}  # the rim at the radius, the cap centres on the axis
    assert list(soup.objects[0][:1]) == [7] and soup.objects[0][-1] == 8


def _bare_twin(root, branches: int):
    overrides = {"twin.max_scans": 30, "twin.foliage_density": [0.0], "twin.branches_per_tree": branches}
    cfg = load_config("quick", overrides=overrides)
    synth(cfg.twin, root, [SESSION], seed=cfg.seed, workers=1, progress=False)
    return root


def _branch_returns(root) -> tuple[int, int]:
    """(returns of class tree_branch, how many of them came from lasers above the horizon)."""
    session = NCLTSession(root, SESSION)
    total = upward = 0
    for i in range(len(session)):
        scan = session[i]
        branch = np.load(root / SESSION / "labels" / f"{scan.utime}.npy")["class"] == CLASS_ID["tree_branch"]
        total += int(branch.sum())
        upward += int((sensor.LASER_ELEVATION_DEG[scan.read().laser[branch]] > 0).sum())
    return total, upward


def test_a_bare_tree_with_branches_returns_from_them_and_one_without_does_not(tmp_path):
    bare = _bare_twin(tmp_path / "bare", 0)
    branched = _bare_twin(tmp_path / "branched", 8)
    assert _branch_returns(bare) == (0, 0)
    total, upward = _branch_returns(branched)
    assert total > 100 and upward > total / 2  # branches spread above the sensor, into the crown's space
    # their own random stream: every object is where it was
    assert (bare / "objects.csv").read_bytes() == (branched / "objects.csv").read_bytes()
    assert (bare / "poles_gt.csv").read_bytes() == (branched / "poles_gt.csv").read_bytes()
