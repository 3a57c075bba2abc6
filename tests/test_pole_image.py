"""04_pole_image: exact pixels for hand-placed points, invariances, bad input and the stage."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spl import stages
from spl.config import PoleImageConfig, load_config
from spl.datasets.nclt import read_scan
from spl.errors import ConfigError, InputFormatError, MissingInputError
from spl.geometry.frames import body_to_world
from spl.poles.imaging import neighbours, pole_images
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.pipeline import run_stage

DR = 3.0 / 80  # row height (m) with the defaults
CENTRE = np.array([[12.5, -7.25]])


def cyl(r, theta_deg, h, centre=CENTRE[0], ground=0.0):
    """Points at pole-centric (r, theta in degrees from +x of W, height above ground)."""
    r, t, h = np.broadcast_arrays(np.asarray(r, float), np.radians(theta_deg), np.asarray(h, float))
    return np.column_stack([centre[0] + r * np.cos(t), centre[1] + r * np.sin(t), ground + h])


def at(row, col):
    """r and theta (deg) of the centre of pixel (row, col)."""
    return (row + 0.5) * DR, col + 0.5


def image_of(points, encoding="max_height", ground=0.0, theta0=None, **params):
    batch = pole_images(points, CENTRE, [ground], theta0, PoleImageConfig(encoding=encoding, **params))
    return batch.images[0], batch


# --------------------------------------------------------------------------- exact pixels


def test_max_height_is_the_highest_point_of_the_cell_on_1_to_255():
    points = np.vstack(
        [
            cyl(*at(0, 0), 2.0),
            cyl(*at(0, 0), 4.0),  # one cell, two heights: the higher wins
            cyl(*at(10, 90), 0.0),  # on the ground -> 1
            cyl(*at(79, 359), 8.0),
            cyl(*at(40, 180), 12.0),
        ]
    )  # z_max -> 255, above saturates
    img, batch = image_of(points, ground=0.0)
    assert img[0, 0] == 1 + round(254 * 4 / 8) == 128
    assert img[10, 90] == 1 and img[79, 359] == 255 and img[40, 180] == 255
    assert np.count_nonzero(img) == 4 and batch.occupied_cells[0] == 4 and batch.points_used[0] == 5
    assert img.dtype == np.uint8 and img.shape == (80, 360)


def test_iris_sets_one_bit_per_occupied_height_slice():
    points = np.vstack(
        [
            cyl(*at(3, 45), 0.5),
            cyl(*at(3, 45), 3.5),
            cyl(*at(3, 45), 3.9),  # slices 0, 3
            cyl(*at(50, 300), 20.0),  # above z_max -> the top slice
            cyl(*at(70, 10), 7.99),
        ]
    )
    img, _ = image_of(points, "iris")
    assert img[3, 45] == 0b1001 and img[50, 300] == 0b1000_0000 and img[70, 10] == 0b1000_0000
    assert np.count_nonzero(img) == 3
    img, _ = image_of(cyl(*at(3, 45), 3.5), "iris", z_max=4.0)  # slices of 0.5 m: 3.5 m is slice 7
    assert img[3, 45] == 128


def test_count_is_the_log_point_count():
    points = np.vstack(
        [
            cyl(*at(5, 5), 1.0),
            np.repeat(cyl(*at(6, 6), 1.0), 4, axis=0),
            np.repeat(cyl(*at(7, 7), 1.0), 32, axis=0),
            np.repeat(cyl(*at(8, 8), 1.0), 100, axis=0),
        ]
    )
    img, batch = image_of(points, "count")
    assert img[5, 5] == 1 and img[6, 6] == 1 + round(254 * np.log(4) / np.log(32)) == 103
    assert img[7, 7] == 255 and img[8, 8] == 255
    assert batch.points_used[0] == 137 and batch.occupied_cells[0] == 4


def test_rows_start_at_the_pole_and_columns_count_degrees_from_the_reference():
    img, _ = image_of(np.vstack([cyl(0.001, 0.5, 1.0), cyl(2.999, 90.5, 1.0), cyl(1.52, -0.5, 1.0)]))
    assert img[0, 0] and img[79, 90] and img[40, 359]
    # theta_ref sensor: theta0 is the direction to the sensor, so a point 100 deg from +x seen with
    # theta0 = 30 deg is at 70 deg.
    img, _ = image_of(cyl(*at(20, 100), 1.0), theta0=[np.radians(30.0)])
    assert img[20, 70] and np.count_nonzero(img) == 1


def test_points_beyond_the_radius_or_below_the_ground_are_ignored():
    ground = 3.4
    points = np.vstack(
        [
            cyl(3.000001, 10.5, 1.0, ground=ground),
            cyl(3.2, 20.5, 1.0, ground=ground),  # r >= radius
            cyl(*at(5, 30), -0.3, ground=ground),
            cyl(*at(5, 31), -5.0, ground=ground),  # below the ground
            cyl(*at(5, 32), -0.2, ground=ground),  # within below_ground (0.25 m): kept at height 0
        ]
    )
    img, batch = image_of(points, ground=ground)
    assert np.count_nonzero(img) == 1 and img[5, 32] == 1 and batch.points_used[0] == 1
    img, _ = image_of(points, ground=ground, below_ground=0.0)
    assert np.count_nonzero(img) == 0


def test_a_pole_without_neighbours_gets_an_empty_image():
    far = cyl(np.full(50, 10.0), np.arange(50) * 7.0, 1.0)
    for points in (far, np.zeros((0, 3))):
        img, batch = image_of(points)
        assert img.shape == (80, 360) and not img.any()
        assert batch.points_used[0] == 0 and batch.occupied_cells[0] == 0
    none = pole_images(far, np.zeros((0, 2)), np.zeros(0))
    assert none.images.shape == (0, 80, 360) and none.points_used.shape == (0,)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nan_and_inf_are_rejected_with_a_clear_message(bad):
    points = cyl(np.full(5, 1.0), np.arange(5.0), 1.0)
    points[3, 1] = bad
    with pytest.raises(ValueError, match=r"points contains NaN or inf \(first at row 3"):
        pole_images(points, CENTRE, [0.0])
    with pytest.raises(ValueError, match="centres contains NaN or inf"):
        pole_images(points[:2], [[0.0, bad]], [0.0])
    with pytest.raises(ValueError, match="ground contains NaN or inf"):
        pole_images(points[:2], CENTRE, [bad])
    with pytest.raises(ValueError, match=r"points must have shape \(N x 3\)"):
        pole_images(points[:, :2], CENTRE, [0.0])


# --------------------------------------------------------------------------- invariances


def random_scene(seed, n=400):
    """Points around two poles 2.5 m apart (overlapping images), heights -1..10 m, ground 0."""
    rng = np.random.default_rng(seed)
    centres = np.array([[3.0, 4.0], [5.5, 4.0]])
    pts = np.column_stack([rng.uniform(0, 9, n), rng.uniform(0, 8, n), rng.uniform(-1, 10, n)])
    return pts, centres, np.array([0.0, 0.3])


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    shift=st.tuples(*[st.floats(-800, 800, allow_nan=False)] * 3),
    encoding=st.sampled_from(["max_height", "iris", "count"]),
)
def test_moving_the_scan_and_the_poles_together_changes_nothing(seed, shift, encoding):
    pts, centres, ground = random_scene(seed)
    params = PoleImageConfig(encoding=encoding)
    a = pole_images(pts, centres, ground, params=params)
    b = pole_images(pts + shift, centres + shift[:2], ground + shift[2], params=params)
    np.testing.assert_array_equal(a.images, b.images)
    np.testing.assert_array_equal(a.points_used, b.points_used)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(0, 359), encoding=st.sampled_from(["max_height", "iris", "count"]))
def test_rotating_about_the_pole_by_k_degrees_shifts_the_columns_by_k(seed, k, encoding):
    rng = np.random.default_rng(seed)
    n = 300
    # Radii and angles away from cell borders, so float rounding cannot move a point across one.
    r = (rng.integers(0, 80, n) + rng.uniform(0.1, 0.9, n)) * DR
    theta = rng.integers(0, 360, n) + rng.uniform(0.1, 0.9, n)
    points = cyl(r, theta, rng.uniform(-0.2, 9, n))
    rotated = cyl(r, theta + k, points[:, 2])
    params = PoleImageConfig(encoding=encoding)
    a = pole_images(points, CENTRE, [0.0], params=params).images[0]
    b = pole_images(rotated, CENTRE, [0.0], params=params).images[0]
    np.testing.assert_array_equal(np.roll(a, k, axis=1), b)
    assert a.any()


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(0, 40), radius=st.floats(0.01, 6.0))
def test_neighbours_match_brute_force(seed, k, radius):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-15, 15, (500, 2))
    centres = np.vstack([rng.uniform(-20, 20, (k, 2)), xy[:2]])  # two centres on points
    got = set(zip(*neighbours(xy, centres, radius)))
    d = np.hypot(xy[None, :, 0] - centres[:, None, 0], xy[None, :, 1] - centres[:, None, 1])
    assert got == set(zip(*np.nonzero(d < radius)))


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"image.radius": 0.0}, "image.radius"),
        ({"image.rows": 0}, "image.rows"),
        ({"image.encoding": "png"}, "image.encoding"),
        ({"image.theta_ref": "north"}, "image.theta_ref"),
        ({"image.ground": "sea"}, "image.ground"),
        ({"image.ground_quantile": 1.5}, "image.ground_quantile"),
        ({"image.count_max": 1}, "image.count_max"),
        ({"image.below_ground": -1.0}, "image.below_ground"),
    ],
)
def test_invalid_parameters_name_the_parameter(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_config("quick", overrides=overrides)


# --------------------------------------------------------------------------- the stage


def _decoded_run(tmp_path, nclt_root, **extra) -> tuple:
    overrides = {
        "data.source": "nclt",
        "data.root": str(nclt_root),
        "output_root": str(tmp_path / "runs"),
        "workers": 1,
        **extra,
    }
    cfg = load_config("nclt", overrides=overrides)
    run = Run.create(cfg)
    run_stage(stages.DECODE, run, progress=False, figures=False)
    return run.config, run


def _write_observations(run: Run, scans: pd.DataFrame, per_scan: int = 3, seed: int = 0) -> pd.DataFrame:
    """Observations at points of each scan's cloud (so they have neighbours), plus one far away."""
    rng = np.random.default_rng(seed)
    rows = []
    for s in scans.itertuples():
        world = body_to_world(read_scan(s.path).xyz, np.array([s.x, s.y, s.z]), np.array([s.roll, s.pitch, s.yaw]))
        # Next to (not on) a point: at r = 0 the azimuth would be rounding noise.
        picks = world[rng.choice(len(world), per_scan, replace=False), :2] + [0.031, 0.047]
        for i, (x, y) in enumerate([*picks, (s.x + 500.0, s.y)]):
            rows.append(
                {
                    "session": s.session,
                    "utime": s.utime,
                    "track_id": i,
                    "landmark_id": -1,
                    "x": x,
                    "y": y,
                    "range": float(np.hypot(x - s.x, y - s.y)),
                    "bearing": float(np.arctan2(y - s.y, x - s.x)),
                    "n_points": 5,
                    "is_spl": True,
                }
            )
    obs = pd.DataFrame(rows)
    obs.insert(0, "obs_id", np.arange(len(obs), dtype=np.int64))
    run.stage_dir(stages.TRACK)
    obs.to_parquet(run.path(stages.TRACK, "observations.parquet"), index=False)
    return obs


def _expected(
    scans: pd.DataFrame, obs: pd.DataFrame, ground: np.ndarray, params: PoleImageConfig, min_return_range: float
) -> np.ndarray:
    """Each observation imaged on its own from its scan in float64 (the reference the stage must match)."""
    out = []
    for o, g in zip(obs.itertuples(), ground):
        s = scans[(scans.session == o.session) & (scans.utime == o.utime)].iloc[0]
        body = read_scan(s.path).xyz.astype(np.float64)
        body = body[np.linalg.norm(body - [0, 0, -1.03], axis=1) >= min_return_range]
        world = body_to_world(body, s[["x", "y", "z"]].to_numpy(float), s[["roll", "pitch", "yaw"]].to_numpy(float))
        theta0 = [o.bearing + np.pi] if params.theta_ref == "sensor" else None
        out.append(pole_images(world, [[o.x, o.y]], [g], theta0, params).images[0])
    return np.stack(out)


@pytest.mark.parametrize("extra", [{}, {"image.theta_ref": "sensor", "image.encoding": "iris", "image.ground": "scan"}])
def test_stage_images_every_observation_from_its_scan(tmp_path, nclt_root, extra):
    cfg, run = _decoded_run(tmp_path, nclt_root, **{"robot.min_return_range": 1.0, "image.radius": 4.0, **extra})
    scans = catalog.scans(run)
    obs = _write_observations(run, scans)
    result = run_stage(stages.POLE_IMAGE, run, progress=False, figures=False)
    images, stats = catalog.images(run), catalog.image_stats(run)
    assert isinstance(images, np.memmap) and images.dtype == np.uint8 and images.shape == (len(obs), 80, 360)
    assert list(stats.columns) == ["obs_id", "occupied_cells", "points_used", "ground_z"]
    np.testing.assert_array_equal(stats.obs_id, obs.obs_id)
    np.testing.assert_array_equal(
        images, _expected(scans, obs, stats.ground_z.to_numpy(), cfg.image, cfg.robot.min_return_range)
    )
    np.testing.assert_array_equal(stats.occupied_cells, np.count_nonzero(images.reshape(len(obs), 80 * 360), axis=1))
    far = obs.track_id == 3
    assert (stats.points_used[~far] > 0).mean() > 0.5 and (stats.points_used[far] == 0).all()
    assert not images[far.to_numpy()].any()
    assert result.counts["2012-05-26"] == {"images": 24, "empty_images": 6, "scans": 6}
    if cfg.image.ground == "track":  # one ground level per track, under every track's lowest point
        assert (stats.groupby([obs.session, obs.track_id]).ground_z.nunique() == 1).all()
    manifest = json.loads((run.dir / "manifest.json").read_text())
    assert manifest["stages"][stages.POLE_IMAGE.name]["counts"]["2012-08-04"]["images"] == 16
    assert run_stage(stages.POLE_IMAGE, run, progress=False, figures=False).reused  # unchanged inputs: reused
    assert not run_stage(stages.POLE_IMAGE, run, force=True, progress=False, figures=False).reused


def test_stage_on_the_pool_matches_in_process_and_follows_row_order(tmp_path, nclt_root):
    cfg, run = _decoded_run(tmp_path, nclt_root)
    scans = catalog.scans(run)
    obs = _write_observations(run, scans, per_scan=2).sample(frac=1.0, random_state=1)  # rows not in scan order
    obs.to_parquet(run.path(stages.TRACK, "observations.parquet"), index=False)
    run_stage(stages.POLE_IMAGE, run, progress=False, figures=False)
    one = np.array(catalog.images(run))
    cfg2 = load_config(
        "nclt",
        overrides={"data.source": "nclt", "data.root": cfg.data.root, "output_root": cfg.output_root, "workers": 2},
    )
    run2 = Run.create(cfg2)
    run_stage(stages.POLE_IMAGE, run2, force=True, progress=False, figures=False)
    two = catalog.images(run2)
    np.testing.assert_array_equal(one, two)
    stats = catalog.image_stats(run)
    np.testing.assert_array_equal(stats.obs_id, obs.obs_id)
    expected = _expected(scans, obs, stats.ground_z.to_numpy(), cfg.image, cfg.robot.min_return_range)
    np.testing.assert_array_equal(one, expected)
    assert not list(run.stage_dir(stages.POLE_IMAGE).glob(".*tmp*"))  # temporary files renamed or removed


def test_parameters_change_the_cache_key(tmp_path, nclt_root):
    cfg, run = _decoded_run(tmp_path, nclt_root)
    _write_observations(run, catalog.scans(run))
    run_stage(stages.POLE_IMAGE, run, progress=False, figures=False)
    cfg2 = load_config(
        "nclt",
        overrides={
            "data.source": "nclt",
            "data.root": cfg.data.root,
            "output_root": cfg.output_root,
            "workers": 1,
            "image.encoding": "count",
        },
    )
    assert not run_stage(stages.POLE_IMAGE, Run.create(cfg2), progress=False, figures=False).reused


def test_empty_observations_give_an_empty_array_and_schema_correct_stats(tmp_path, nclt_root):
    cfg, run = _decoded_run(tmp_path, nclt_root)
    obs = _write_observations(run, catalog.scans(run)).iloc[:0]
    obs.to_parquet(run.path(stages.TRACK, "observations.parquet"), index=False)
    result = run_stage(stages.POLE_IMAGE, run, progress=False, figures=False)
    images, stats = catalog.images(run), catalog.image_stats(run)
    assert images.shape == (0, 80, 360) and images.dtype == np.uint8
    assert list(stats.columns) == ["obs_id", "occupied_cells", "points_used", "ground_z"] and len(stats) == 0
    assert stats.dtypes.astype(str).tolist() == ["int64", "int64", "int64", "float64"]
    assert result.counts["2012-05-26"]["images"] == 0


def test_bad_observation_tables_are_named(tmp_path, nclt_root):
    cfg, run = _decoded_run(tmp_path, nclt_root)
    with pytest.raises(MissingInputError, match="observations.parquet does not exist"):
        run_stage(stages.POLE_IMAGE, run, progress=False, figures=False)
    obs = _write_observations(run, catalog.scans(run))
    path = run.path(stages.TRACK, "observations.parquet")
    obs.loc[5, "x"] = np.nan
    obs.to_parquet(path, index=False)
    with pytest.raises(InputFormatError, match=r"row 5 \(obs_id 5\): column 'x'"):
        run_stage(stages.POLE_IMAGE, run, progress=False, figures=False)
    obs.loc[5, "x"] = 1.0
    obs.loc[7, "utime"] = 123
    obs.to_parquet(path, index=False)
    with pytest.raises(InputFormatError, match="row 7: no scan"):
        run_stage(stages.POLE_IMAGE, run, progress=False, figures=False)
    obs.drop(columns=["bearing"]).to_parquet(path, index=False)
    with pytest.raises(InputFormatError, match="missing column.*bearing"):
        run_stage(stages.POLE_IMAGE, run, progress=False, figures=False)


def test_an_unreadable_scan_leaves_its_images_empty_and_is_counted(tmp_path, nclt_root):
    cfg, run = _decoded_run(tmp_path, nclt_root, **{"image.ground": "sensor"})
    scans = catalog.scans(run)
    obs = _write_observations(run, scans)
    run_stage(stages.POLE_IMAGE, run, progress=False, figures=False)
    before = np.array(catalog.images(run))
    bad = scans.iloc[1]
    with open(bad.path, "r+b") as fh:
        fh.truncate(13)
    result = run_stage(stages.POLE_IMAGE, run, force=True, progress=False, figures=False)
    after = catalog.images(run)
    lost = ((obs.session == bad.session) & (obs.utime == bad.utime)).to_numpy()
    assert before[lost].any() and not after[lost].any()
    np.testing.assert_array_equal(before[~lost], after[~lost])
    assert result.skipped["counts"][bad.session] == {"unreadable scan file (images left empty)": 1}
