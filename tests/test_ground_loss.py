"""Lost ground: patches of ground that return nothing, as the real scan's lowest
lasers lose whole stretches; the scorecard's stretches of azimuth that measure it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spl.config import load_config
from spl.config.twin import TwinConfig
from spl.datasets import fidelity
from spl.datasets.nclt import NCLTSession, ScanPoints
from spl.errors import ConfigError
from spl.geometry import sensor
from spl.twin import synth
from spl.twin.meshes import CLASS_ID, MATERIAL_ID
from spl.twin.sensor_model import Caster
from spl.twin.world import lost_ground

SESSION = "2012-05-26"


def _lost(shape, share, sigma, k=0, seed=0):
    i, j = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    return lost_ground(shape, (i.ravel(), j.ravel()), share, sigma, seed, k).reshape(shape)


def _neighbour_lost(lost: np.ndarray) -> float:
    """P(the cell to the right is lost | this one is)."""
    pairs = lost[:, :-1]
    return float((pairs & lost[:, 1:]).sum() / pairs.sum())


def test_lost_ground_is_its_share_of_the_cells_in_patches_that_grow_with_their_size():
    small, large = _lost((300, 300), 0.3, 0.5), _lost((300, 300), 0.3, 3.0)
    for lost in (small, large):
        assert lost.sum() == pytest.approx(0.3 * lost.size, abs=1)
    # independent cells would have a lost neighbour with P = 0.3; patches have more, larger ones most
    assert 0.3 < _neighbour_lost(small) < _neighbour_lost(large)
    assert _neighbour_lost(large) > 0.8
    assert (_lost((300, 300), 0.3, 3.0) == large).all()  # drawn from the seed
    assert (_lost((300, 300), 0.3, 3.0, k=1) != large).mean() > 0.2  # each session its own
    assert not _lost((50, 50), 0.0, 1.0).any()


def _plane_caster(material: str) -> Caster:
    """A 200 x 200 m ground plane at z = 0 in W of one material."""
    vertices = np.array([[-100, -100, 0], [100, -100, 0], [100, 100, 0], [-100, 100, 0]], dtype=np.float64)
    arrays = {
        "vertices": vertices,
        "triangles": np.array([[0, 1, 2], [0, 2, 3]]),
        "tri_object": np.zeros(2, np.uint32),
        "tri_class": np.full(2, CLASS_ID["ground"], np.uint8),
        "tri_material": np.full(2, MATERIAL_ID[material], np.uint8),
    }
    return Caster(arrays, TwinConfig(), nthreads=1)


def test_a_ray_onto_lost_ground_returns_nothing_and_onto_concrete_it_does():
    pose = (np.zeros(3), np.zeros(3))
    concrete = _plane_caster("concrete").scan(*pose, np.random.default_rng(0))
    lost = _plane_caster("no_return").scan(*pose, np.random.default_rng(0))
    ground = CLASS_ID["ground"]
    assert (concrete["class"] == ground).sum() > 10_000 and (lost["class"] == ground).sum() == 0
    assert (lost["class"] == CLASS_ID["robot"]).all() and len(lost["class"])  # its own rear fixture still


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 400), st.integers(0, 2**32 - 1))
def test_ground_stretches_count_each_low_lasers_returns_per_stretch_as_a_loop_would(n, seed):
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.normal(0, 10, (n, 2)), rng.normal(0, 2, n)]).astype(np.float32)
    scan = ScanPoints(xyz, rng.integers(0, 256, n).astype(np.uint8), rng.integers(0, 32, n).astype(np.uint8))
    lowest = list(np.argsort(sensor.LASER_ELEVATION_DEG)[: fidelity.GROUND_LASERS])
    low, high = fidelity.EXCLUDED_AZIMUTH_DEG
    starts = [s for s in np.arange(0, 360, fidelity.STRETCH_DEG) if s + fidelity.STRETCH_DEG <= low or s >= high]
    expected = np.zeros((len(lowest), len(starts)))
    for (x, y, _), laser in zip(scan.xyz, scan.laser):
        azimuth = np.degrees(np.arctan2(y, x)) % 360
        for b, s in enumerate(starts):
            if laser in lowest and s <= azimuth < s + fidelity.STRETCH_DEG:
                expected[lowest.index(laser), b] += 1
    firings = fidelity.STRETCH_DEG / fidelity.AZIMUTH_STEP_DEG
    assert np.allclose(fidelity.ground_stretches(scan), expected.ravel() / firings)


def test_a_stretch_is_full_empty_or_partial_by_its_returns_per_firing():
    laser = int(np.argmin(sensor.LASER_ELEVATION_DEG))
    firings = int(round(fidelity.STRETCH_DEG / fidelity.AZIMUTH_STEP_DEG))
    azimuth = np.radians(np.concatenate([np.linspace(0.5, 9.5, firings), np.linspace(10.5, 19.5, firings // 2)]))
    xyz = np.column_stack([np.cos(azimuth) * 5, np.sin(azimuth) * 5, np.zeros_like(azimuth)]).astype(np.float32)
    scan = ScanPoints(xyz, np.full(len(xyz), 255, np.uint8), np.full(len(xyz), laser, np.uint8))
    stats = fidelity.scan_statistics(scan)
    stretches = len(fidelity.ground_stretches(scan))  # every low laser's; four of them return nothing
    assert stats["full ground stretches"] == pytest.approx(1 / stretches)  # 0-10 deg: every firing
    assert stats["partial ground stretches"] == pytest.approx(1 / stretches)  # 10-20 deg: half of them
    assert stats["empty ground stretches"] == pytest.approx(1 - 2 / stretches)


def _twin(root, share: float):
    cfg = load_config("quick", overrides={"twin.max_scans": 6, "twin.ground_loss_share": [share]})
    synth(cfg.twin, root, [SESSION], seed=cfg.seed, workers=1, progress=False)
    return NCLTSession(root, SESSION)


def test_lost_ground_removes_ground_returns_only(tmp_path):
    base, lost = _twin(tmp_path / "base", 0.0), _twin(tmp_path / "lost", 0.3)
    assert (tmp_path / "base" / "objects.csv").read_bytes() == (tmp_path / "lost" / "objects.csv").read_bytes()
    ground = {"base": 0, "lost": 0}
    for i in range(len(base)):
        for name, session in (("base", base), ("lost", lost)):
            scan = session[i]
            labels = np.load(session.root / SESSION / "labels" / f"{scan.utime}.npy")["class"]
            ground[name] += int((labels == CLASS_ID["ground"]).sum())
            if name == "base":
                kept = scan.read().xyz[labels != CLASS_ID["ground"]]
            else:  # every other return where it was: each ray's range is drawn whether it returns or not
                assert np.array_equal(scan.read().xyz[labels != CLASS_ID["ground"]], kept)
    assert 0.5 * ground["base"] < ground["lost"] < 0.85 * ground["base"]


def test_a_ground_loss_share_must_be_below_one():
    with pytest.raises(ConfigError, match="ground_loss_share"):
        load_config("quick", overrides={"twin.ground_loss_share": [1.0]})
    with pytest.raises(ConfigError, match="ground_loss_patch_m"):
        load_config("quick", overrides={"twin.ground_loss_patch_m": 0.0})
