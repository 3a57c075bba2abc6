"""07_range_sweep: virtual sensors, one sensor model for sessions and sweep, the sweep's statistics."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spl.config import SweepConfig, load_config
from spl.config.twin import TwinConfig, twin_profile
from spl.datasets.nclt import decode_scan, encode_scan
from spl.geometry import frames
from spl.retrieval.paired import resample_weights
from spl.stages.sweep import summary
from spl.stages.sweep.positions import Probe, Surroundings, free_ground, pick_bearings, place_sensors
from spl.stages.sweep.render import SweepTarget, cast, observe, sector_rays
from spl.twin.meshes import CLASS_ID, MATERIAL_ID, MeshSoup
from spl.twin.sensor_model import Caster, RayPattern

NOISELESS = dict(
    range_noise_m=0.0, dropout_prob=0.0, signal_threshold=0.0, intensity_noise=0.0, foliage_transmission=0.0
)


# --------------------------------------------------------------------------- a quick twin world


@pytest.fixture(scope="module")
def quick_world():
    from scipy.spatial import cKDTree

    from spl.twin.writer import world_and_routes

    cfg = load_config("quick")
    world, routes = world_and_routes(cfg.twin, cfg.data.sessions, cfg.seed)
    caster = Caster(world.scene(1), cfg.twin)
    poles = world.poles[world.poles["in_2012-08-04"].astype(bool)]
    trees = world.objects[world.objects["class"] == "tree"]
    uprights = cKDTree(np.vstack([poles[["x", "y"]].to_numpy(), trees[["x", "y"]].to_numpy()]))
    env = Surroundings(
        Probe(caster),
        world.terrain,
        CLASS_ID["ground"],
        uprights,
        routes[1].xyz_w[:, :2],
        routes[1].rpy_w[:, 2],
        (CLASS_ID["tree_crown"], CLASS_ID["pole_attachment"]),
    )
    return cfg, world, routes, caster, env


def _near_route_poles(world, routes, n: int) -> pd.DataFrame:
    poles = world.poles[world.poles["in_2012-08-04"].astype(bool) & (world.poles["dist_2012-08-04"] < 12)]
    return poles.sort_values("pole_id").head(n).assign(landmark_id=lambda f: np.arange(len(f)))


@pytest.fixture(scope="module")
def quick_poles(quick_world):
    from scipy.spatial import cKDTree

    cfg, world, routes, _, _ = quick_world
    poles = world.poles.copy()
    poles["dist_2012-08-04"] = cKDTree(routes[1].xyz_w[:, :2]).query(poles[["x", "y"]].to_numpy())[0]
    return _near_route_poles(dataclasses.replace(world, poles=poles), routes, 4)


def test_virtual_sensors_stand_at_the_distance_on_free_ground(quick_world, quick_poles):
    cfg, world, _, _, env = quick_world
    sweep = SweepConfig(distances_m=[3.0, 10.0, 20.0], bearings=3)
    positions, _ = place_sensors(env, quick_poles, sweep, seed=0)
    assert len(positions) >= 0.8 * len(quick_poles) * 3 * 3
    pole = quick_poles.set_index("landmark_id").loc[positions["landmark_id"]]
    xyz = positions[["x", "y", "z"]].to_numpy()
    rpy = np.column_stack([np.zeros((len(xyz), 2)), positions["yaw"]])
    apex = frames.sensor_positions(xyz, rpy)
    distance = np.hypot(apex[:, 0] - pole["x"].to_numpy(), apex[:, 1] - pole["y"].to_numpy())
    np.testing.assert_allclose(distance, positions["distance"], atol=0.01)
    np.testing.assert_allclose(positions["z"], world.terrain.height(xyz[:, :2]), atol=1e-9)  # on the terrain
    np.testing.assert_allclose(apex[:, 2] - positions["z"], 1.030, atol=1e-9)  # mounting height, level
    assert free_ground(env, xyz[:, :2], sweep.clearance_m).all()
    # Independently of the rays: outside every building's footprint grown by the clearance.
    buildings = world.objects[world.objects["class"] == "building"]
    for b in buildings.itertuples():
        c, s = np.cos(-b.yaw), np.sin(-b.yaw)
        local = (xyz[:, :2] - [b.x, b.y]) @ np.array([[c, s], [-s, c]])
        inside = (np.abs(local[:, 0]) < b.length / 2 + sweep.clearance_m) & (
            np.abs(local[:, 1]) < b.width / 2 + sweep.clearance_m
        )
        assert not inside.any(), f"a virtual sensor stands in building {b.object_id}"
    # The pole is never behind the robot (its rear blind sector).
    towards = np.arctan2(pole["y"].to_numpy() - xyz[:, 1], pole["x"].to_numpy() - xyz[:, 0])
    assert (np.cos(towards - positions["yaw"].to_numpy()) >= 0).all()


def test_free_ground_refuses_a_building_and_a_pole(quick_world):
    _, world, _, _, env = quick_world
    building = world.objects[world.objects["class"] == "building"].iloc[0]
    pole = world.poles[world.poles["in_2012-08-04"].astype(bool)].iloc[0]
    xy = np.array([[building.x, building.y], [pole.x + 0.3, pole.y]])
    assert not free_ground(env, xy, 1.0).any()


def _open_field(distance_max: float = 40.0) -> dict[str, np.ndarray]:
    """Flat ground and one 6 m pole (object id 1, radius 0.1 m) at the origin."""
    soup = MeshSoup()
    g = np.linspace(-distance_max - 5, distance_max + 5, 91)
    xy = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    n = len(g)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a, b, c, d = (i * n + j).ravel(), ((i + 1) * n + j).ravel(), ((i + 1) * n + j + 1).ravel(), (i * n + j + 1).ravel()
    faces = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    soup.grid(np.column_stack([xy, np.zeros(len(xy))]), faces, 0, CLASS_ID["ground"], MATERIAL_ID["concrete"])
    soup.cylinders([[0.0, 0.0, 0.0]], 0.1, 6.0, 1, CLASS_ID["pole"], MATERIAL_ID["painted_metal"])
    return soup.arrays()


DISTANCES = [3.0, 5.0, 7.5, 10.0, 15.0, 20.0, 25.0, 30.0]


def _pole_points(caster: Caster, distance: float, seed: int) -> int:
    pose = np.array([-distance, 0.0, 0.0, 0.0, 0.0, 0.0])  # facing the pole along +x
    _, _, result = cast(caster, pose, np.zeros(2), 4.0, np.random.default_rng(seed))
    return int((result["object_id"] == 1).sum())


def test_points_on_an_open_field_pole_fall_monotonically_with_distance():
    caster = Caster(_open_field(), dataclasses.replace(twin_profile("quick"), **NOISELESS))
    counts = [_pole_points(caster, d, 0) for d in DISTANCES]
    assert all(a > b for a, b in zip(counts, counts[1:])), counts
    noisy = Caster(_open_field(), twin_profile("quick"))
    assert _pole_points(noisy, 3.0, 1) > 10 * _pole_points(noisy, 30.0, 1)


def test_a_sweep_scan_at_a_session_pose_is_that_session_scan(quick_world):
    """One sensor model: the sweep's scan at a twin-session scan's pose (noise and dropout off on
    both) has the points `spl synth` writes for that scan, and its cut to the pole's neighbourhood
    is exactly those rays' returns."""
    cfg, world, routes, _, _ = quick_world
    twin = dataclasses.replace(cfg.twin, **NOISELESS)
    caster = Caster(world.scene(1), twin)
    i = int(routes[1].written[len(routes[1].written) // 2])
    xyz, rpy = routes[1].xyz_w[i], routes[1].rpy_w[i]
    session = caster.scan(np.asarray(xyz), np.asarray(rpy), np.random.default_rng(0))  # as spl synth casts
    written = decode_scan(encode_scan(session["xyz"], session["intensity"], session["laser"])).xyz
    pose = np.concatenate([xyz, rpy])
    whole, _, _ = cast(caster, pose, xyz[:2] + [1.0, 0.0], 1e9, np.random.default_rng(5))
    np.testing.assert_array_equal(whole, written)
    pole = xyz[:2] + [15.0, 4.0]
    cut, n_rays, result = cast(caster, pose, pole, 4.0, np.random.default_rng(7))
    assert 0 < n_rays < len(session["laser"]) // 3
    same = np.isin(session["ray"], result["ray"])
    np.testing.assert_array_equal(cut, written[same])


def test_observing_the_cut_scan_equals_observing_the_whole_scan(quick_world, quick_poles):
    """The rays left out cannot change the cut, the images or the detection of the pole."""
    cfg, world, _, _, env = quick_world
    caster = Caster(world.scene(1), dataclasses.replace(cfg.twin, **NOISELESS))
    positions, _ = place_sensors(env, quick_poles, SweepConfig(distances_m=[8.0, 15.0], bearings=2), seed=0)
    checked = 0
    for p in positions.itertuples():
        pole = quick_poles.set_index("landmark_id").loc[p.landmark_id]
        target = SweepTarget(
            p.landmark_id, pole.x, pole.y, pole.radius + 0.1, pole.z_base, pole.z_base + 4, pole.z_base
        )
        pose = np.array([p.x, p.y, p.z, 0, 0, p.yaw])
        part, _, _ = cast(caster, pose, np.array([pole.x, pole.y]), cfg.sweep.neighbourhood_m, np.random.default_rng(0))
        whole, _, _ = cast(caster, pose, np.array([pole.x, pole.y]), 1e9, np.random.default_rng(0))
        a, b = observe(part, pose, target, cfg), observe(whole, pose, target, cfg)
        assert a.detected == b.detected
        np.testing.assert_array_equal(a.n_points, b.n_points)
        np.testing.assert_array_equal(a.images, b.images)
        np.testing.assert_allclose(a.centres, b.centres, atol=1e-9)
        checked += a.detected
    assert checked >= 2  # some poles were detected, so the detector's path was compared too


@settings(max_examples=60, deadline=None)
@given(st.floats(0.5, 45.0), st.floats(1.0, 6.0), st.floats(-np.pi, np.pi))
def test_rays_left_out_cannot_pass_near_the_pole(distance, neighbourhood, pole_azimuth):
    azimuth = np.angle(np.exp(1j * np.radians(np.arange(0, 360, 0.12))))
    kept = np.zeros(len(azimuth), bool)
    kept[sector_rays(azimuth, pole_azimuth, distance, neighbourhood, np.radians(0.12))] = True
    offset = np.abs(np.angle(np.exp(1j * (azimuth - pole_azimuth))))
    closest = np.where(offset < np.pi / 2, distance * np.sin(offset), distance)  # of the ray's horizontal line
    assert (closest[~kept] > neighbourhood).all()


@settings(max_examples=60, deadline=None)
@given(st.floats(3.5, 45.0), st.floats(-np.pi, np.pi), st.booleans())
def test_the_sector_is_the_rays_the_complex_wrap_keeps(distance, pole_azimuth, on_a_ray):
    # the sector found by a real remainder is the one the complex wrap over every ray gave
    azimuth = np.angle(np.exp(1j * np.radians(np.arange(0, 360, 0.12))))
    if on_a_ray:  # the pole exactly on a ray's azimuth or at the sector's edge: the ties
        pole_azimuth = float(azimuth[int((pole_azimuth + np.pi) / (2 * np.pi) * (len(azimuth) - 1))])
    half = np.arcsin(3.0 / distance) + np.radians(0.12)
    expected = np.flatnonzero(np.abs(np.angle(np.exp(1j * (azimuth - pole_azimuth)))) <= half)
    np.testing.assert_array_equal(sector_rays(azimuth, pole_azimuth, distance, 3.0, np.radians(0.12)), expected)


# --------------------------------------------------------------------------- choosing bearings


def test_pick_bearings_takes_the_least_occluded_free_candidate_per_sector():
    free = np.array([True, True, False, True, True, True, True, False])
    share = np.array([0.5, 0.0, 0.0, 0.25, 0.0, 0.0, 0.5, 0.0])
    key = np.arange(8) / 10
    # sectors of 4 bearings over 8 candidates: {0,1}, {2,3}, {4,5}, {6,7}
    np.testing.assert_array_equal(pick_bearings(free, share, key, 4), [1, 3, 4, 6])
    # a sector without a free candidate lends its place to the best remaining one
    free2 = free.copy()
    free2[[6, 7]] = False
    np.testing.assert_array_equal(pick_bearings(free2, share, key, 4), [1, 3, 4, 5])
    assert len(pick_bearings(np.zeros(8, bool), share, key, 4)) == 0


# --------------------------------------------------------------------------- statistics


def test_crossing_interpolates_and_censors():
    d = np.array([3.0, 10.0, 20.0, 30.0])
    curves = np.array(
        [
            [0.40, 0.30, 0.10, 0.05],  # half of 0.40 = 0.20: between 10 m (0.30) and 20 m (0.10): 15 m
            [0.40, 0.35, 0.30, 0.25],  # never below 0.20: censored
            [0.00, 0.10, 0.20, 0.00],  # no recall at the nearest distance: undefined
            [0.10, 0.40, 0.10, 0.00],  # from the peak (0.40 at 10 m): below 0.20 between 10 and 20 m
        ]
    )
    out = summary.crossing(curves, d, 0.5)
    np.testing.assert_allclose(out[0], 15.0)
    assert np.isinf(out[1]) and np.isnan(out[2])
    np.testing.assert_allclose(summary.crossing(curves[3:], d, 0.5, "peak"), [10 + 10 * (0.4 - 0.2) / 0.3])


def test_censored_interval_keeps_infinite_resamples():
    # the outer order statistics at (n - 1) * alpha and (n - 1) * (1 - alpha): 10 and inf of four
    low, high = summary.censored_interval(np.array([12.0, 10.0, np.inf, np.inf, np.nan]), 0.5)
    assert low == 10.0 and np.isinf(high)
    assert summary.censored_interval(np.arange(101.0), 0.9) == (5.0, 95.0)


def test_joint_bootstrap_matches_an_explicit_loop():
    rng = np.random.default_rng(3)
    hits = rng.random((2, 3, 5, 4))
    hits[0, 1, 2, 3] = np.nan
    curves = summary.bootstrap_curves(hits, 20, np.random.default_rng(9))
    gen = np.random.default_rng(9)
    w_s, w_d, w_l = (resample_weights(n, 20, gen) for n in hits.shape[:3])
    for b in range(20):
        idx = [np.repeat(np.arange(n), w[b].astype(int)) for n, w in zip(hits.shape[:3], (w_s, w_d, w_l))]
        cube = hits[np.ix_(*idx, np.arange(4))]
        np.testing.assert_allclose(curves[b], np.nanmean(cube, axis=(0, 1, 2)))


def test_recall_by_distance_counts_and_means():
    rows = []
    for seed in (0, 1):
        for lm in range(4):
            for b in range(2):
                for distance, rank in ((3.0, 0), (30.0, lm % 2 + b)):  # at 30 m: hits for (lm even, b 0)
                    rows.append(("cl", "true", 0, seed, lm, distance, b, rank))
    ranks = pd.DataFrame(
        rows, columns=["method", "variant", "train_seed", "seed", "landmark_id", "distance", "bearing_index", "rank"]
    )
    table = summary.recall_by_distance(ranks, [3.0, 30.0], [1], n_resamples=50, level=0.95, seed=0, min_queries=5)
    assert table["n_query"].tolist() == [8.0, 8.0] and table["n_landmarks"].tolist() == [4, 4]
    np.testing.assert_allclose(table["R@1"], [100.0, 25.0])
    assert (table["R@1_ci_low"] <= table["R@1"]).all() and (table["R@1"] <= table["R@1_ci_high"]).all()
    effective = summary.effective_ranges(ranks, [3.0, 30.0], 0.5, n_resamples=50, level=0.95, seed=0)
    np.testing.assert_allclose(effective["effective_m"], [3 + 27 * (1 - 0.5) / (1 - 0.25)])


# --------------------------------------------------------------------------- configuration and real data


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("sweep.distances_m", [10.0, 5.0], "sweep.distances_m must be strictly increasing"),
        ("sweep.bearings", 0, "sweep.bearings must be >= 1"),
        ("sweep.candidate_bearings", 2, "sweep.candidate_bearings (2) must be >= sweep.bearings (4)"),
        ("sweep.effective_share", 1.5, "sweep.effective_share must be in (0, 1)"),
    ],
)
def test_bad_sweep_settings_name_the_key(key, value, message):
    from spl.errors import ConfigError

    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_config("paper", overrides={key: value}).validate()


def test_on_real_data_the_sweep_writes_empty_tables_and_says_why(tmp_path):
    from spl import stages
    from spl.runs.artifacts import Run
    from spl.runs.pipeline import StageContext, StageWarning
    from spl.stages.sweep import stage as sweep_stage

    cfg = load_config("nclt", overrides={"output_root": str(tmp_path / "runs"), "data.root": str(tmp_path)})
    ctx = StageContext(stages.RANGE_SWEEP, Run.create(cfg), progress=False)
    with pytest.warns(StageWarning, match="needs the twin's world"):
        out = sweep_stage.compute(ctx)
    assert out.warnings and not out.counts
    for name in stages.RANGE_SWEEP.writes:
        assert ctx.output(name).exists(), name
    assert pd.read_parquet(ctx.output("observations.parquet")).empty


def test_a_position_whose_scan_returns_nothing_is_a_miss_not_a_crash(quick_world):
    cfg, *_ = quick_world
    target = SweepTarget(0, 5.0, 0.0, 0.2, 0.0, 4.0, 0.0)
    seen = observe(np.zeros((0, 3), np.float32), np.zeros(6), target, cfg)
    assert not seen.detected and (seen.n_points == 0).all() and not seen.images.any()
    short = Caster(_open_field(), dataclasses.replace(cfg.twin, max_range_m=2.5))  # nothing within 2.5 m
    body, n_rays, _ = cast(short, np.array([-20.0, 0, 0, 0, 0, 0]), np.zeros(2), 4.0, np.random.default_rng(0))
    assert body.shape == (0, 3) and n_rays > 0


@settings(max_examples=80, deadline=None)
@given(
    st.floats(3.5, 45.0), st.floats(0.5, 6.0), st.floats(-np.pi, np.pi), st.sampled_from(["any", "ray", "pi", "-pi"])
)
def test_the_sorted_search_finds_the_sector_that_every_ray_gives(distance, neighbourhood, pole_azimuth, where):
    # a pattern's azimuths: columns of 32 lasers, each laser's atan2 a little off in the last bits
    pattern = RayPattern.build(TwinConfig())
    azimuth = pattern.azimuth
    if where == "ray":  # the pole exactly on a ray's azimuth: the ties at the sector's edges
        pole_azimuth = float(azimuth[int((pole_azimuth + np.pi) / (2 * np.pi) * (len(azimuth) - 1))])
    elif where != "any":  # the sector across the wrap
        pole_azimuth = float(where.replace("pi", "1")) * np.pi
    step = pattern.azimuth_step
    every = sector_rays(azimuth, pole_azimuth, distance, neighbourhood, step)
    searched = sector_rays(azimuth, pole_azimuth, distance, neighbourhood, step, pattern.by_azimuth)
    assert len(every) and len(every) < len(azimuth) or distance <= neighbourhood
    np.testing.assert_array_equal(searched, every)
