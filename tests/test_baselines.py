"""Hand-made baselines (spl/descriptors/): ringkey against Scan Context's reference loop and the
points it bins, its shift search; fourier's invariance to a column roll; fpfh against Open3D's
own call and the Pole-Image's cut; their wiring into 06."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.fft
from hypothesis import given, settings
from hypothesis import strategies as st

from spl.config import PoleImageConfig, load_config
from spl.config.sections import BASELINES
from spl.descriptors import fourier, fpfh, registry, ringkey
from spl.errors import ConfigError
from spl.poles.imaging import pole_images
from spl.retrieval import protocol


def _scan_context_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Scan Context's reference distance (Kim & Kim's Python code), an explicit loop: every shift,
    the mean column cosine over the columns non-empty in both, 1 - the best."""
    best = -np.inf
    for shift in range(a.shape[1]):
        rolled = np.roll(b, -shift, axis=1)  # column j of `rolled` is column j + shift of b
        total, engaged = 0.0, 0
        for j in range(a.shape[1]):
            x, y = a[:, j].astype(np.float64), rolled[:, j].astype(np.float64)
            if not x.any() or not y.any():
                continue
            total += x @ y / (np.linalg.norm(x) * np.linalg.norm(y))
            engaged += 1
        best = max(best, total / engaged if engaged else 0.0)
    return 1.0 - best


def _sparse_images(rng, n: int, density: float = 0.01) -> np.ndarray:
    values = rng.integers(1, 256, (n, 80, 360))
    return ((rng.random((n, 80, 360)) < density) * values).astype(np.uint8)


def test_ringkey_equals_scan_contexts_reference_loop():
    rng = np.random.default_rng(1)
    grids = ringkey.describe(_sparse_images(rng, 9, density=0.004))  # sparse: empty columns on both sides
    grids[0] = 0  # an empty descriptor: no shared column at any shift
    sim = ringkey.similarity(grids[:4], grids[4:])
    expected = np.array([[1 - _scan_context_distance(q, d) for d in grids[4:]] for q in grids[:4]])
    np.testing.assert_allclose(sim, expected, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(k=st.integers(0, ringkey.SECTORS - 1), seed=st.integers(0, 10_000))
def test_ringkey_of_a_rotated_observation_matches_at_distance_0_with_shift_k(k, seed):
    """Points about a pole turned by k sectors about its axis: distance 0 at shift k."""
    rng = np.random.default_rng(seed)
    params = PoleImageConfig()
    # Points at the centres of the image's cells, so a turn by whole sectors moves whole cells.
    row = rng.integers(0, params.rows, 200)
    col = rng.integers(0, params.cols, 200)
    r = (row + 0.5) * params.radius / params.rows
    theta = (col + 0.5) * 2 * np.pi / params.cols
    z = rng.uniform(0, 6, 200)
    centre = np.array([[4.0, -2.0]])

    def image(turn: float) -> np.ndarray:
        points = np.column_stack([4.0 + r * np.cos(theta + turn), -2.0 + r * np.sin(theta + turn), z])
        return pole_images(points, centre, np.zeros(1), params=params).images

    step = 2 * np.pi / ringkey.SECTORS
    base, turned = ringkey.describe(image(0.0)), ringkey.describe(image(k * step))
    sim, shift = ringkey.best_shift(base, turned)
    assert sim[0, 0] == pytest.approx(1.0, abs=1e-12)
    assert shift[0, 0] == k or np.isclose(ringkey.shifted_scores(base, turned)[k, 0, 0], 1.0)


def _shared_loop(query: np.ndarray, database: np.ndarray) -> np.ndarray:
    """(SECTORS, Q, D) columns non-empty in both at every shift, pair by pair and shift by shift."""
    out = np.zeros((ringkey.SECTORS, len(query), len(database)), dtype=np.int64)
    for i, q in enumerate(query):
        for j, d in enumerate(database):
            for shift in range(ringkey.SECTORS):
                rolled = np.roll(d, -shift, axis=1)  # column j of `rolled` is column j + shift of d
                out[shift, i, j] = (q.any(axis=0) & rolled.any(axis=0)).sum()
    return out


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), density=st.sampled_from([0.0, 0.002, 0.01, 0.2]), n=st.integers(1, 5))
def test_ringkey_counts_the_shared_columns_of_every_shift_as_the_loop_does(seed, density, n):
    grids = ringkey.describe(_sparse_images(np.random.default_rng(seed), n + 4, density))
    (_, qm), (_, dm) = ringkey._spectra(grids[:n]), ringkey._spectra(grids[n:])
    counts = ringkey.shared_columns(qm, ringkey.rotated_masks(dm))
    np.testing.assert_array_equal(counts, _shared_loop(grids[:n], grids[n:]))
    # and the scores are the FFT's cosine sums over those counts, exactly as divided
    cos_sum = np.fft.irfft(ringkey._products(*(ringkey._spectra(g)[0] for g in (grids[:n], grids[n:]))), n=60, axis=0)
    shared = _shared_loop(grids[:n], grids[n:]).astype(np.float64)
    expected = cos_sum * np.divide(1.0, shared, out=np.zeros_like(shared), where=shared > 0)
    np.testing.assert_array_equal(ringkey.shifted_scores(grids[:n], grids[n:]), expected)


def test_ringkey_similarity_does_not_depend_on_how_a_chunk_is_cut_into_blocks(monkeypatch):
    """The FFT, the counts and the maximum are per pair: the block size moves no bit (the chunk
    of the complex product does, BLAS summing a product's last rows in another order)."""
    grids = ringkey.describe(_sparse_images(np.random.default_rng(8), 150, density=0.004))
    monkeypatch.setattr(ringkey, "BLOCK", 64)
    whole = ringkey.similarity(grids[:70], grids[70:])
    for block in (1, 3, 4):
        monkeypatch.setattr(ringkey, "BLOCK", block)
        np.testing.assert_array_equal(ringkey.similarity(grids[:70], grids[70:]), whole)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), density=st.sampled_from([0.0, 0.001, 0.01, 0.3]))
def test_ringkey_grid_is_the_maximum_over_each_block_of_cells(seed, density):
    images = _sparse_images(np.random.default_rng(seed), 3, density)
    blocks = images.reshape(3, 20, 4, 60, 6).max(axis=(2, 4)).astype(np.float32)
    steps = np.where(blocks > 1, blocks - 1, np.float32(0.25))
    expected = np.where(blocks > 0, steps * np.float32(8.0 / 254.0), 0).astype(np.float32)
    np.testing.assert_array_equal(ringkey.describe(images), expected)


def test_ringkey_bins_hold_the_maximum_height_of_the_points_in_them():
    """The grid read from the Pole-Image is the points' maximum height per ring and sector (to the
    image's 3.1 cm height quantisation)."""
    rng = np.random.default_rng(4)
    params = PoleImageConfig()
    n = 3000
    r = np.sqrt(rng.uniform(0, params.radius**2, n))
    theta = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(0, 7.5, n)
    points = np.column_stack([r * np.cos(theta), r * np.sin(theta), z])
    grid = ringkey.describe(pole_images(points, np.zeros((1, 2)), np.zeros(1), params=params).images, params.z_max)[0]
    ring = np.minimum((r / params.radius * ringkey.RINGS).astype(int), ringkey.RINGS - 1)
    sector = (theta / (2 * np.pi) * ringkey.SECTORS).astype(int) % ringkey.SECTORS
    expected = np.zeros((ringkey.RINGS, ringkey.SECTORS))
    np.maximum.at(expected, (ring, sector), z)
    np.testing.assert_allclose(grid, expected, atol=params.z_max / 254 / 2 + 1e-6)


def test_ringkey_refuses_an_image_it_cannot_bin():
    with pytest.raises(ValueError, match="rows divisible by 20 and cols by 60, got 30 x 360"):
        ringkey.describe(np.zeros((1, 30, 360), np.uint8))


@settings(max_examples=30, deadline=None)
@given(shift=st.integers(-359, 359), seed=st.integers(0, 10_000))
def test_fourier_is_invariant_to_a_column_roll(shift, seed):
    images = _sparse_images(np.random.default_rng(seed), 3)
    a, b = fourier.describe(images), fourier.describe(np.roll(images, shift, axis=2))
    np.testing.assert_allclose(a, b, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, rtol=1e-6)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), density=st.sampled_from([0.0, 0.0005, 0.01, 0.5]))
def test_fourier_skips_empty_rows_to_the_same_bits(seed, density):
    """Every row transformed, as fourier did before it skipped the empty ones: the same bytes."""
    images = _sparse_images(np.random.default_rng(seed), 4, density)
    images[1] = 0  # an empty image: the zero descriptor
    out = np.abs(scipy.fft.rfft(images.astype(np.float32), axis=-1)).reshape(4, -1)
    expected = out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)
    np.testing.assert_array_equal(fourier.describe(images), expected)


def test_fourier_tells_different_images_apart():
    images = _sparse_images(np.random.default_rng(2), 2, density=0.05)
    sim = fourier.similarity(fourier.describe(images[:1]), fourier.describe(images))
    assert sim[0, 0] == pytest.approx(1.0, abs=1e-6) and sim[0, 1] < 0.99


def test_ranks_use_the_methods_own_similarity():
    rng = np.random.default_rng(5)
    grids = ringkey.describe(_sparse_images(rng, 6))
    landmarks = np.arange(6)
    query = np.roll(grids[:3], 11, axis=2)  # the first three entries, turned
    ranks = protocol.correct_ranks(query, grids, landmarks[:3], landmarks, ringkey.similarity)
    assert ranks.tolist() == [0, 0, 0]


def test_the_baselines_listed_in_the_configuration_are_the_registered_ones():
    assert tuple(registry.BUILT_IN) == ("raw", *BASELINES)
    assert load_config("quick").evaluate.baselines == list(BASELINES)
    with pytest.raises(ConfigError, match="evaluate.baselines must be distinct names from fourier, ringkey, fpfh"):
        load_config("quick", overrides={"evaluate.baselines": ["sift"]}).validate()


# --------------------------------------------------------------------------- fpfh


def _pole_and_ground(rng: np.random.Generator, n_pole: int = 300, n_ground: int = 400) -> np.ndarray:
    """A 0.15 m pole 4 m tall standing on rough ground, pole frame, radius 3 m."""
    a = rng.uniform(0, 2 * np.pi, n_pole)
    pole = np.column_stack([0.15 * np.cos(a), 0.15 * np.sin(a), rng.uniform(0, 4, n_pole)])
    r, b = 3 * np.sqrt(rng.uniform(0, 1, n_ground)), rng.uniform(0, 2 * np.pi, n_ground)
    ground = np.column_stack([r * np.cos(b), r * np.sin(b), rng.normal(0, 0.01, n_ground)])
    return np.vstack([pole, ground])


@pytest.mark.parametrize("n_pole, n_ground", [(40, 30), (300, 400)])
def test_fpfh_is_open3ds_own_feature_of_the_centre(n_pole, n_ground):
    import open3d as o3d

    rng = np.random.default_rng(0)
    points, robot = _pole_and_ground(rng, n_pole, n_ground), np.array([-12.0, 3.0, -0.2])
    ours = fpfh.describe_cloud(points, robot, 3.0, 100, 0.5, 30)
    # Open3D's own calls on the same input: the axis point first, every point's feature computed
    # (ours asks for the centre's alone)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.vstack([[0.0, 0.0, points[:, 2].mean()], points])))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.5, max_nn=30))
    cloud.orient_normals_towards_camera_location(robot)
    every = o3d.pipelines.registration.compute_fpfh_feature(
        cloud, o3d.geometry.KDTreeSearchParamHybrid(radius=3.0, max_nn=100)
    )
    expected = np.asarray(every.data)[:, 0]
    assert ours.shape == (fpfh.BINS,) and ours.dtype == np.float32
    np.testing.assert_allclose(ours, expected, rtol=1e-6, atol=1e-4)
    assert ours.sum() == pytest.approx(600.0, rel=1e-4)  # three histograms, each of SPFH + neighbours' mean


def test_fpfh_of_nothing_is_zero_and_equal_descriptors_tie_exactly():
    zero = fpfh.describe_cloud(np.zeros((0, 3)), np.zeros(3), 3.0, 100, 0.5, 30)
    assert (zero == 0).all()
    rng = np.random.default_rng(1)
    d = rng.uniform(0, 50, (5, fpfh.BINS)).astype(np.float32)
    sim = fpfh.similarity(d[[2, 2]], d)
    explicit = -np.array([[np.linalg.norm(q.astype(np.float64) - e) for e in d.astype(np.float64)] for q in d[[2, 2]]])
    np.testing.assert_allclose(sim, explicit, rtol=1e-12)
    assert (sim[:, 2] == 0.0).all() and (sim[:, [0, 1, 3, 4]] < 0).all()


def test_fpfh_tells_a_pole_from_a_wall():
    rng = np.random.default_rng(2)
    pole = _pole_and_ground(rng)
    wall = _pole_and_ground(rng)
    wall[:300, :2] = np.column_stack([rng.uniform(-1.5, 1.5, 300), np.full(300, 0.4)])  # a plane, not a pole
    robot = np.array([-10.0, 0.0, 0.0])
    a, b, c = (fpfh.describe_cloud(x, robot, 3.0, 100, 0.5, 30) for x in (pole, _pole_and_ground(rng), wall))
    assert np.linalg.norm(a - b) < np.linalg.norm(a - c)


def test_fpfh_describes_the_pole_images_cut(small_twin, tmp_path):
    """The points fpfh describes are exactly those the Pole-Image was made of (04's points_used)."""
    from spl import stages
    from spl.descriptors.points import PointDescriptors, PointTask, pole_frame_clouds
    from spl.poles.scan_images import scan_groups, scan_points_world
    from spl.runs import catalog
    from spl.runs.artifacts import Run
    from spl.runs.pipeline import run_stage

    config = load_config(
        "quick", overrides={"data.root": str(small_twin), "output_root": str(tmp_path), "twin.max_scans": 80}
    )
    run = Run.create(config)
    for stage in (stages.DECODE, stages.DETECT, stages.TRACK, stages.POLE_IMAGE):
        run_stage(stage, run, progress=False, figures=False)
    obs, image_stats = catalog.observations(run), catalog.image_stats(run)
    rows = np.random.default_rng(0).choice(len(obs), 60, replace=False)
    described_by = [fpfh.Fpfh.from_config(config)]
    assert described_by[0].feature == (3.0, 100, 0.5, 30)  # the defaults: the image radius, Open3D's tutorial
    store = PointDescriptors(run, described_by)
    got = store.get("fpfh", rows)
    assert got.shape == (60, fpfh.BINS) and store.done[rows].all() and store.done.sum() == 60
    scans, groups = scan_groups(obs.iloc[rows], catalog.scans(run), tmp_path / "obs")
    ground = image_stats["ground_z"].to_numpy()
    for (_, scan), idx in zip(scans.iterrows(), groups):
        pose = scan[["x", "y", "z", "roll", "pitch", "yaw"]].to_numpy(np.float64)
        task = PointTask(
            scan["path"],
            pose,
            obs[["x", "y"]].to_numpy()[rows[idx]],
            ground[rows[idx]],
            config.image.radius,
            config.image.below_ground,
            config.robot.min_return_range,
            tuple(described_by),
        )
        points = scan_points_world(task.path, pose, task.min_return_range)
        clouds, robots = pole_frame_clouds(points, task)
        assert [len(c) for c in clouds] == image_stats["points_used"].to_numpy()[rows[idx]].tolist()
        for k in range(len(idx)):  # each cut alike, to the order of its points, whatever else the scan's task holds
            alone = dataclasses.replace(task, centres=task.centres[k : k + 1], ground=task.ground[k : k + 1])
            np.testing.assert_array_equal(pole_frame_clouds(points, alone)[0][0], clouds[k])
        for c, r, row in zip(clouds, robots, rows[idx]):
            assert np.hypot(c[:, 0], c[:, 1]).max(initial=0) < config.image.radius
            np.testing.assert_array_equal(
                store.get("fpfh", np.array([row]))[0], fpfh.describe_cloud(c, r, 3.0, 100, 0.5, 30)
            )
    assert store.done.sum() == 60  # asked again: nothing recomputed
    # the same descriptors, to the bit, whichever rows a pass reads together
    halves = PointDescriptors(run, described_by)
    halves.get("fpfh", rows[::2])
    np.testing.assert_array_equal(halves.get("fpfh", rows), got)
    # set going in the background (the stage ranks other methods meanwhile), collected when asked
    started = PointDescriptors(run, described_by)
    started.start(rows)
    assert not started.done.any()
    np.testing.assert_array_equal(started.get("fpfh", rows[::3]), got[::3])
    assert started.done.sum() == 60
    assert (np.abs(got).sum(axis=1) > 0).sum() == (image_stats["points_used"].to_numpy()[rows] > 0).sum()
