"""03_track end to end on a tiny twin: decode, detect, track; scores against the twin's truth."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from spl import stages
from spl.config import load_config
from spl.datasets.nclt import read_scan
from spl.geometry.frames import body_to_world
from spl.poles.observations import session_dataset_scans
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.pipeline import run_stage

SESSIONS = ["2012-05-26", "2012-08-04"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """The quick stretch with one scan every ~3.6 m (~33 scans per session), stages 01-03; ~20 s."""
    try:
        from spl.config import twin_profile
        from spl.twin import synth
    except ImportError as exc:  # the twin is built by another stage of the project
        pytest.skip(f"spl.twin is not usable yet ({exc})")
    root = tmp_path_factory.mktemp("twin") / "tiny"
    synth(dataclasses.replace(twin_profile("quick"), scan_stride=30), root, SESSIONS, 7, progress=False)
    cfg = load_config(
        "quick",
        overrides={
            "data.root": str(root),
            "output_root": str(tmp_path_factory.mktemp("runs")),
            "workers": 1,
            "seed": 7,
        },
    )
    run = Run.create(cfg)
    run_stage(stages.DECODE, run, progress=False)
    run_stage(stages.DETECT, run, progress=False)
    result = run_stage(stages.TRACK, run, progress=False)
    return run.config, run, result


def test_tracking_meets_the_targets_on_the_twin(tiny_run):
    cfg, run, result = tiny_run
    scores = catalog.track_scores(run).set_index("session")
    assert list(scores.index) == SESSIONS
    assert (scores["purity"] >= 0.98).all(), scores
    assert (scores["completeness"] >= 0.95).all(), scores
    assert (scores["true_poles_tracked"] >= 0.8 * scores["true_poles_detected"]).all()
    tracks = catalog.tracks(run)
    assert tracks["track_id"].tolist() == list(range(len(tracks)))
    assert {"gt_pole_id", "purity"} <= set(tracks.columns)
    # Tracked true poles sit on their pole (detector centre error is a few cm).
    poles = pd.read_csv(cfg.data_root / "poles_gt.csv").set_index("pole_id")
    true = tracks[tracks["gt_pole_id"] >= 0]
    err = np.hypot(
        true["x"] - poles.loc[true["gt_pole_id"], "x"].to_numpy(),
        true["y"] - poles.loc[true["gt_pole_id"], "y"].to_numpy(),
    )
    assert np.median(err) < 0.1


def test_landmarks_are_the_poles_tracked_in_both_sessions(tiny_run):
    cfg, run, result = tiny_run
    landmarks = catalog.landmarks(run)
    assert result.counts["landmarks"] == len(landmarks) >= 30
    true = landmarks[landmarks["gt_pole_id"] >= 0]
    assert len(true) >= 0.85 * len(landmarks)
    assert len(true) >= 0.9 * result.counts["landmarks_possible"]
    tracks = catalog.tracks(run).set_index("track_id")
    assert (tracks.loc[landmarks["train_track_id"], "session"] == cfg.train_session).all()
    matches = catalog.landmark_matches(run)
    assert len(matches) == len(landmarks) and (matches["landmark_id"] == landmarks["landmark_id"]).all()
    assert (tracks.loc[matches["test_track_id"], "session"] == cfg.test_sessions[0]).all()
    assert (matches["session"] == cfg.test_sessions[0]).all() and (landmarks["test_sessions"] == 1).all()


def test_observations_cut_the_pole_from_every_scan(tiny_run):
    cfg, run, _ = tiny_run
    obs = catalog.observations(run)
    tracks = catalog.tracks(run).set_index("track_id")
    key = list(zip(obs["session"].map(SESSIONS.index), obs["utime"], obs["track_id"]))
    assert key == sorted(key) and obs["obs_id"].tolist() == list(range(len(obs)))
    assert (obs["range"] <= cfg.track.max_range).all() and obs["n_points"].min() >= 1
    assert obs["is_spl"].any() and (~obs["is_spl"]).any()
    assert (obs["landmark_id"] >= 0).mean() > 0.5
    # Every tracked detection's pole is observed in that scan (one scan per local map here).
    assigned = catalog.track_detections(run)
    assigned = assigned[assigned["track_id"] >= 0]
    seen = set(zip(obs["utime"], obs["track_id"]))
    assert np.mean([k in seen for k in zip(assigned["utime"], assigned["track_id"])]) > 0.98
    # The cut points of a true pole's observation are that pole's returns (per-point labels).
    scans = catalog.scans(run).set_index(["session", "utime"])
    checked = inside_own = 0
    for (date, utime), group in list(obs.groupby(["session", "utime"]))[::8]:
        row = scans.loc[(date, utime)]
        points = read_scan(row["path"])
        labels = np.load(cfg.data_root / date / "labels" / f"{utime}.npy")
        world = body_to_world(
            points.xyz, row[["x", "y", "z"]].to_numpy(float), row[["roll", "pitch", "yaw"]].to_numpy(float)
        )
        for track_id in group["track_id"]:
            t = tracks.loc[track_id]
            if t["gt_pole_id"] < 0:
                continue
            cut = (
                (np.hypot(world[:, 0] - t["x"], world[:, 1] - t["y"]) <= t["radius"] + cfg.track.cut_margin)
                & (world[:, 2] >= t["z_min"])
                & (world[:, 2] <= t["z_max"])
            )
            checked += cut.sum()
            inside_own += (labels["object_id"][cut] == t["gt_pole_id"]).sum()
    assert checked > 1000 and inside_own / checked > 0.97


def test_the_stage_is_reused_and_deterministic(tiny_run):
    cfg, run, result = tiny_run
    before = catalog.observations(run)
    assert run_stage(stages.TRACK, run, progress=False).reused
    again = run_stage(stages.TRACK, run, force=True, progress=False)
    assert not again.reused and again.cache_key == result.cache_key
    pd.testing.assert_frame_equal(catalog.observations(run), before)


def test_a_view_spacing_cuts_the_same_observations_from_fewer_scans_and_tracks_from_all(tiny_run):
    cfg, run, result = tiny_run
    every, tracks = catalog.observations(run), catalog.tracks(run)
    # ~3.6 m between the tiny twin's scans: a 7.5 m spacing keeps about every second one.
    thinned = Run.create(
        load_config("quick", config_file=run.dir / "config.yaml", overrides={"track.view_spacing_m": 7.5})
    )
    try:
        counts = run_stage(stages.TRACK, thinned, progress=False, figures=False).counts
        kept = session_dataset_scans(catalog.scans(run), 7.5)
        for date in SESSIONS:
            mine = kept[kept["session"] == date]
            assert counts[date]["dataset_scans"] == len(mine) < counts[date]["scans"] * 0.7
        pd.testing.assert_frame_equal(catalog.tracks(thinned), tracks)  # every scan still tracks
        cut = catalog.observations(thinned)
        on_kept = every.merge(kept[["session", "utime"]], on=["session", "utime"])
        assert 0 < len(cut) < len(every)
        columns = [c for c in cut.columns if c != "obs_id"]
        pd.testing.assert_frame_equal(cut[columns], on_kept[columns])
        assert cut["obs_id"].tolist() == list(range(len(cut)))
    finally:
        assert not run_stage(stages.TRACK, Run.create(cfg), progress=False).reused  # the module's run as it was


@pytest.mark.e2e
def test_notebook_executes_and_saves_its_figures(tiny_run, tmp_path):
    import nbformat
    import papermill

    cfg, run, _ = tiny_run
    names = ("observations_per_landmark", "points_against_range", "spl_by_range", "landmark_map", "landmark_track")
    for name in names:  # the stage wrote them already: the notebook must write them again
        run.figure(stages.TRACK, f"{name}.png").unlink()
    target = tmp_path / "03_track.ipynb"
    papermill.execute_notebook(
        str(Path(__file__).resolve().parent.parent / "notebooks" / "03_track.ipynb"),
        str(target),
        parameters={"run_dir": str(run.dir.resolve())},
        progress_bar=False,
        kernel_name="python3",
    )
    nb = nbformat.read(target, as_version=4)
    assert not [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
    for name in names:
        assert run.figure(stages.TRACK, f"{name}.png").stat().st_size > 10_000
