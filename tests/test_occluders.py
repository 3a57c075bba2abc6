"""07's occluded copies: panels that leave a pole the asked share of its returns and move nothing
else, the boxes' ray test against an explicit loop, and the distance x points tables by hand."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spl.config import load_config
from spl.config.twin import twin_profile
from spl.geometry import frames
from spl.stages.sweep import occluders, points_grid
from spl.stages.sweep.render import cast
from spl.twin.meshes import CLASS_ID
from spl.twin.sensor_model import OCCLUDER_OBJECT_ID, Caster, Occluders
from tests.test_sweep import _open_field

POLE_ID = 1  # _open_field's pole, at the origin


@pytest.fixture(scope="module")
def field_caster():
    return Caster(_open_field(), twin_profile("quick"))  # the twin's noise, dropout and signal loss


def _clear_and_hidden(caster: Caster, distance: float, share: float, seed: int, side: int = 1):
    pose = np.array([-distance, 0.0, 0.0, 0.0, 0.0, 0.3 * (seed % 3) - 0.3])  # the pole at the origin
    stream = [seed, int(distance * 10)]
    _, _, clear = cast(caster, pose, np.zeros(2), 4.0, np.random.default_rng(stream))
    rays = clear["ray"][clear["object_id"] == POLE_ID]
    rotation = frames.body_to_world_matrix(pose[:3], pose[3:])[:3, :3]
    apex = frames.sensor_positions(pose[:3], pose[3:])[0]
    dirs = frames.transform(caster.pattern.dirs_body[rays], rotation)
    grid = (caster.pattern.laser[rays], rays // caster.cfg.n_lasers)
    panels, kept = occluders.place(dirs, *grid, apex, np.zeros(2), share, 3.5, side)
    _, _, hidden = cast(caster, pose, np.zeros(2), 4.0, np.random.default_rng(stream), panels)
    return clear, hidden, panels, kept, grid


@pytest.mark.parametrize("distance", [3.0, 5.0, 7.5, 10.0, 20.0, 30.0])
@pytest.mark.parametrize("share", [0.3, 0.1, 0.03, 0.01])
def test_the_pole_keeps_the_asked_share_up_to_one_column(field_caster, distance, share):
    for seed, side in ((0, 1), (1, -1)):
        clear, hidden, _, kept, (_, column) = _clear_and_hidden(field_caster, distance, share, seed, side)
        n = int((clear["object_id"] == POLE_ID).sum())
        got = int((hidden["object_id"] == POLE_ID).sum())
        assert got == kept.sum()  # the placement's prediction is the cast
        asked = max(1, round(share * n))
        # whole columns are kept: the excess is less than one kept column's returns
        per_column = np.bincount(column[kept] - column.min()).max()
        assert asked <= got < asked + per_column, (n, asked, got, per_column)
        if asked >= 10:  # measured on this field, 3-30 m: at most 1.36 (15 kept for 11 asked at 7.5 m)
            assert got / asked <= 1.4


def test_nothing_but_the_blocked_rays_changes(field_caster):
    clear, hidden, panels, _, _ = _clear_and_hidden(field_caster, 7.5, 0.03, 4)
    before = dict(zip(clear["ray"].tolist(), clear["xyz"].tolist()))
    after = dict(zip(hidden["ray"].tolist(), hidden["xyz"].tolist()))
    on_panel = set(hidden["ray"][hidden["object_id"] == OCCLUDER_OBJECT_ID].tolist())
    assert on_panel  # at 4 m from the sensor the panels return
    # every ray the panels left returns the same point; every ray that changed met a panel
    pattern = field_caster.pattern
    rays = np.array(sorted(set(before) | set(after)))
    pose = np.array([-7.5, 0.0, 0.0, 0.0, 0.0, 0.3 * (4 % 3) - 0.3])
    rotation = frames.body_to_world_matrix(pose[:3], pose[3:])[:3, :3]
    apex = frames.sensor_positions(pose[:3], pose[3:])[0]
    met = np.isfinite(panels.hits(apex, frames.transform(pattern.dirs_body[rays], rotation))[0])
    for ray, blocked in zip(rays.tolist(), met):
        if not blocked:
            assert before.get(ray) == after.get(ray)
    changed = {r for r in rays.tolist() if before.get(r) != after.get(r)}
    assert changed and changed <= set(rays[met].tolist())
    assert on_panel <= set(rays[met].tolist())


def test_no_occluders_cast_the_same_scan(field_caster):
    pose = np.array([-10.0, 1.0, 0.0, 0.0, 0.0, 0.2])
    a = field_caster.scan(pose[:3], pose[3:], np.random.default_rng(3))
    none = Occluders(np.zeros((0, 7)), np.zeros(0, np.uint8), np.zeros(0))
    b = field_caster.scan(pose[:3], pose[3:], np.random.default_rng(3), occluders=none)
    for key in ("xyz", "intensity", "laser", "object_id", "class", "ray"):
        np.testing.assert_array_equal(a[key], b[key])


def _slab_loop(origin, dirs, box):
    """One ray at a time: the box's frame, the slab test, the nearest entry in front."""
    x, y, z0, yaw, length, width, height = box
    c, s = np.cos(yaw), np.sin(yaw)
    out = []
    for d in dirs:
        o = np.array([c * (origin[0] - x) + s * (origin[1] - y), -s * (origin[0] - x) + c * (origin[1] - y), origin[2]])
        v = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])
        lo, hi = -np.inf, np.inf
        for axis, (a, b) in enumerate(((-length / 2, length / 2), (-width / 2, width / 2), (z0, z0 + height))):
            if v[axis] == 0:
                if not a <= o[axis] <= b:
                    lo, hi = np.inf, -np.inf
                continue
            t1, t2 = (a - o[axis]) / v[axis], (b - o[axis]) / v[axis]
            lo, hi = max(lo, min(t1, t2)), min(hi, max(t1, t2))
        out.append(lo if lo <= hi and lo > 0 else np.inf)
    return np.array(out)


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-5, 5),
    st.floats(-5, 5),
    st.floats(0, 2 * np.pi),
    st.floats(0.1, 4),
    st.floats(0.01, 2),
    st.floats(0.2, 5),
    st.integers(0, 2**16),
)
def test_box_hits_equal_an_explicit_loop(x, y, yaw, length, width, height, seed):
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(64, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    origin = np.array([0.0, 0.0, 1.0])
    box = np.array([x, y, -0.5, yaw, length, width, height])
    panels = Occluders(box[None], np.array([CLASS_ID["wall"]], np.uint8), np.array([0.65]))
    t, _, which = panels.hits(origin, dirs)
    expected = _slab_loop(origin, dirs, box)
    np.testing.assert_allclose(t, expected, rtol=1e-9, atol=1e-9)
    assert ((which == 0) == np.isfinite(expected)).all()


# --------------------------------------------------------------------------- the tables


def test_bands_and_range_bins_by_hand():
    assert points_grid.band_labels([5, 10, 30]) == ["0", "1-5", "6-10", "11-30", "> 30"]
    bands = points_grid.band_index(np.array([0, 1, 5, 6, 10, 11, 30, 31, 500]), [5, 10, 30])
    assert bands.tolist() == [0, 1, 1, 2, 2, 3, 3, 4, 4]
    assert points_grid.range_labels([5.0, 10.0]) == ["<= 5", "(5, 10]", "> 10"]
    assert points_grid.range_index(np.array([3.0, 5.0, 7.5, 10.0, 15.0]), [5.0, 10.0]).tolist() == [0, 0, 1, 1, 2]


def _hand_made():
    """Two landmarks at 7.5 m, one position each and one occluded copy of it; a pair of rows per
    position (true, detected); two methods, one training seed, two draws."""
    obs = pd.DataFrame(
        {
            "obs_id": [0, 1, 2, 3],
            "variant": ["true", "detected"] * 2,
            "landmark_id": [0, 0, 1, 1],
            "distance": 7.5,
            "n_points": [40, 38, 4, 0],  # landmark 1's detected view missed its pole
        }
    )
    rows = []
    for method, hits in (("cl", {0: 0, 1: 0, 2: 0, 3: 5}), ("sl", {0: 0, 1: 3, 2: 2, 3: 5})):
        for draw in (0, 1):
            for o in range(4):
                rank = hits[o] if draw == 0 else 0
                rows.append((method, obs.variant[o], 0, draw, o, obs.landmark_id[o], 7.5, rank))
    ranks = pd.DataFrame(
        rows, columns=["method", "variant", "train_seed", "seed", "obs_id", "landmark_id", "distance", "rank"]
    )
    return obs, ranks


def test_pole_points_are_the_true_variants_count_for_both_rows():
    obs, _ = _hand_made()
    assert points_grid.pole_points(obs).tolist() == [40, 40, 4, 4]


def test_recall_and_paired_cells_equal_a_hand_count():
    obs, ranks = _hand_made()
    frame = points_grid.cells(ranks, obs, [5.0, 7.5, 10.0], [5.0, 10.0], [5, 10, 30])
    stats = dict(n_resamples=50, level=0.95, seed=0, min_queries=1)
    recall = points_grid.recall_by_points(frame, [5.0, 7.5, 10.0], [5.0, 10.0], [5, 10, 30], [1], **stats)
    cell = recall[(recall["scale"] == "range bin") & (recall["range_bin"] == "(5, 10]")]
    sl_sparse = cell[(cell["method"] == "sl") & (cell["variant"] == "true") & (cell["band"] == "1-5")].iloc[0]
    assert sl_sparse["n_query"] == 1.0 and sl_sparse["R@1"] == 50.0  # rank 2 in draw 0, 0 in draw 1
    sl_dense = cell[(cell["method"] == "sl") & (cell["variant"] == "detected") & (cell["band"] == "> 30")].iloc[0]
    assert sl_dense["R@1"] == 50.0  # rank 3, then 0
    cl_missed = cell[(cell["method"] == "cl") & (cell["variant"] == "detected") & (cell["band"] == "1-5")].iloc[0]
    assert cl_missed["R@1"] == 50.0  # the missed detection counts in its pole's band
    at = recall[(recall["scale"] == "distance") & (recall["distance"] == 7.5)]
    assert set(at["range_bin"]) == {"(5, 10]"}
    paired = points_grid.paired_by_points(frame, "cl", "sl", [5.0, 7.5, 10.0], [5.0, 10.0], [5, 10, 30], [1], **stats)
    row = paired[
        (paired["scale"] == "range bin")
        & (paired["range_bin"] == "(5, 10]")
        & (paired["variant"] == "true")
        & (paired["band"] == "1-5")
    ].iloc[0]
    assert row["diff_R@1"] == 50.0 and row["n_query"] == 1.0 and not row["too_few"]
    empty = paired[(paired["range_bin"] == "<= 5") & (paired["scale"] == "range bin")]
    assert (empty["n_query"] == 0).all() and empty["too_few"].all()


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("sweep.occluder_kept_shares", [0.5, 1.0], r"sweep.occluder_kept_shares must be shares in \(0, 1\)"),
        ("sweep.occluder_bearings", 5, r"sweep.occluder_bearings must be in \[0, sweep.bearings = 4\]"),
        ("sweep.occluder_gap_m", 0.0, "sweep.occluder_gap_m must be > 0"),
        ("sweep.point_edges", [10, 5], "sweep.point_edges must be strictly increasing and >= 1"),
    ],
)
def test_bad_occluder_settings_name_the_key(key, value, message):
    from spl.errors import ConfigError

    with pytest.raises(ConfigError, match=message):
        load_config("paper", overrides={key: value}).validate()
