"""03_track: gating and assignment on hand-built detection sequences, properties, scores, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spl import stages
from spl.config import TrackConfig, load_config
from spl.datasets.nclt import write_scan
from spl.errors import ConfigError, MissingInputError
from spl.geometry.frames import FLIP_B_U
from spl.poles.landmarks import landmark_of_track, match_landmarks, mutual_nearest
from spl.poles.observations import OBS_COLUMNS, CutTask, cut_scan, dataset_scans, session_dataset_scans
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.atomic import write_parquet
from spl.runs.pipeline import StageWarning, run_stage
from spl.stages.detect.stage import COLUMNS as DETECTION_COLUMNS
from spl.stages.detect.stage import empty_detections
from spl.stages.track.scoring import score_tracks, true_pole_of
from spl.stages.track.tracker import TRACK_COLUMNS, merge_fragments, summarise_tracks, track_detections

PARAMS = TrackConfig()  # gate 0.5 + 0.02 r, 3 hits, 5 misses, merge 0.3 m
VISIBLE = 30.0


def drive(n_windows: int, step_m: float = 1.5, y: float = 0.0) -> pd.DataFrame:
    """Windows of a sensor driving along +x of W (utime = window index)."""
    return pd.DataFrame(
        {"utime": np.arange(n_windows, dtype=np.int64), "sensor_x": np.arange(n_windows) * step_m, "sensor_y": y}
    )


def detections(rows: list[tuple[int, float, float]], windows: pd.DataFrame) -> pd.DataFrame:
    """(window, x, y) -> a detections frame with the range from that window's sensor."""
    w, x, y = (np.array(c) for c in zip(*rows)) if rows else (np.zeros(0, int), np.zeros(0), np.zeros(0))
    sensor = windows.set_index("utime").loc[w, ["sensor_x", "sensor_y"]].to_numpy()
    return pd.DataFrame(
        {
            "session": "s",
            "utime": w.astype(np.int64),
            "det_id": np.arange(len(w)),
            "x": x,
            "y": y,
            "range": np.hypot(x - sensor[:, 0], y - sensor[:, 1]),
            "radius": 0.1,
            "z_min": 0.0,
            "z_max": 3.0,
            "n_points": 50,
        }
    )


def groups(track_id: np.ndarray) -> set[frozenset[int]]:
    """The tracks as sets of row indices (ids aside)."""
    return {frozenset(np.flatnonzero(track_id == t).tolist()) for t in np.unique(track_id[track_id >= 0])}


# --------------------------------------------------------------------------- hand-built sequences


def test_two_static_poles_give_two_exact_tracks_numbered_by_first_sight():
    win = drive(6)
    rows = [(k, 10.0, 3.0) for k in range(6)] + [(k, 5.0, -3.0) for k in range(1, 6)]
    det = detections(rows, win)
    tid = track_detections(det, win, PARAMS, VISIBLE)
    assert tid[:6].tolist() == [0] * 6 and tid[6:].tolist() == [1] * 5


def test_optimal_assignment_pairs_poles_whose_detections_seem_to_swap():
    # Poles 0.8 m apart; in window 3 pole A's detection lies nearer B's track and B's lies
    # beyond A's gate. Nearest-first would give B the wrong detection and open a new track;
    # the optimal assignment (most pairs, then least distance) keeps both identities.
    win = drive(6, step_m=0.0)  # sensor parked at the origin: ranges ~10 m, gate 0.7 m
    a, b = (10.0, 0.0), (10.8, 0.0)
    rows = [(k, *a) for k in range(3)] + [(k, *b) for k in range(3)]
    rows += [(3, 10.42, 0.0), (3, 11.45, 0.0)]
    rows += [(k, *a) for k in range(4, 6)] + [(k, *b) for k in range(4, 6)]
    det = detections(rows, win)
    tid = track_detections(det, win, PARAMS, VISIBLE)
    on_a = [0, 1, 2, 6, 8, 9]
    on_b = [3, 4, 5, 7, 10, 11]
    assert groups(tid) == {frozenset(on_a), frozenset(on_b)}


def test_crossing_lines_of_sight_keep_identities():
    # Two poles on either side of the route: the sensor passes between them, so their
    # bearings cross while both stay detected; one pole is occluded for two windows.
    win = drive(12, step_m=1.5)
    rows = [(k, 9.0, 2.0) for k in range(12)] + [(k, 9.3, -2.0) for k in range(12) if k not in (5, 6)]
    det = detections(rows, win)
    tid = track_detections(det, win, PARAMS, VISIBLE)
    assert groups(tid) == {frozenset(range(12)), frozenset(range(12, 22))}


def test_a_missed_window_continues_the_track_and_max_misses_ends_it():
    win = drive(9, step_m=0.5)
    rows = [(k, 8.0, 1.0) for k in range(9) if k != 4]
    det = detections(rows, win)
    assert groups(track_detections(det, win, PARAMS, VISIBLE)) == {frozenset(range(8))}
    # One miss ends it: two fragments, joined by the merge pass (same place, never seen together) ...
    strict = dataclasses.replace(PARAMS, max_misses=1)
    assert groups(track_detections(det, win, strict, VISIBLE)) == {frozenset(range(8))}
    # ... and kept apart without it.
    no_merge = dataclasses.replace(strict, merge_distance=0.0)
    assert groups(track_detections(det, win, no_merge, VISIBLE)) == {frozenset(range(4)), frozenset(range(4, 8))}


def test_a_pole_out_of_sight_is_not_missed():
    # The sensor drives 60 m away and comes back; out of range there is nothing to miss.
    x = np.concatenate([np.arange(0, 60, 3.0), np.arange(60, -1, -3.0)])
    win = pd.DataFrame({"utime": np.arange(len(x), dtype=np.int64), "sensor_x": x, "sensor_y": 0.0})
    near = np.flatnonzero(np.hypot(x - 5.0, 2.0) <= VISIBLE)
    det = detections([(int(k), 5.0, 2.0) for k in near], win)
    strict = dataclasses.replace(PARAMS, max_misses=1, merge_distance=0.0)
    assert groups(track_detections(det, win, strict, VISIBLE)) == {frozenset(range(len(near)))}


def test_a_spurious_detection_and_a_twice_seen_pole_make_no_track():
    win = drive(6)
    rows = [(k, 10.0, 3.0) for k in range(6)] + [(2, 4.0, -6.0)] + [(k, 20.0, 5.0) for k in (3, 4)]
    det = detections(rows, win)
    tid = track_detections(det, win, PARAMS, VISIBLE)
    assert tid.tolist() == [0] * 6 + [-1, -1, -1]


def test_gate_grows_with_range():
    # A 0.9 m jump is outside the gate at 10 m (0.7 m) but inside it at 25 m (1.0 m).
    for dist, joined in ((10.0, False), (25.0, True)):
        win = drive(6, step_m=0.0)
        rows = [(k, dist, 0.0) for k in range(3)] + [(k, dist, 0.9) for k in range(3, 6)]
        tid = track_detections(detections(rows, win), win, dataclasses.replace(PARAMS, merge_distance=0.0), VISIBLE)
        assert (len(groups(tid)) == 1) is joined


def test_poles_seen_together_are_never_merged():
    win = drive(5, step_m=0.0)
    rows = [(k, 10.0, 0.0) for k in range(5)] + [(k, 10.2, 0.0) for k in range(5)]
    tid = track_detections(detections(rows, win), win, PARAMS, VISIBLE)
    assert groups(tid) == {frozenset(range(5)), frozenset(range(5, 10))}


def test_merge_joins_nearest_fragments_first():
    step = np.array([0, 1, 2, 3])
    xy = np.array([[0.0, 0.0], [0.25, 0.0], [0.1, 0.0], [5.0, 5.0]])
    # Fragment 0 (rows 0 and 2, centre 0.05) and fragment 1 (0.25) are 0.2 m apart.
    fragment = np.array([0, 1, 0, 2])
    merged = merge_fragments(fragment, step, xy, np.ones(4), 0.3)
    assert merged.tolist() == [0, 0, 0, 2]
    clash = merge_fragments(fragment, np.array([0, 0, 2, 3]), xy, np.ones(4), 0.3)
    assert clash.tolist() == [0, 1, 0, 2]


def test_track_position_is_range_weighted_and_summarised():
    win = pd.DataFrame({"utime": np.arange(3, dtype=np.int64), "sensor_x": [0.0, 6.0, 8.0], "sensor_y": 0.0})
    det = detections([(0, 10.0, 0.0), (1, 10.2, 0.0), (2, 10.1, 0.1)], win)
    det["z_min"], det["z_max"], det["radius"] = [0.1, -0.2, 0.0], [2.0, 3.5, 3.0], [0.1, 0.2, 0.12]
    tid = track_detections(det, win, PARAMS, VISIBLE)
    tracks = summarise_tracks(det, tid, PARAMS.weight_min_range)
    w = 1 / np.maximum(det["range"].to_numpy(), PARAMS.weight_min_range) ** 2
    assert list(tracks.columns) == TRACK_COLUMNS
    row = tracks.iloc[0]
    assert row["x"] == pytest.approx(np.sum(w * det["x"]) / w.sum())
    assert row["y"] == pytest.approx(np.sum(w * det["y"]) / w.sum())
    assert (row["z_min"], row["z_max"], row["radius"], row["n_detections"]) == (-0.2, 3.5, 0.12, 3)
    assert (row["first_utime"], row["last_utime"]) == (0, 2)


# --------------------------------------------------------------------------- observation cut


def test_cut_counts_each_return_once_in_the_nearest_cylinder_that_holds_it(tmp_path):
    def ring(c, r, n, z):
        angle = np.arange(n) * 2 * np.pi / n
        return np.column_stack([c[0] + r * np.cos(angle), c[1] + r * np.sin(angle), np.full(n, z)])

    world = np.vstack(
        [
            ring((5.0, 0.0), 0.2, 12, 1.0),  # pole A
            ring((5.45, 0.0), 0.15, 8, 1.0),  # pole B, its cylinder overlapping A's
            [[5.22, 0.0, 1.0]],  # in both cylinders, nearer A
            [[5.0, 0.0, 4.0]],  # above A's z range
            [[5.0, 0.45, 1.0]],  # beside A, outside its cylinder
            [[1.0, 0.05, 1.0]],  # on pole C but within 2.5 m of the sensor: the robot
            [[40.0, 0.0, 1.0]],
            rng_ground(300),
        ]
    )
    # Level pose at the origin: body = (x, -y, -z) of W.
    path = tmp_path / "scan.bin"
    write_scan(path, world * [1, -1, -1], np.zeros(len(world), int), np.zeros(len(world), int))
    cylinders = np.array([[5.0, 0.0, 0.3, -0.5, 3.0], [5.45, 0.0, 0.25, -0.5, 3.0], [1.0, 0.0, 0.3, -0.5, 3.0]])
    task = CutTask(str(path), FLIP_B_U, np.zeros(3), np.array([10, 11, 12]), cylinders, 2.5)
    ids, counts, readable = cut_scan(task)
    assert readable and ids.tolist() == [10, 11] and counts.tolist() == [13, 8]
    path.write_bytes(b"\x00" * 7)
    assert cut_scan(task)[2] is False


def rng_ground(n: int) -> np.ndarray:
    """Ground returns around the sensor, below every cylinder's z range."""
    xy = np.random.default_rng(0).uniform(-20, 20, (n, 2))
    return np.column_stack([xy, np.full(n, -1.0)])


# --------------------------------------------------------------------------- properties


@st.composite
def scenes(draw):
    """Well-separated poles along a drive, noisy detections with drops, a few spurious ones."""
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    n_poles, n_windows = draw(st.integers(1, 12)), draw(st.integers(3, 25))
    win = drive(n_windows, step_m=draw(st.floats(0.5, 3.0)))
    poles = np.column_stack([np.arange(n_poles) * 4.0 + rng.uniform(-1, 1, n_poles), rng.choice([-4.0, 4.0], n_poles)])
    rows, truth = [], []
    for k in range(n_windows):
        seen = (rng.random(n_poles) < 0.8) & (
            np.hypot(*(poles - win.loc[k, ["sensor_x", "sensor_y"]].to_numpy(float)).T) <= VISIBLE
        )
        for p in np.flatnonzero(seen):
            rows.append((k, *(poles[p] + rng.normal(0, 0.03, 2))))
            truth.append(p)
        if rng.random() < 0.2:
            rows.append((k, *rng.uniform([-10, 10], [60, 20])))
            truth.append(-1)
    return win, detections(rows, win), np.array(truth, dtype=np.int64), seed


@settings(max_examples=40, deadline=None)
@given(scenes())
def test_permuting_and_relabelling_detections_within_a_step_changes_nothing(scene):
    win, det, _, seed = scene
    tid = track_detections(det, win, PARAMS, VISIBLE)
    rng = np.random.default_rng(seed + 1)
    # Shuffle rows (det_id goes with its row, then is relabelled), keep windows in time order.
    order = np.lexsort((rng.random(len(det)), det["utime"].to_numpy()))
    shuffled = det.iloc[order].reset_index(drop=True).assign(det_id=rng.permutation(len(det)))
    tid_shuffled = track_detections(shuffled, win, PARAMS, VISIBLE)
    back = np.empty_like(tid_shuffled)
    back[order] = tid_shuffled
    assert back.tolist() == tid.tolist()


@settings(max_examples=40, deadline=None)
@given(scenes())
def test_separated_poles_are_tracked_purely_and_completely(scene):
    win, det, truth, _ = scene
    tid = track_detections(det, win, PARAMS, VISIBLE)
    scores = score_tracks(truth, tid, det["utime"].to_numpy())
    if scores["tracks"]:
        assert scores["purity"] == 1.0
    assert scores["id_switches"] == 0 and scores["fragmentation"] == 0
    # A pole seen at least min_hits times is exactly one track.
    for pole in np.unique(truth[truth >= 0]):
        ids = set(tid[truth == pole].tolist())
        if (truth == pole).sum() >= PARAMS.min_hits:
            assert len(ids) == 1 and -1 not in ids


# --------------------------------------------------------------------------- scores, landmarks


def test_scores_count_impurity_incompleteness_switches_and_fragments():
    labels = np.array([1, 1, 1, 1, 2, 2, 2, -1, 2])
    track = np.array([0, 0, 1, 1, 2, 2, 2, 2, -1])
    utime = np.array([0, 1, 2, 3, 0, 1, 2, 3, 4])
    s = score_tracks(labels, track, utime)
    assert s["purity"] == pytest.approx(7 / 8)  # track 2 holds a non-pole detection
    assert s["completeness"] == pytest.approx((2 + 3) / 8)  # pole 1: 2 of 4; pole 2: 3 of 4
    assert (s["id_switches"], s["fragmentation"], s["fragmented_poles"]) == (1, 1, 1)
    assert (s["tracks"], s["false_tracks"]) == (3, 0)


def test_true_pole_is_the_nearest_within_the_radius():
    poles = pd.DataFrame({"pole_id": [7, 9], "x": [0.0, 3.0], "y": [0.0, 0.0]})
    labels = true_pole_of(np.array([[0.2, 0.0], [2.1, 0.0], [1.4, 0.0], [9.0, 9.0]]), poles, 1.0)
    assert labels.tolist() == [7, 9, -1, -1]


def test_landmarks_are_mutual_nearest_within_the_radius():
    a = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    b = np.array([[0.3, 0.0], [0.5, 0.0], [21.5, 0.0]])
    i, j = mutual_nearest(a, b, 1.0)
    assert list(zip(i.tolist(), j.tolist())) == [(0, 0)]  # b[1]'s nearest is a[0], but a[0]'s is b[0]
    train = pd.DataFrame({"track_id": [0, 1, 2], "x": a[:, 0], "y": a[:, 1], "gt_pole_id": [5, 6, 7]})
    test = pd.DataFrame({"track_id": [3, 4, 5], "x": b[:, 0], "y": b[:, 1], "gt_pole_id": [5, 8, 7]})
    lm, matches = match_landmarks(train, {"2012-08-04": test}, 2.0)
    assert lm[["train_track_id", "test_sessions", "gt_pole_id"]].values.tolist() == [[0, 1, 5], [2, 1, 7]]
    assert matches[["landmark_id", "session", "test_track_id"]].values.tolist() == [
        [0, "2012-08-04", 3],
        [1, "2012-08-04", 5],
    ]
    assert matches["distance"].tolist() == pytest.approx([0.3, 1.5])
    # One test session: the position is (train + test) / 2 to the last bit, as the two-session study had it.
    assert lm["x"].tolist() == [(a[0, 0] + b[0, 0]) / 2, (a[2, 0] + b[2, 0]) / 2]


def test_a_landmark_matched_in_one_test_session_only_has_a_match_there_only():
    train = pd.DataFrame({"track_id": [0, 1, 2], "x": [0.0, 10.0, 20.0], "y": [0.0, 0.0, 0.0], "gt_pole_id": [5, 6, 7]})
    january = pd.DataFrame({"track_id": [3, 4], "x": [0.2, 20.4], "y": [0.0, 0.0], "gt_pole_id": [5, 9]})
    august = pd.DataFrame({"track_id": [5], "x": [10.6], "y": [0.0], "gt_pole_id": [6]})
    lm, matches = match_landmarks(train, {"2012-01-15": january, "2012-08-04": august}, 1.0)
    # Every training track is matched somewhere: three landmarks, numbered in training-track order.
    assert lm["train_track_id"].tolist() == [0, 1, 2] and lm["test_sessions"].tolist() == [1, 1, 1]
    assert matches[["landmark_id", "session", "test_track_id"]].values.tolist() == [
        [0, "2012-01-15", 3],
        [1, "2012-08-04", 5],
        [2, "2012-01-15", 4],
    ]
    assert lm["x"].tolist() == pytest.approx([0.1, 10.3, 20.2])
    # Landmark 2's January track is another true pole (9): not one pole, so -1.
    assert lm["gt_pole_id"].tolist() == [5, 6, -1]
    assert landmark_of_track(lm, matches) == {0: 0, 1: 1, 2: 2, 3: 0, 4: 2, 5: 1}


def test_a_landmark_matched_in_every_test_session_is_at_the_mean_of_its_tracks():
    train = pd.DataFrame({"track_id": [0], "x": [0.0], "y": [0.0]})
    tests = {d: pd.DataFrame({"track_id": [k + 1], "x": [0.3 * (k + 1)], "y": [0.0]}) for k, d in enumerate("abc")}
    lm, matches = match_landmarks(train, tests, 1.0)
    assert lm["test_sessions"].tolist() == [3] and matches["session"].tolist() == ["a", "b", "c"]
    assert lm["x"].tolist() == pytest.approx([(0.0 + 0.3 + 0.6 + 0.9) / 4])
    assert "gt_pole_id" not in lm.columns


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("track.gate_base", 0.0, "track.gate_base"),
        ("track.min_hits", 0, "track.min_hits"),
        ("track.merge_distance", -1.0, "track.merge_distance"),
        ("track.weight_min_range", 0.0, "track.weight_min_range"),
    ],
)
def test_invalid_parameters_name_the_parameter(key, value, message):
    with pytest.raises(ConfigError, match=message):
        load_config("quick", overrides={key: value})


# --------------------------------------------------------------------------- the dataset's scans


def _route(steps: list[float], heading: float = 0.3) -> pd.DataFrame:
    travelled = np.concatenate([[0.0], np.cumsum(steps)])
    return pd.DataFrame({"x": np.cos(heading) * travelled, "y": np.sin(heading) * travelled})


def _dataset_scans_by_loop(steps: list[float], spacing: float) -> list[bool]:
    keep, travelled, last = [True], 0.0, 0
    for step in steps:
        travelled += step
        crossed = int(np.floor(travelled / spacing))
        keep.append(crossed != last)
        last = crossed
    return keep


def test_dataset_scans_keep_the_first_scan_past_each_multiple_of_the_spacing():
    scans = _route([1.0, 1.2, 0.0, 0.0, 1.5, 0.4, 3.0])  # travelled 0, 1, 2.2, 2.2, 2.2, 3.7, 4.1, 7.1
    assert dataset_scans(scans, 2.0).tolist() == [True, False, True, False, False, False, True, True]
    assert dataset_scans(scans, 0.0).all() and dataset_scans(scans.iloc[:1], 2.0).tolist() == [True]


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.one_of(st.just(0.0), st.floats(0.01, 5.0)), min_size=1, max_size=60),
    st.floats(0.05, 4.0),
)
def test_dataset_scans_equal_an_explicit_loop_and_a_stopped_robot_adds_none(steps, spacing):
    scans = _route(steps)
    keep = dataset_scans(scans, spacing)
    # floor on the vectorised cumsum and on the loop's running sum agree but for a sum landing
    # within rounding of a multiple; those draws say nothing about the rule
    travelled = np.concatenate([[0.0], np.cumsum(steps)]) / spacing
    if np.any(np.abs(travelled - np.round(travelled)) < 1e-9):
        return
    assert keep.tolist() == _dataset_scans_by_loop(steps, spacing)
    assert not keep[1:][np.asarray(steps) == 0.0].any()  # no travel, no new view
    assert keep.sum() == len(np.unique(np.floor(travelled)))  # one scan per multiple crossed


def test_session_dataset_scans_thin_each_session_in_time_order():
    a, b = _route([1.0] * 5), _route([3.0] * 3)
    scans = pd.concat(
        [a.assign(session="a", utime=np.arange(6)), b.assign(session="b", utime=np.arange(4))], ignore_index=True
    )
    shuffled = scans.iloc[[9, 0, 5, 1, 8, 2, 7, 3, 6, 4]]
    kept = session_dataset_scans(shuffled, 2.0)
    assert sorted(zip(kept["session"], kept["utime"])) == [
        ("a", 0),
        ("a", 2),
        ("a", 4),
        ("b", 0),
        ("b", 1),
        ("b", 2),
        ("b", 3),
    ]
    assert session_dataset_scans(shuffled, 0.0) is shuffled


def test_view_spacing_must_not_be_negative():
    with pytest.raises(ConfigError, match="track.view_spacing_m"):
        load_config("quick", overrides={"track.view_spacing_m": -1.0})


# --------------------------------------------------------------------------- the stage on bad input


@pytest.fixture
def decoded(tmp_path, nclt_root):
    """Two fixture sessions (random points, no poles) decoded and detected."""
    cfg = load_config(
        "nclt", overrides={"data.root": str(nclt_root), "output_root": str(tmp_path / "runs"), "workers": 1}
    )
    run = Run.create(cfg)
    run_stage(stages.DECODE, run, progress=False, figures=False)
    run_stage(stages.DETECT, run, progress=False, figures=False)
    return run.config, run


def _assert_schema(run: Run) -> None:
    tracks, landmarks, obs = catalog.tracks(run), catalog.landmarks(run), catalog.observations(run)
    assert list(tracks.columns)[: len(TRACK_COLUMNS)] == TRACK_COLUMNS
    assert list(landmarks.columns)[:5] == ["landmark_id", "x", "y", "train_track_id", "test_sessions"]
    matches = catalog.landmark_matches(run)
    assert list(matches.columns) == ["landmark_id", "session", "test_track_id", "distance"]
    assert list(obs.columns) == OBS_COLUMNS
    assert obs["utime"].dtype == np.int64 and obs["n_points"].dtype == np.int64 and obs["is_spl"].dtype == bool
    assert tracks["track_id"].dtype == np.int64 and landmarks["train_track_id"].dtype == np.int64


def test_sessions_without_detections_give_a_warning_and_empty_tables(decoded):
    cfg, run = decoded
    write_parquet(run.path(stages.DETECT, "detections.parquet"), empty_detections())
    run.invalidate(stages.DETECT)  # detections written by hand: a folder without a record, not 02's outputs
    with pytest.warns(StageWarning) as record:
        result = run_stage(stages.TRACK, run, progress=False, figures=False)
    text = " ".join(str(w.message) for w in record)
    assert "session 2012-05-26 has no detections" in text and "no common landmark" in text
    assert result.counts["landmarks"] == 0 and result.counts["warnings"]
    _assert_schema(run)
    assert len(catalog.observations(run)) == 0
    # Reusing the stage repeats its warnings (a notebook re-run still says why it is empty).
    with pytest.warns(StageWarning) as again:
        assert run_stage(stages.TRACK, run, progress=False, figures=False).reused
    assert [str(w.message) for w in again] == [str(w.message) for w in record]


def test_sessions_without_a_common_landmark_give_observations_with_landmark_minus_one(decoded):
    cfg, run = decoded
    scans = catalog.scans(run)
    rows = []
    for date, (x, y) in zip(cfg.data.sessions, [(3.0, 4.0), (-3.0, -4.0)]):
        for utime in scans.loc[scans["session"] == date, "utime"]:
            # A wide cylinder, so the fixture's sparse random points fall into it.
            rows.append(
                {
                    "session": date,
                    "utime": utime,
                    "x": x,
                    "y": y,
                    "z_min": -20.0,
                    "z_max": 20.0,
                    "radius": 3.0,
                    "n_points": 10,
                    "range": 5.0,
                    "score": 1.0,
                }
            )
    det = pd.DataFrame(rows).assign(det_id=lambda f: f.groupby("session").cumcount())[DETECTION_COLUMNS]
    write_parquet(run.path(stages.DETECT, "detections.parquet"), det)
    run.invalidate(stages.DETECT)  # detections written by hand: a folder without a record, not 02's outputs
    with pytest.warns(StageWarning, match="no common landmark"):
        result = run_stage(stages.TRACK, run, force=True, progress=False, figures=False)
    _assert_schema(run)
    tracks, obs = catalog.tracks(run), catalog.observations(run)
    assert tracks["session"].tolist() == cfg.data.sessions and tracks["track_id"].tolist() == [0, 1]
    assert len(obs) > 0 and (obs["landmark_id"] == -1).all()
    assert obs["obs_id"].tolist() == list(range(len(obs)))
    assert (obs["is_spl"] == (obs["n_points"] < cfg.track.spl_max_points)).all()
    # Sorted by session (config order), then utime: a later stage decodes each scan once.
    key = list(zip(obs["session"].map(cfg.data.sessions.index), obs["utime"]))
    assert key == sorted(key)
    assert result.counts["landmarks"] == 0


def test_missing_upstream_stage_names_the_file_and_the_command(tmp_path):
    cfg = load_config("quick", overrides={"output_root": str(tmp_path / "runs")})
    with pytest.raises(MissingInputError, match=r"scans.parquet does not exist: run `spl decode`"):
        run_stage(stages.TRACK, Run.create(cfg), progress=False, figures=False)
