"""02_detect: the extractor on hand-built local maps, scoring, parameters and the stage."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from spl import DATA_DIR, stages
from spl.config import DetectConfig, load_config
from spl.errors import ConfigError, InputFormatError
from spl.extractors import extractor
from spl.extractors.canopy import reject_canopied
from spl.extractors.extractor import extract_poles, fit_centre_radius, heights_above_ground
from spl.geometry.local_maps import local_maps
from spl.poles.pole_map import load_pole_map, match
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.pipeline import run_stage
from spl.stages.detect.scoring import merge_detections, score_merged
from spl.stages.detect.stage import COLUMNS

SENSOR = np.array([0.0, 0.0])
AZ_STEP = np.radians(0.122)  # the real scan's azimuth step


def visible_cylinder(centre, radius, z0, z1, sensor=SENSOR, dz=0.1, sensor_z=1.03):
    """Returns a sensor at `sensor` would get from a vertical cylinder: one point per azimuth
    step across the visible half, one ring of points every `dz` of height (or per laser)."""
    centre = np.asarray(centre, float)
    d = np.linalg.norm(centre - sensor)
    half_angle = np.arcsin(min(radius / d, 1.0))
    bearing = np.arctan2(*(centre - sensor)[::-1])
    az = np.arange(bearing - half_angle, bearing + half_angle, AZ_STEP)
    pts = []
    for a in az:
        u = np.array([np.cos(a), np.sin(a)])
        # Ray-circle intersection: nearest root of |s + t u - c| = r.
        b = u @ (sensor - centre)
        disc = b * b - (np.sum((sensor - centre) ** 2) - radius**2)
        if disc < 0:
            continue
        xy = sensor + (-b - np.sqrt(disc)) * u
        for z in np.arange(z0, z1, dz):
            pts.append([xy[0], xy[1], z])
    pts = np.array(pts).reshape(-1, 3)
    return pts


def ground(extent=35.0, step=0.25, z=0.0):
    g = np.arange(-extent, extent, step)
    xx, yy = np.meshgrid(g, g)
    keep = np.hypot(xx, yy) > 2.5
    return np.column_stack([xx[keep], yy[keep], np.full(keep.sum(), z)])


def box(centre, size, z0, z1, step=0.05):
    """A solid seen from everywhere: points on a grid filling an axis-aligned box."""
    xs = np.arange(centre[0] - size[0] / 2, centre[0] + size[0] / 2, step)
    ys = np.arange(centre[1] - size[1] / 2, centre[1] + size[1] / 2, step)
    zs = np.arange(z0, z1, step)
    return np.stack(np.meshgrid(xs, ys, zs), -1).reshape(-1, 3)


def detect_in(points, params=None):
    params = params or DetectConfig()
    sensors = np.broadcast_to(SENSOR, (len(points), 2))
    return pd.DataFrame(extract_poles(points, sensors, SENSOR, params))


def test_finds_a_pole_among_a_wall_a_pedestrian_and_a_tree():
    scene = np.vstack(
        [
            ground(),
            visible_cylinder((10.0, 0.0), 0.12, 0.0, 6.0),  # a lamp post, 10 m ahead
            box((0.0, 15.0), (12.0, 0.3), 0.0, 3.0),  # a wall
            box((-8.0, -3.0), (0.45, 0.3), 0.0, 1.75),  # a standing pedestrian
            box((5.0, -12.0), (0.3, 0.3), 0.0, 2.5),  # a tree trunk ...
            box((5.0, -12.0), (5.0, 5.0), 2.5, 5.0, step=0.25),  # ... under its crown
        ]
    )
    found = detect_in(scene)
    # The tree's trunk passes the column tests but is flagged as canopied; the stage drops it.
    assert len(found) == 2
    tree = found[found.canopied]
    assert len(tree) == 1 and np.hypot(tree.x.iloc[0] - 5.0, tree.y.iloc[0] + 12.0) < 0.2
    pole = found[~found.canopied].iloc[0]
    assert np.hypot(pole.x - 10.0, pole.y) < 0.02
    assert abs(pole.radius - 0.12) < 0.02
    assert pole.z_min == pytest.approx(0.3, abs=0.11) and pole.z_max == pytest.approx(5.9, abs=0.11)
    assert 0 < pole.score <= 1


def test_a_thin_distant_sign_post_with_sparse_rings_is_found():
    # A 4 cm post at 25 m: one or two returns per laser ring, rings ~0.58 m apart there.
    post = visible_cylinder((0.0, 25.0), 0.04, 0.35, 3.0, dz=0.58)
    found = detect_in(np.vstack([ground(), post]))
    assert len(found) == 1
    assert np.hypot(found.x[0], found.y[0] - 25.0) < 0.06
    assert found.radius[0] < 0.1


def test_poles_beyond_max_range_and_short_objects_are_not_reported():
    scene = np.vstack(
        [ground(45.0), visible_cylinder((33.0, 0.0), 0.15, 0.0, 6.0), visible_cylinder((0.0, 12.0), 0.1, 0.0, 1.5)]
    )  # a 1.5 m bollard
    assert detect_in(scene).empty


def test_empty_map_and_map_without_poles():
    assert detect_in(np.zeros((0, 3))).empty
    assert list(detect_in(np.zeros((0, 3))).columns)[:7] == ["x", "y", "z_min", "z_max", "radius", "n_points", "score"]
    assert detect_in(ground()).empty


@settings(max_examples=40, deadline=None)
@given(st.floats(0.03, 0.3), st.floats(4.0, 25.0), st.floats(-np.pi, np.pi), st.integers(0, 2**16))
def test_centre_and_radius_from_the_visible_arc(radius, distance, bearing, seed):
    """Rays at equal azimuth steps hit the near side only; the fit finds the centre behind."""
    centre = distance * np.array([np.cos(bearing), np.sin(bearing)])
    half = np.arcsin(radius / distance)
    az = bearing + np.linspace(-half, half, 40)[1:-1]
    u = np.column_stack([np.cos(az), np.sin(az)])
    b = u @ -centre
    t = -b - np.sqrt(b**2 - (distance**2 - radius**2))
    t += np.random.default_rng(seed).normal(0, 0.003, len(t))  # range noise along the ray
    xy = u * t[:, None]
    cx, cy, r = fit_centre_radius(xy, np.zeros_like(xy), np.zeros(len(xy), np.int64), 1, 0.01, 1.0)
    assert np.hypot(cx[0] - centre[0], cy[0] - centre[1]) < 0.1 * radius + 0.005
    assert abs(r[0] - radius) < 0.1 * radius + 0.005


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 60), cell=st.sampled_from([0.5, 1.0, 2.0]), seed=st.integers(0, 2**16))
def test_heights_are_above_the_lowest_return_of_the_cell_against_a_loop(n, cell, seed):
    rng = np.random.default_rng(seed)
    points = np.column_stack([rng.uniform(-4, 4, (n, 2)), rng.normal(0, 1, n)])
    origin = np.array([-5.0, -5.0])
    cells = np.floor((points[:, :2] - origin) / cell).astype(int)
    expected = [
        points[i, 2] - min(points[j, 2] for j in range(n) if tuple(cells[j]) == tuple(cells[i])) for i in range(n)
    ]
    side = int(np.ceil(10 / cell)) + 1
    assert heights_above_ground(points, origin, (side, side), cell).tolist() == expected


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**16), half_width=st.floats(0.05, 3.2))
@example(seed=0, half_width=3.2)
@example(seed=1, half_width=3.2)
def test_the_grid_cut_about_the_points_finds_what_the_whole_grid_finds(seed, half_width):
    # poles under crowns, posts beside walls, anywhere in the map (its edges too), seen whole or
    # through a sector of azimuths as 07 casts them: the cut grid must change no value
    rng = np.random.default_rng(seed)
    parts = [ground(extent=31.0, step=0.5)]
    for _ in range(8):
        centre = rng.uniform(-30.5, 30.5, 2)
        parts.append(visible_cylinder(tuple(centre), rng.uniform(0.05, 0.3), 0.0, rng.uniform(1.0, 7.0)))
        if rng.random() < 0.5:  # a crown or an arm over it, or a wall beside it
            parts.append(
                box(centre + rng.uniform(-1.5, 1.5, 2), rng.uniform(0.3, 3.0, 2), rng.uniform(2.5, 5.0), 5.5, step=0.2)
            )
    points = np.vstack(parts)
    keep = (
        np.abs(np.angle(np.exp(1j * (np.arctan2(points[:, 1], points[:, 0]) - rng.uniform(-np.pi, np.pi)))))
        <= half_width
    )
    points = points[keep]
    cut = detect_in(points)
    cut_grid = extractor.grid_cells
    try:
        extractor.grid_cells = lambda *args: cut_grid(*args, whole=True)
        whole = detect_in(points)
    finally:
        extractor.grid_cells = cut_grid
    pd.testing.assert_frame_equal(cut, whole)
    if half_width >= 3.0 and seed < 8:  # seen whole (the explicit examples): the scene has poles to find
        assert len(cut)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"detect.voxel": 0.0}, "detect.voxel must be > 0"),
        ({"detect.voxel": -0.1}, "detect.voxel must be > 0"),
        ({"detect.free_ring": 0.05}, r"detect.free_ring \(0.05\) must be at least one voxel"),
        ({"detect.band_low": 3.0}, "detect.band_low"),
        ({"detect.radius_max": 0.01}, "detect.radius_min"),
        ({"detect.max_canopy_sectors": 17}, "detect.max_canopy_sectors"),
    ],
)
def test_invalid_parameters_name_the_parameter(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_config("quick", overrides=overrides)


def test_match_is_one_to_one_and_optimal():
    det = np.array([[0.0, 0.0], [0.3, 0.0], [5.0, 5.0]])
    ref = np.array([[0.2, 0.0], [0.65, 0.0], [9.0, 9.0]])
    di, ri = match(det, ref, 0.5)
    # Greedy would pair det 1 with ref 0 (0.1 m) and leave det 0 alone; optimal pairs both.
    assert sorted(zip(di.tolist(), ri.tolist())) == [(0, 0), (1, 1)]
    assert match(det, np.zeros((0, 2)), 1.0)[0].size == 0


def test_merged_map_and_its_scores():
    det = pd.DataFrame(
        {
            "utime": [1, 2, 3, 1, 2, 1],
            "x": [0.0, 0.02, -0.02, 10.0, 10.1, 20.0],
            "y": [0.0] * 6,
            "radius": [0.1, 0.12, 0.11, 0.05, 0.05, 0.2],
            "z_min": 0.0,
            "z_max": 3.0,
            "score": 0.9,
        }
    )
    merged = merge_detections(det, 0.5, min_support=2, min_score=0.4)
    assert len(merged) == 2  # the pole at x = 20 was seen once only
    assert merged.support.tolist() == [3, 2] and merged.radius.tolist() == [0.11, 0.05]
    poles = pd.DataFrame(
        {
            "pole_id": [1, 2, 3],
            "x": [0.03, 10.5, 40.0],
            "y": [0.0, 0.7, 0.0],
            "radius": [0.1, 0.06, 0.1],
            "type": ["lamp", "sign", "lamp"],
        }
    )
    route = np.array([[0.0, 2.0], [10.0, 2.0], [20.0, 2.0]])
    scores = score_merged(det, poles, route, max_range=30.0, min_support=2, min_score=0.4)
    s = scores["summary"].set_index("match_radius")
    # Pole 3 is 20 m beyond the route's end: within max_range, so it counts, and is missed.
    assert s.loc[1.0, "n_ref"] == 3 and s.loc[1.0, "tp"] == 2
    assert s.loc[0.5, "tp"] == 1  # the sign is 0.8 m off
    assert s.loc[1.0, "precision"] == 1.0 and s.loc[1.0, "recall"] == pytest.approx(2 / 3)
    assert scores["matches"]["centre_error"].min() == pytest.approx(0.03, abs=1e-9)


def test_pole_map_files(tmp_path):
    bad = tmp_path / "map.npz"
    np.savez(bad, other=np.zeros((2, 3)))
    with pytest.raises(InputFormatError, match="no 'poleparams' array"):
        load_pole_map(bad)
    public = load_pole_map(DATA_DIR / "nclt_polemap" / "globalmap_gt_cluster.npz")
    assert len(public) == 1205 and (public["type"] == "unknown").all()


def test_stage_on_sessions_without_poles_writes_an_empty_table(tmp_path, nclt_root):
    cfg = load_config(
        "nclt", overrides={"data.root": str(nclt_root), "output_root": str(tmp_path / "runs"), "workers": 1}
    )
    run = Run.create(cfg)
    run_stage(stages.DECODE, run, progress=False, figures=False)
    result = run_stage(stages.DETECT, run, progress=False, figures=False)
    found = catalog.detections(run)
    assert list(found.columns) == COLUMNS
    assert found["utime"].dtype == np.int64
    assert result.counts["2012-05-26"]["local_maps"] >= 1
    assert run_stage(stages.DETECT, run, progress=False, figures=False).reused


def test_poles_canopied_in_most_of_their_maps_are_rejected_as_trees():
    found = pd.DataFrame(
        {
            "x": [0.0, 0.05, 0.02, 10.0, 10.03, 10.01, 20.0],
            "y": 0.0,
            "canopied": [True, True, False, False, True, False, True],
        }
    )
    kept, trees = reject_canopied(found, merge_radius=0.5, max_share=0.5)
    # Pole at 0: 2 of 3 maps canopied -> a tree; pole at 10: 1 of 3 -> kept, without that map;
    # the lone canopied detection at 20 is a tree as well.
    assert trees == 2
    assert kept["x"].tolist() == [10.0, 10.01]


def test_local_maps_split_by_travel_and_by_count():
    scans = pd.DataFrame({"x": [0.0, 0.5, 1.0, 1.6, 1.6, 1.6, 1.6, 3.5], "y": 0.0})
    maps = local_maps(scans, window_m=1.5, max_scans=3)
    assert [m.tolist() for m in maps] == [[0, 1, 2], [3, 4, 5], [6], [7]]
