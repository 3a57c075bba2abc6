"""Polex (spl/extractors/polex.py): ray traversal, the beta occupancy, the poleness and the detector."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy import special

from spl.config import DetectConfig
from spl.errors import ConfigError
from spl.extractors import methods, polex
from spl.geometry.extent import Extent


def walk_ray(start, end, shape):
    """Explicit reference: the voxels whose interior the ray's segment inside the grid passes
    through, in order, one per interval between consecutive plane crossings (each found by a
    loop over every plane). Returns (voxels traversed other than the end voxel, the end voxel
    or None if the end lies outside)."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    d = end - start
    t0, t1 = 0.0, 1.0
    for a in range(3):
        if d[a] == 0:
            if not 0 <= start[a] < shape[a]:
                return [], None
            continue
        ta, tb = (0 - start[a]) / d[a], (shape[a] - start[a]) / d[a]
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    end_inside = all(0 <= end[a] < shape[a] for a in range(3))
    end_voxel = tuple(int(math.floor(end[a])) for a in range(3)) if end_inside else None
    if t0 > t1 or (t0 == t1 and np.any(d != 0)):
        return [], end_voxel if t0 <= t1 else None
    crossings = {t0, t1}
    for a in range(3):
        if d[a] != 0:
            for k in range(shape[a] + 1):
                t = (k - start[a]) / d[a]
                if t0 < t < t1:
                    crossings.add(t)
    ts = sorted(crossings)
    visited = []
    for lo, hi in zip(ts[:-1], ts[1:]) if len(ts) > 1 else [(t0, t1)]:
        if hi - lo < 1e-9 and len(ts) > 2:  # two planes crossed at once, apart only by rounding
            continue
        mid = start + 0.5 * (lo + hi) * d
        voxel = tuple(int(math.floor(mid[a])) for a in range(3))
        inside = all(0 <= voxel[a] < shape[a] for a in range(3))
        if inside and voxel != end_voxel and (not visited or visited[-1] != voxel):
            visited.append(voxel)
    return visited, end_voxel


def reference_counts(starts, ends, shape):
    hits, misses = np.zeros(shape, np.int64), np.zeros(shape, np.int64)
    for s, e in zip(starts, ends):
        visited, end = walk_ray(s, e, shape)
        for v in visited:
            misses[v] += 1
        if end is not None:
            hits[end] += 1
    return hits, misses


def test_hand_counted_rays_through_a_tiny_grid():
    shape = (4, 3, 2)
    starts = np.array([[0.5, 0.5, 0.5], [0.5, 0.5, 0.5], [3.5, 2.5, 1.5], [-1.5, 1.5, 0.5]])
    ends = np.array([[3.5, 0.5, 0.5], [2.7, 2.2, 0.5], [3.5, 2.5, 1.2], [9.0, 1.5, 0.5]])
    hits, misses = polex.trace_rays(starts, ends, shape)
    expected_hits = np.zeros(shape, np.int64)
    expected_misses = np.zeros(shape, np.int64)
    # along x: (0,0,0) (1,0,0) (2,0,0) missed, (3,0,0) hit
    expected_misses[0:3, 0, 0] += 1
    expected_hits[3, 0, 0] += 1
    # diagonal in z = 0: x crosses 1 at y = 0.886, 2 at y = 1.659; y crosses 1 at x = 1.147,
    # 2 at x = 2.447: (0,0) (1,0) (1,1) (2,1) missed, (2,2) hit
    for v in [(0, 0, 0), (1, 0, 0), (1, 1, 0), (2, 1, 0)]:
        expected_misses[v] += 1
    expected_hits[2, 2, 0] += 1
    # inside one voxel: a hit, no miss
    expected_hits[3, 2, 1] += 1
    # entering from outside and leaving: every voxel of row (y=1, z=0) missed, no hit
    expected_misses[:, 1, 0] += 1
    np.testing.assert_array_equal(hits, expected_hits)
    np.testing.assert_array_equal(misses, expected_misses)


# Exact halves and integers often: rays from and to faces, edges and corners of voxels.
coords = st.one_of(
    st.integers(-3, 9).map(float),
    st.integers(-6, 18).map(lambda k: k / 2),
    # micrometre steps: a segment of 1e-264 has no midpoint in floating point to test against
    st.floats(-3.0, 9.0, allow_nan=False, allow_infinity=False).map(lambda v: round(v, 6)),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(coords, coords, coords, coords, coords, coords), min_size=1, max_size=12))
@example([(0.0, 0.0, -0.4, 0.0, 6.0, 8.0)])  # y = 1 and z = 1 at once, apart by one rounding
def test_traversal_equals_an_explicit_walk(rays):
    shape = (6, 5, 4)
    arr = np.array(rays)
    starts, ends = arr[:, :3], arr[:, 3:]
    hits, misses = polex.trace_rays(starts, ends, shape)
    ref_hits, ref_misses = reference_counts(starts, ends, shape)
    np.testing.assert_array_equal(hits, ref_hits)
    np.testing.assert_array_equal(misses, ref_misses)


def test_rays_from_a_voxel_corner_walk_only_the_voxels_they_pass_through():
    """The map's centre (the robot) lies on a voxel corner: 15 m / 0.2 m = 75 exactly."""
    rng = np.random.default_rng(0)
    ends = np.column_stack([rng.uniform(60, 90, 400), rng.uniform(60, 90, 400), rng.uniform(0, 12, 400)])
    starts = np.broadcast_to([75.0, 75.0, 7.0], ends.shape)
    hits, misses = polex.trace_rays(starts, ends, (150, 150, 25))
    ref_hits, ref_misses = reference_counts(starts, ends, (150, 150, 25))
    np.testing.assert_array_equal(hits, ref_hits)
    np.testing.assert_array_equal(misses, ref_misses)


def test_beta_prior_is_the_method_of_moments_and_unobserved_voxels_take_the_prior():
    hits = np.array([3, 0, 1, 5, 0])
    misses = np.array([1, 4, 1, 0, 0])  # the last voxel is never observed
    r = np.array([0.75, 0.0, 0.5, 1.0])
    mean, var = r.mean(), r.var()
    alpha, beta = polex.beta_prior(hits, misses)
    assert alpha == pytest.approx(mean * (mean * (1 - mean) / var - 1))
    assert beta == pytest.approx((1 - mean) * (mean * (1 - mean) / var - 1))
    assert alpha / (alpha + beta) == pytest.approx(mean)
    occ = polex.occupancy(hits, misses, 0.05)
    assert occ[4] == pytest.approx(1 - special.betainc(alpha, beta, 0.05))
    assert occ[3] > occ[2] > occ[1]  # more hits, fewer misses: more surely occupied
    assert polex.beta_prior(np.zeros(3), np.zeros(3)) == (1.0, 1.0)  # nothing seen: uniform
    np.testing.assert_array_equal(polex.occupancy(np.zeros(3), np.zeros(3), 0.05), 0.0)  # ... and empty


VOXEL = 0.2
DETECT_ARGS = dict(voxel=VOXEL, max_width=7, free_length=0.5, min_score=0.6, min_height=1.0, shift_sigma=0.2)


def empty_map():
    """An observed, free 12 x 12 x 5 m map with occupied ground (layer 0)."""
    occ = np.zeros((60, 60, 25))
    occ[:, :, 0] = 1.0
    return occ


def test_a_free_standing_pole_is_found_at_its_place_with_polex_width():
    occ = empty_map()
    occ[30:32, 20:22, 1:20] = 1.0  # a 0.4 m square pole, 3.8 m tall, centre at (6.2, 4.2) m
    poles = polex.detect(occ, **DETECT_ARGS)
    assert len(poles) == 1
    x, y, z_start, z_end, width, score = poles[0]
    assert (x, y) == pytest.approx((6.2, 4.2), abs=1e-9)
    assert z_start == pytest.approx(VOXEL * 1.0, abs=0.11) and z_end == pytest.approx(VOXEL * 20, abs=0.11)
    # Per width a (voxels): the best window holding the pole's cell; a = 1 has pole cells in its
    # ring (0), a >= 2 a clean ring around a core of 4 / a^2 occupied cells (a = 2: 1).
    raw = np.array([0.0] + [4 / a**2 for a in range(2, 8)])
    per_width = raw / 2 + 0.5
    widths = np.arange(1, 8)
    assert width == pytest.approx(VOXEL * (per_width * widths).sum() / per_width.sum())
    assert score == pytest.approx((per_width**2).sum() / per_width.sum())
    assert widths[np.argmax(per_width)] * VOXEL == pytest.approx(0.4)  # the best width is the pole's


def test_a_wall_a_wide_box_and_a_short_post_are_not_poles():
    occ = empty_map()
    occ[10, 5:50, 1:20] = 1.0  # a wall
    occ[40:50, 40:45, 1:9] = 1.0  # a 2 x 1 m box, 1.6 m high (wider than 7 voxels)
    occ[25, 40, 1:4] = 1.0  # a 0.6 m post: below polex_min_height
    assert len(polex.detect(occ, **DETECT_ARGS)) == 0


def test_a_pole_closer_than_the_free_length_to_a_wall_is_not_found():
    occ = empty_map()
    occ[30, 5:50, 1:20] = 1.0  # a wall
    occ[32, 28, 1:20] = 1.0  # a pole one free voxel from it (0.2 m < 0.4 m ring)
    assert len(polex.detect(occ, **DETECT_ARGS)) == 0
    occ[32, 28, :] = 0.0
    occ[34, 28, 1:20] = 1.0  # three free voxels: its ring is clear
    assert len(polex.detect(occ, **DETECT_ARGS)) == 1


def test_suppression_keeps_the_stronger_of_two_close_poles():
    poles = np.array([[5.0, 5.0, 0, 3, 0.2, 0.9], [5.5, 5.0, 0, 3, 0.2, 0.8], [9.0, 5.0, 0, 3, 0.2, 0.7]])
    kept = polex._suppress(poles, 0.5)  # 0.5 m apart less 0.2 m of widths = 0.3 m < 0.5 m
    np.testing.assert_array_equal(kept[:, 0], [5.0, 9.0])


def scene_points(rng, pole_xy, sensor):
    """Returns of flat ground, one round pole (radius 0.1 m, 4 m) and a wall, seen from `sensor`."""
    ground = np.column_stack([rng.uniform(-14, 14, (20000, 2)) + sensor[:2], np.zeros(20000)])
    angle, z = rng.uniform(0, 2 * np.pi, 3000), rng.uniform(0.0, 4.0, 3000)
    pole = np.column_stack([pole_xy[0] + 0.1 * np.cos(angle), pole_xy[1] + 0.1 * np.sin(angle), z])
    facing = ((pole[:, :2] - pole_xy) * (sensor[:2] - pole_xy)).sum(axis=1) > 0
    wall = np.column_stack(
        [np.full(4000, sensor[0] - 7.0), rng.uniform(-10, 10, 4000) + sensor[1], rng.uniform(0, 3.5, 4000)]
    )
    return np.concatenate([ground, pole[facing], wall])


def test_extract_poles_in_a_turned_map_reports_world_coordinates():
    rng = np.random.default_rng(3)
    sensor = np.array([100.0, -40.0, 1.9])
    pole_xy = np.array([104.0, -37.0])
    points = scene_points(rng, pole_xy, sensor)
    origins = np.broadcast_to(sensor, points.shape)
    for heading in (0.0, 0.7, -2.5):
        found = polex.extract_poles(points, origins, sensor[:2], 0.0, heading, 30.0, DetectConfig())
        assert len(found["x"]) == 1, heading
        assert np.hypot(found["x"][0] - pole_xy[0], found["y"][0] - pole_xy[1]) < 0.15
        assert found["z_min"][0] < 0.5 and found["z_max"][0] > 3.5
        assert found["n_points"][0] > 100 and not found["canopied"][0]


def test_the_square_extent_turns_with_the_heading_and_bounds_every_method():
    square = Extent("square", 30.0)
    assert square.reach == pytest.approx(15 * math.sqrt(2)) and square.inscribed == 15.0
    assert square.contains(14.0, 14.0, 0.0) and not square.contains(0.0, 16.0, 0.0)
    assert square.contains(0.0, 20.0, math.pi / 4) is not None
    assert not square.contains(14.0, 14.0, math.pi / 4)  # the corner turned onto the axis: 19.8 m
    disc = Extent("disc", 30.0)
    assert disc.contains(29.0, 5.0) and not disc.contains(29.0, 8.0)
    rng = np.random.default_rng(5)
    sensor = np.array([0.0, 0.0, 1.9])
    points = scene_points(rng, np.array([12.0, 0.0]), sensor)
    origins = np.broadcast_to(sensor, points.shape)
    for method in ("spl", "polex"):
        inside = DetectConfig(method=method, extent="square", square_m=30.0)
        outside = DetectConfig(method=method, extent="square", square_m=20.0)  # 12 m > 10 m half side
        assert len(methods.extract(points, origins, sensor[:2], 0.0, 0.0, inside)["x"]) == 1, method
        assert len(methods.extract(points, origins, sensor[:2], 0.0, 0.0, outside)["x"]) == 0, method


@settings(max_examples=100, deadline=None)
@given(
    st.floats(-20, 20, allow_nan=False),
    st.floats(-20, 20, allow_nan=False),
    st.floats(-math.pi, math.pi),
    st.floats(1, 40),
)
def test_the_square_contains_what_its_own_frame_does(dx, dy, heading, side):
    forward = math.cos(heading) * dx + math.sin(heading) * dy
    left = -math.sin(heading) * dx + math.cos(heading) * dy
    inside = bool(Extent("square", side).contains(dx, dy, heading))
    margin = 1e-9
    if max(abs(forward), abs(left)) < side / 2 - margin:
        assert inside
    elif max(abs(forward), abs(left)) > side / 2 + margin:
        assert not inside
    if inside:
        assert math.hypot(dx, dy) <= Extent("square", side).reach + margin


@pytest.mark.parametrize(
    "field, value",
    [("method", "pointnet"), ("extent", "circle"), ("polex_voxel", 0.0), ("polex_max_width", 0), ("square_m", -1.0)],
)
def test_bad_detect_settings_are_named(field, value):
    with pytest.raises(ConfigError, match=f"detect.{field}"):
        DetectConfig(**{field: value}).check()


def test_the_stage_detects_with_polex_in_the_square_and_03_observes_only_inside_it(small_twin, tmp_path):
    from spl import stages
    from spl.config import load_config
    from spl.geometry import frames
    from spl.runs import catalog
    from spl.runs.artifacts import Run
    from spl.runs.pipeline import run_stage

    overrides = {
        "data.root": str(small_twin),
        "output_root": str(tmp_path / "runs"),
        "workers": 1,
        "decode.max_scans": 30,
        "detect.method": "polex",
        "detect.extent": "square",
        "detect.square_m": 30.0,
    }
    run = Run.create(load_config("quick", overrides=overrides))
    for stage in (stages.DECODE, stages.DETECT, stages.TRACK):
        run_stage(stage, run, progress=False, figures=False)
    detections, scans = catalog.detections(run), catalog.scans(run)
    assert len(detections) > 0
    ref = scans.set_index(["session", "utime"]).loc[list(zip(detections["session"], detections["utime"]))]
    sensor = frames.sensor_positions(ref[["x", "y", "z"]].to_numpy(), ref[["roll", "pitch", "yaw"]].to_numpy())
    square = Extent("square", 30.0)
    dx, dy = detections["x"].to_numpy() - sensor[:, 0], detections["y"].to_numpy() - sensor[:, 1]
    assert square.contains(dx, dy, ref["yaw"].to_numpy()).all()
    assert (detections["range"] <= square.reach + 1e-9).all() and (detections["range"] > square.inscribed).any()
    observations = catalog.observations(run)
    assert len(observations) > 0
    seen_from = scans.set_index(["session", "utime"]).loc[list(zip(observations["session"], observations["utime"]))]
    offset_x = observations["range"] * np.cos(observations["bearing"])
    offset_y = observations["range"] * np.sin(observations["bearing"])
    assert square.contains(offset_x, offset_y, seen_from["yaw"].to_numpy()).all()
