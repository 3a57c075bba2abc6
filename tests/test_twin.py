"""The NCLT twin: calibration against the real scan, layout, labels, determinism, resume, bad input."""

from __future__ import annotations

import dataclasses
import filecmp
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import cKDTree

from spl.config import TwinConfig, twin_profile
from spl.datasets.nclt import NCLTSession, read_groundtruth, read_scan
from spl.errors import ConfigError, InputFormatError, SplError
from spl.geometry import frames, sensor
from spl.twin import LABEL_DTYPE, TwinOutputError, is_complete, synth
from spl.twin import writer as twin_synth
from spl.twin.calibration import REAL_SCAN, comparable_scan, real_stats
from spl.twin.meshes import CLASS_ID, CLASSES
from spl.twin.world import POLE_DIMENSIONS, load_path, load_poles

SESSIONS = ["2012-05-26", "2012-08-04"]
SEED = 7


def tiny() -> TwinConfig:
    """The quick stretch, one scan every ~3.6 m: ~25 scans per session, a few seconds."""
    return dataclasses.replace(twin_profile("quick"), scan_stride=30)


@pytest.fixture(scope="module")
def twin_out(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("twin") / "tiny"
    summary = synth(tiny(), out, SESSIONS, SEED, progress=False)
    assert not summary["skipped"]
    return out


def _tree_files(root: Path) -> list[Path]:
    return sorted(
        p.relative_to(root) for p in root.rglob("*") if p.is_file() and ".twin" not in p.parts and p.name != "twin.json"
    )


def _elevation_deg(points) -> np.ndarray:
    rel = points.xyz.astype(np.float64) - sensor.SENSOR_ORIGIN_BODY
    return np.degrees(np.arctan2(-rel[:, 2], np.hypot(rel[:, 0], rel[:, 1])))


def _azimuth_deg(points) -> np.ndarray:
    rel = points.xyz.astype(np.float64) - sensor.SENSOR_ORIGIN_BODY
    return np.degrees(np.arctan2(rel[:, 1], rel[:, 0])) % 360


# --------------------------------------------------------------------------- layout / reader


def test_reader_reads_twin_without_special_case(twin_out):
    manifest = json.loads((twin_out / "twin.json").read_text())
    assert manifest["complete"] and manifest["seed"] == SEED and manifest["sessions"] == SESSIONS
    assert manifest["twin"] == tiny().to_dict()
    for date in SESSIONS:
        session = NCLTSession(twin_out, date)
        assert len(session) == manifest["summary"]["scans"][date] > 10
        assert session.skipped == {}
        assert session.groundtruth_path == twin_out / "ground_truth" / f"groundtruth_{date}.csv"
        assert np.isfinite(session.xyz_w).all() and np.isfinite(session.rpy_w).all()
        assert len(session[0].read()) > 5000


def test_ground_truth_is_in_nclt_frame_on_the_real_path(twin_out):
    path = load_path()
    tree = cKDTree(path)
    for date in SESSIONS:
        gt = read_groundtruth(twin_out / "ground_truth" / f"groundtruth_{date}.csv")
        assert np.all(np.diff(gt.utime) > 0)
        xyz_w, rpy_w = frames.nclt_to_world_pose(gt.xyz, gt.rpy)
        # NED: z down, so W z = -NCLT z; the route follows the real path (test: 0.6 m offset).
        np.testing.assert_allclose(xyz_w[:, 2], -gt.xyz[:, 2])
        assert tree.query(xyz_w[:, :2])[0].max() < 1.5
        # Level Segway: small roll/pitch; yaw along the direction of travel.
        assert np.abs(np.degrees(rpy_w[:, :2])).max() < 12
        step = np.diff(xyz_w[:, :2], axis=0)
        moving = np.linalg.norm(step, axis=1) > 0.05
        travel = np.arctan2(step[moving, 1], step[moving, 0])
        dyaw = np.angle(np.exp(1j * (travel - rpy_w[:-1][moving, 2])))
        assert np.median(np.abs(np.degrees(dyaw))) < 5
        speed = np.linalg.norm(step, axis=1) / np.diff(gt.utime * 1e-6)
        assert 0.8 < np.median(speed[moving]) < 1.6  # Segway speed


def test_poles_gt_table(twin_out):
    poles = pd.read_csv(twin_out / "poles_gt.csv")
    for col in ["pole_id", "x", "y", "z_base", "radius", "height", "type"] + [f"in_{d}" for d in SESSIONS]:
        assert col in poles.columns
    real = load_poles()
    assert len(poles) == len(real) == 1205
    np.testing.assert_allclose(poles[["x", "y"]].to_numpy(), real[:, :2], atol=1e-4)
    # Aliasing as in the real map: median nearest-neighbour spacing 4.3 m.
    d = cKDTree(real[:, :2]).query(real[:, :2], k=2)[0][:, 1]
    assert np.median(d) == pytest.approx(4.34, abs=0.05)
    for kind, ((r0, r1), (h0, h1), _) in POLE_DIMENSIONS.items():
        p = poles[poles["type"] == kind]
        assert len(p) > 20
        assert p.radius.between(r0 - 1e-3, r1 + 1e-3).all() and p.height.between(h0 - 1e-3, h1 + 1e-3).all()
    only_one = poles[f"in_{SESSIONS[0]}"] != poles[f"in_{SESSIONS[1]}"]
    assert 0 < only_one.sum() < 0.1 * len(poles)  # a few poles added or removed
    assert np.isfinite(poles.z_base).all()


# --------------------------------------------------------------------------- labels


def test_labels_align_with_points_and_name_the_right_objects(twin_out):
    poles = pd.read_csv(twin_out / "poles_gt.csv").set_index("pole_id")
    assert LABEL_DTYPE.itemsize == 5
    n_pole_points = 0
    for date in SESSIONS:
        session = NCLTSession(twin_out, date)
        for i in range(0, len(session), 6):
            scan = session[i]
            points = scan.read()
            labels = np.load(twin_out / date / "labels" / f"{scan.utime}.npy")
            assert labels.dtype == LABEL_DTYPE and len(labels) == len(points)
            assert labels["class"].max() < len(CLASSES)
            world = scan.points_world(points)
            # Ground points lie on the terrain under the robot's feet: near body z = 0 close by.
            ground = labels["class"] == CLASS_ID["ground"]
            near = ground & (np.hypot(points.xyz[:, 0], points.xyz[:, 1]) < 8)
            assert np.abs(points.xyz[near, 2]).max() < 0.6
            shaft = labels["class"] == CLASS_ID["pole"]
            ids = labels["object_id"][shaft]
            assert poles.loc[np.unique(ids), f"in_{date}"].all()  # a removed pole gives no point
            p = poles.loc[ids]
            off_axis = np.hypot(world[shaft, 0] - p.x.to_numpy(), world[shaft, 1] - p.y.to_numpy())
            # On the shaft surface, up to range noise, 5 mm quantisation and cm pose error.
            assert np.percentile(np.abs(off_axis - p.radius.to_numpy()), 95) < 0.15
            height = world[shaft, 2] - p.z_base.to_numpy()
            assert height.min() > -0.4 and (height - p.height.to_numpy()).max() < 0.2
            n_pole_points += shaft.sum()
    assert n_pole_points > 1000


# --------------------------------------------------------------------------- calibration


def test_per_laser_elevations_match_the_real_scan(twin_out):
    real = read_scan(REAL_SCAN)
    real_el = _elevation_deg(real)
    session = NCLTSession(twin_out, SESSIONS[0])
    twin = [session[i].read() for i in range(0, len(session), 2)]
    twin_el = np.concatenate([_elevation_deg(p) for p in twin])
    twin_laser = np.concatenate([p.laser for p in twin])
    for k in range(sensor.N_LASERS):
        assert (twin_laser == k).sum() > 20, f"laser {k} has no twin returns"
        # Decoded from the twin's own files with the reader; within 0.2 deg of the real scan.
        assert abs(np.median(twin_el[twin_laser == k]) - np.median(real_el[real.laser == k])) < 0.2
        assert abs(np.median(twin_el[twin_laser == k]) - sensor.LASER_ELEVATION_DEG[k]) < 0.2


def test_twin_scan_in_open_area_matches_real_statistics(twin_out):
    """Ballpark of one real scan whose surroundings are unknown: tolerances are wide on purpose.

    The real scan is a single place on another day (2012-01-15, winter, trees bare); along
    the quick stretch the twin's own scans vary from ~22k to ~34k points (10th-90th
    percentile; the paper twin's median is ~35-39k, leaf-on), and the real pole map puts
    poles 2-5 m from the path, which pulls the 5th range percentile from the innermost ground
    ring (5.4 m) down to ~3 m in some twin scans. So: points and range percentiles (p5, p25,
    p50, p75) within a factor 1.6, upward share within +-0.12 of the real 0.33.
    """
    real = real_stats()
    scan, twin = comparable_scan(twin_out, SESSIONS[0])
    assert 1 / 1.6 < twin["n_points"] / real["n_points"] < 1.6
    for p in (5, 25, 50, 75):
        assert 1 / 1.6 < twin[f"range_p{p}"] / real[f"range_p{p}"] < 1.6, p
    assert abs(twin["upward_share"] - real["upward_share"]) < 0.12
    # Intensity: mostly bright/saturated as in the real scan (median 255).
    assert twin["intensity_median"] > 180


def test_sensor_model_features_measured_on_the_real_scan(twin_out):
    real = read_scan(REAL_SCAN)
    session = NCLTSession(twin_out, SESSIONS[1])
    points = session[len(session) // 2].read()
    for scan in (real, points):
        rel = scan.xyz.astype(np.float64) - sensor.SENSOR_ORIGIN_BODY
        rng = np.linalg.norm(rel, axis=1)
        assert rng.min() > 1.9  # near-range blanking at 2.0 m
        az = _azimuth_deg(scan)
        assert not np.any((az > 175) & (az < 191))  # the rear blind sector
        # The body-fixed object 2.0-2.2 m behind, seen by the near-horizontal lasers.
        behind = (rng < 2.4) & (az > 160) & (az < 175)
        assert behind.sum() > 100
        # Azimuth spacing of one dense laser: 0.122 deg.
        a = np.sort(az[scan.laser == 31])
        assert np.median(np.diff(a)) == pytest.approx(0.122, abs=0.006)
    # Quantised exactly as NCLT: every coordinate on the 5 mm grid.
    raw = np.fromfile(session.scan_path(0), dtype="<u2").reshape(-1, 4)
    decoded = raw[:, :3] * sensor.SCALE + sensor.OFFSET
    np.testing.assert_allclose(session[0].read().xyz, decoded.astype(np.float32))


# --------------------------------------------------------------------------- determinism, resume, reuse


def test_same_seed_gives_identical_bytes(twin_out, tmp_path):
    other = tmp_path / "again"
    synth(tiny(), other, SESSIONS, SEED, progress=False)
    files = _tree_files(twin_out)
    assert files == _tree_files(other)
    assert len([f for f in files if f.suffix == ".bin"]) > 20
    _, mismatch, errors = filecmp.cmpfiles(twin_out, other, [str(f) for f in files], shallow=False)
    assert mismatch == [] and errors == []


def test_other_seed_gives_other_world(twin_out, tmp_path):
    out = tmp_path / "seed8"
    cfg = dataclasses.replace(tiny(), max_scans=2)
    synth(cfg, out, SESSIONS, SEED + 1, progress=False)
    a = pd.read_csv(twin_out / "poles_gt.csv")
    b = pd.read_csv(out / "poles_gt.csv")
    assert not np.allclose(a.radius, b.radius)


def test_interrupted_generation_resumes_to_the_same_bytes(twin_out, tmp_path, monkeypatch):
    out = tmp_path / "resumed"
    real_write = twin_synth._write_scan_files
    calls = {"n": 0}

    def dying_write(bin_path, label_path, result):
        calls["n"] += 1
        if calls["n"] == 9:
            # Killed mid-write: a half-written temporary file is left behind, no final file.
            (bin_path.parent / f".{bin_path.name}.tmp-99999").write_bytes(b"\0" * 13)
            raise KeyboardInterrupt
        return real_write(bin_path, label_path, result)

    monkeypatch.setattr(twin_synth, "_write_scan_files", dying_write)
    with pytest.raises(KeyboardInterrupt):
        synth(tiny(), out, SESSIONS, SEED, progress=False)
    monkeypatch.setattr(twin_synth, "_write_scan_files", real_write)
    assert not is_complete(out, tiny(), SESSIONS, SEED)
    assert json.loads((out / "twin.json").read_text())["complete"] is False
    summary = synth(tiny(), out, SESSIONS, SEED, progress=False)
    assert summary["resumed_scans_found"] == 8
    assert is_complete(out, tiny(), SESSIONS, SEED)
    files = _tree_files(out)
    assert files == _tree_files(twin_out)  # no duplicate, no leftover temporary file
    assert not [f for f in (out / SESSIONS[0] / "velodyne_sync").iterdir() if f.name.startswith(".")]
    _, mismatch, errors = filecmp.cmpfiles(twin_out, out, [str(f) for f in files], shallow=False)
    assert mismatch == [] and errors == []


def test_complete_twin_is_reused(twin_out):
    assert is_complete(twin_out, tiny(), SESSIONS, SEED)
    assert not is_complete(twin_out, tiny(), SESSIONS, SEED + 1)
    assert not is_complete(twin_out, dataclasses.replace(tiny(), speed_mps=1.0), SESSIONS, SEED)
    before = {p: p.stat().st_mtime_ns for p in twin_out.rglob("*.bin")}
    summary = synth(tiny(), twin_out, SESSIONS, SEED, progress=False)
    assert summary["skipped"] and summary["resumed_scans_found"] == 0  # reused whole, not resumed
    assert before == {p: p.stat().st_mtime_ns for p in twin_out.rglob("*.bin")}


def test_workers_write_the_same_bytes(twin_out, tmp_path):
    out = tmp_path / "workers"
    cfg = dataclasses.replace(tiny(), max_scans=4)
    synth(cfg, out, SESSIONS[:1], SEED, workers=2, progress=False)
    ref = tmp_path / "single"
    synth(cfg, ref, SESSIONS[:1], SEED, workers=1, progress=False)
    files = _tree_files(ref)
    assert len([f for f in files if f.suffix == ".bin"]) == 4
    _, mismatch, errors = filecmp.cmpfiles(ref, out, [str(f) for f in files], shallow=False)
    assert mismatch == [] and errors == []


# --------------------------------------------------------------------------- bad input


def test_unknown_profile_lists_known_ones():
    with pytest.raises(ConfigError, match="known profiles: fullrate, paper, quick, seasons"):
        twin_profile("huge")


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("speed_mps", -1.0, r"twin\.speed_mps must be > 0, got -1"),
        ("n_lasers", 0, r"twin\.n_lasers must be in 1\.\.32, got 0"),
        ("azimuth_step_deg", 0.0, r"twin\.azimuth_step_deg"),
        ("dropout_prob", 1.5, r"twin\.dropout_prob must be in \[0, 1\]"),
        ("max_range_m", 1.0, r"twin\.min_range_m must be < twin\.max_range_m"),
        ("scan_stride", 0, r"twin\.scan_stride must be >= 1"),
        ("speed_mps", "fast", r"twin\.speed_mps: expected float, got 'fast' \(str\)"),
        ("foliage_scale", [], r"twin\.foliage_scale"),
    ],
)
def test_impossible_parameters_name_the_field(field, value, message, tmp_path):
    cfg = dataclasses.replace(tiny(), **{field: value})
    with pytest.raises(ConfigError, match=message):
        cfg.validate()
    with pytest.raises(ConfigError, match=message):
        synth(cfg, tmp_path / "x", SESSIONS, SEED, progress=False)
    assert not (tmp_path / "x").exists()


def test_folder_with_other_data_is_refused_unless_forced(tmp_path):
    out = tmp_path / "mydata"
    out.mkdir()
    (out / "notes.txt").write_text("precious")
    with pytest.raises(TwinOutputError, match=f"{out}.*other data"):
        synth(tiny(), out, SESSIONS, SEED, progress=False)
    assert isinstance(TwinOutputError("x"), SplError)
    cfg = dataclasses.replace(tiny(), max_scans=1)
    synth(cfg, out, SESSIONS, SEED, force=True, progress=False)
    assert (out / "notes.txt").read_text() == "precious"  # force never deletes what is not the twin's
    assert is_complete(out, cfg, SESSIONS, SEED)


def test_twin_with_other_parameters_is_refused_unless_forced(tmp_path):
    out = tmp_path / "t"
    cfg = dataclasses.replace(tiny(), max_scans=1)
    synth(cfg, out, SESSIONS, SEED, progress=False)
    other = dataclasses.replace(cfg, speed_mps=1.4)
    with pytest.raises(TwinOutputError, match=r"other parameters \(twin\.speed_mps"):
        synth(other, out, SESSIONS, SEED, progress=False)
    synth(other, out, SESSIONS, SEED, force=True, progress=False)
    assert is_complete(out, other, SESSIONS, SEED) and not is_complete(out, cfg, SESSIONS, SEED)


def test_pole_map_without_expected_array(tmp_path):
    bad = tmp_path / "poles.npz"
    np.savez(bad, polemeans=np.zeros((3, 3)))
    with pytest.raises(InputFormatError, match=r"poles\.npz: no array 'poleparams' \(found: polemeans\)"):
        load_poles(bad)
    cfg = dataclasses.replace(tiny(), pole_map=str(bad))
    with pytest.raises(InputFormatError, match="poleparams"):
        synth(cfg, tmp_path / "out", SESSIONS, SEED, progress=False)
    wrong_shape = tmp_path / "flat.npz"
    np.savez(wrong_shape, poleparams=np.zeros(5))
    with pytest.raises(InputFormatError, match=r"shape \(5,\), expected \(N, 3\)"):
        load_poles(wrong_shape)


def test_bad_sessions_and_workers(tmp_path):
    with pytest.raises(ConfigError, match="not a date"):
        synth(tiny(), tmp_path / "a", ["may"], SEED, progress=False)
    with pytest.raises(ConfigError, match="distinct"):
        synth(tiny(), tmp_path / "b", [SESSIONS[0]] * 2, SEED, progress=False)
    with pytest.raises(ConfigError, match="workers"):
        synth(tiny(), tmp_path / "c", SESSIONS, SEED, workers=0, progress=False)


def test_profiles_are_valid_and_plain():
    for name in ("quick", "paper"):
        cfg = twin_profile(name)
        for f in dataclasses.fields(cfg):
            value = getattr(cfg, f.name)
            assert isinstance(value, (int, float, str, bool, list)), f.name
    assert twin_profile("paper").path_length == 0  # the whole path


def test_plots(twin_out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from spl.twin.plots import compare_with_real, plot_twin_map

    fig, ax = plt.subplots()
    assert plot_twin_map(ax, twin_out) is ax
    assert len(ax.lines) == len(SESSIONS)
    plt.close(fig)
    fig = compare_with_real(twin_out)
    assert len(fig.axes) >= 4
    plt.close(fig)


# --------------------------------------------------------------------------- full rate


def test_a_full_rate_twin_holds_the_strided_twins_scans_byte_for_byte(tmp_path):
    """`scan_stride` only picks which of the 10 Hz route's scans are written: each scan is drawn
    from its own stream (seed, session, index on that route), so the 10 Hz twin is the strided
    twin's scans and the ones between them, cast by the same caster in the same world."""
    strided = dataclasses.replace(twin_profile("quick"), scan_stride=20, max_scans=3)
    full = dataclasses.replace(strided, scan_stride=1, max_scans=41)
    synth(strided, tmp_path / "strided", SESSIONS[:1], SEED, workers=1, progress=False)
    synth(full, tmp_path / "full", SESSIONS[:1], SEED, workers=1, progress=False)
    folder = Path(SESSIONS[0]) / "velodyne_sync"
    sparse = sorted(p.name for p in (tmp_path / "strided" / folder).iterdir())
    dense = sorted(p.name for p in (tmp_path / "full" / folder).iterdir())
    assert len(sparse) == 3 and len(dense) == 41 and dense[::20] == sparse
    for name in sparse:
        for kind, suffix in (("velodyne_sync", ".bin"), ("labels", ".npy")):
            file = Path(SESSIONS[0]) / kind / name.replace(".bin", suffix)
            assert filecmp.cmp(tmp_path / "strided" / file, tmp_path / "full" / file, shallow=False), file
    # 10 Hz: consecutive scans 0.1 s apart
    assert {int(b[:-4]) - int(a[:-4]) for a, b in zip(dense, dense[1:])} == {100_000}


def test_the_fullrate_profile_is_the_paper_twin_at_every_scan_over_a_quarter_of_its_path():
    paper, fullrate = twin_profile("paper"), twin_profile("fullrate")
    assert (fullrate.scan_stride, paper.scan_stride) == (1, 20) and fullrate.path_length == 3250
    same = {k: v for k, v in dataclasses.asdict(paper).items() if k not in ("scan_stride", "path_length")}
    assert {k: dataclasses.asdict(fullrate)[k] for k in same} == same
