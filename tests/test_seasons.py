"""Twin seasons: per-session parameters, the winter session's bare trees, and the seasons profiles."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from spl import stages
from spl.config import load_config, twin_profile
from spl.config.twin import SEASON_DATES
from spl.datasets.nclt import NCLTSession
from spl.errors import ConfigError
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.pipeline import run_stage
from spl.twin import synth
from spl.twin.meshes import CLASS_ID
from spl.twin.route import select_path, session_pieces
from spl.twin.world import load_path, load_real_route
from spl.twin.writer import world_and_routes

WINTER, MAY = "2012-01-15", "2012-05-26"
PER_SESSION = {
    "foliage_scale",
    "foliage_density",
    "reverse_fraction",
    "lateral_offset_m",
    "pole_change_fraction",
    "car_density",
    "pedestrian_density",
    "session_route",
}


def tiny_seasons():
    """The seasons twin's per-session parameters on the quick stretch, one scan every ~3.6 m."""
    quick = twin_profile("quick")
    return dataclasses.replace(
        twin_profile("seasons"),
        path_start=quick.path_start,
        path_length=quick.path_length,
        scan_stride=30,
        session_route=[""],  # January's recorded route is 7.5 km (tested on its own below)
    )


def test_the_seasons_twin_differs_from_the_paper_twin_only_in_its_per_session_parameters():
    paper, seasons = twin_profile("paper").to_dict(), twin_profile("seasons").to_dict()
    changed = {k for k in paper if paper[k] != seasons[k]}
    assert changed <= PER_SESSION and "foliage_density" in changed
    assert len(seasons["foliage_density"]) == len(SEASON_DATES) and seasons["foliage_density"][0] == 0.0
    study = load_config("seasons")
    assert study.data.sessions == SEASON_DATES and study.train_session == MAY
    assert study.test_sessions == ["2012-01-15", "2012-08-04", "2012-11-16"]
    assert str(study.data_root) == "data/twin/seasons"


def _session_batches(world, session):
    return [{k: v for k, v in b.items()} for b in world.parts[session]]


def _same_batches(a, b) -> bool:
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        if x.keys() != y.keys():
            return False
        for key in x:
            if isinstance(x[key], np.ndarray):
                if not np.array_equal(x[key], y[key]):
                    return False
            elif x[key] != y[key]:
                return False
    return True


def test_sessions_with_equal_parameters_get_equal_scenes_and_the_winter_entries_alone_make_it_winter():
    """No per-date code: two sessions whose per-session entries are equal (and no cars or
    pedestrians, which are drawn anew each day) have identical mesh batches; giving the first
    the winter entries changes its crowns and bushes and nothing else."""
    twin = dataclasses.replace(
        tiny_seasons(),
        car_density=[0.0],
        pedestrian_density=[0.0],
        pole_change_fraction=[0.0],
        lateral_offset_m=[0.0],
        reverse_fraction=[0.0],
        foliage_scale=[0.9],
        foliage_density=[0.75],
    )
    world, _ = world_and_routes(twin, [WINTER, MAY], seed=3)
    assert _same_batches(_session_batches(world, WINTER), _session_batches(world, MAY))
    winter = dataclasses.replace(twin, foliage_scale=[0.6, 0.9], foliage_density=[0.0, 0.75])
    world_w, _ = world_and_routes(winter, [WINTER, MAY], seed=3)
    assert _same_batches(_session_batches(world_w, MAY), _session_batches(world, MAY))
    kinds = {}
    for a, b in zip(_session_batches(world_w, WINTER), _session_batches(world, WINTER)):
        kind = tuple(np.unique(a["cls"]).tolist())
        kinds[kind] = kinds.get(kind, True) and _same_batches([a], [b])
    changed = {c for c, same in kinds.items() if not same}
    assert changed == {(CLASS_ID["tree_crown"],), (CLASS_ID["bush"],)}
    crowns = [b for b in _session_batches(world_w, WINTER) if np.all(b["cls"] == CLASS_ID["tree_crown"])]
    assert crowns
    assert all(len(b["center"]) == 0 for b in crowns)  # bare: not even the core clump


AUGUST = "2012-08-04"


@pytest.fixture(scope="module")
def winter_and_may(tmp_path_factory):
    """January, May and August of the tiny seasons twin (~30 scans each)."""
    out = tmp_path_factory.mktemp("seasons") / "twin"
    synth(tiny_seasons(), out, [WINTER, MAY, AUGUST], seed=5, progress=False)
    return out


@pytest.fixture(scope="module")
def three_session_run(winter_and_may, tmp_path_factory):
    """01-03 on the three sessions, trained (matched) from May."""
    cfg = load_config(
        "quick",
        overrides={
            "data.root": str(winter_and_may),
            "data.sessions": [WINTER, MAY, AUGUST],
            "data.train_session": MAY,
            "twin": dataclasses.asdict(tiny_seasons()),
            "output_root": str(tmp_path_factory.mktemp("runs")),
            "workers": 1,
            "seed": 5,
        },
    )
    run = Run.create(cfg)
    for stage in (stages.DECODE, stages.DETECT, stages.TRACK):
        result = run_stage(stage, run, progress=False, figures=False)
    return run, result


def test_landmarks_are_may_tracks_matched_in_either_test_session(three_session_run):
    run, result = three_session_run
    tracks = catalog.tracks(run).set_index("track_id")
    landmarks, matches = catalog.landmarks(run), catalog.landmark_matches(run)
    obs = catalog.observations(run)
    assert (tracks.loc[landmarks["train_track_id"], "session"] == MAY).all()
    assert (tracks.loc[matches["test_track_id"], "session"].to_numpy() == matches["session"].to_numpy()).all()
    assert set(matches["session"]) == {WINTER, AUGUST}
    assert result.counts[WINTER]["landmarks_matched"] == (matches["session"] == WINTER).sum() > 5
    # Each landmark's observations come from May and from the test sessions that matched it, only.
    seen_in = obs[obs["landmark_id"] >= 0].groupby("landmark_id")["session"].agg(set)
    matched_in = matches.groupby("landmark_id")["session"].agg(set)
    for lm, sessions in seen_in.items():
        assert sessions <= {MAY} | matched_in[lm], lm
    only_one = matched_in[matched_in.map(len) == 1]
    assert len(only_one) > 0  # the pole changes and the bare winter make some landmarks one-session
    assert (landmarks.set_index("landmark_id").loc[matched_in.index, "test_sessions"] == matched_in.map(len)).all()


def test_the_winter_session_has_no_crown_returns_above_the_trunks(winter_and_may):
    classes = {}
    for date in (WINTER, MAY, AUGUST):
        session = NCLTSession(winter_and_may, date)
        labels = np.concatenate(
            [np.load(winter_and_may / date / "labels" / f"{s.utime}.npy")["class"] for s in session]
        )
        classes[date] = np.bincount(labels, minlength=max(CLASS_ID.values()) + 1)
    assert classes[WINTER][CLASS_ID["tree_crown"]] == 0
    assert classes[MAY][CLASS_ID["tree_crown"]] > 1000  # the May session is in leaf
    assert classes[WINTER][CLASS_ID["tree_trunk"]] > 0  # the trunks still stand


def test_each_session_drives_its_own_offset_and_reversed_part():
    twin = tiny_seasons()
    path = select_path(load_path(), twin)
    pieces = [session_pieces(path, twin, k) for k in range(4)]
    assert len(pieces[1]) == 1  # May: the path itself, forwards
    assert all(len(p) == 2 for k, p in enumerate(pieces) if k != 1)  # the others reverse a part
    lengths = [len(p[-1]) / sum(len(q) for q in p) for p in pieces]
    assert lengths[3] > lengths[2] > lengths[0]  # 60 %, 40 %, 25 % driven backwards
    offset = np.linalg.norm(pieces[2][0][:50] - pieces[1][0][:50], axis=1)
    assert offset == pytest.approx(0.6, abs=1e-6)


def test_the_january_session_drives_nclts_recorded_route_as_recorded():
    seasons = twin_profile("seasons")
    assert seasons.session_route == ["real:2012-01-15", ""]
    path = select_path(load_path(), seasons)
    recorded = load_real_route("real:2012-01-15")
    january = session_pieces(path, seasons, 0)
    assert len(january) == 1  # no reversed part, no offset
    driven = january[0]
    # the driven line follows the recorded positions as the shared path's follows its own (the 3 m
    # heading smoothing cuts corners: measured p99 0.51 m, max 1.19 m here; 0.46 and 1.20 m there)
    gap = cKDTree(driven).query(recorded)[0]
    assert np.median(gap) < 0.15 and np.percentile(gap, 99) < 0.6 and gap.max() < 1.5
    # 7,417 m driven of the 7,523 m between recorded positions: the smoothing drops their jitter
    assert np.linalg.norm(np.diff(driven, axis=0), axis=1).sum() == pytest.approx(7523, rel=0.02)
    # the other sessions drive the shared path as before
    shared = dataclasses.replace(seasons, session_route=[""])
    for k in (1, 2, 3):
        for a, b in zip(session_pieces(path, seasons, k), session_pieces(path, shared, k), strict=True):
            np.testing.assert_array_equal(a, b)
    with pytest.raises(ConfigError, match="session_route"):
        dataclasses.replace(seasons, session_route=["real:2013-01-10"]).validate()


def test_a_twin_written_before_session_routes_existed_is_still_recognised():
    from spl.twin import writer

    identity = writer._identity(twin_profile("paper"), ["2012-05-26", "2012-08-04"], 0)
    old = json.loads(json.dumps(identity))
    del old["twin"]["session_route"]
    assert writer._same(old, identity)
    assert not writer._same(old, writer._identity(twin_profile("seasons"), SEASON_DATES, 0))


def test_pole_changes_happen_at_each_session_and_none_twice():
    world, _ = world_and_routes(tiny_seasons(), SEASON_DATES, seed=3)
    presence = world.poles[[f"in_{d}" for d in SEASON_DATES]].to_numpy()
    n = len(presence)
    changes = np.abs(np.diff(presence.astype(int), axis=1)).sum(axis=1)
    assert changes.max() == 1  # a pole is removed or added once at most
    per_session = np.abs(np.diff(presence.astype(int), axis=1)).sum(axis=0)
    expected = [round(f * n) for f in twin_profile("seasons").pole_change_fraction[1:]]
    assert per_session.tolist() == expected


def test_a_twin_written_with_the_one_test_session_parameters_is_still_recognised():
    from spl.twin import writer

    identity = writer._identity(twin_profile("paper"), ["2012-05-26", "2012-08-04"], 0)
    old = json.loads(json.dumps(identity))
    for name, value in (("reverse_fraction", 0.4), ("lateral_offset_m", 0.6)):
        del old["twin"][name]
        old["twin"]["test_" + name] = value
    old["twin"].update(pole_change_fraction=0.04, car_density=4.0, pedestrian_density=3.0)
    assert writer._same(old, identity)
    old["twin"]["test_lateral_offset_m"] = 0.7  # another twin: refused, and the message says why
    assert not writer._same(old, identity)
    assert writer._differences(old, identity) == "twin.lateral_offset_m"


def test_an_older_runs_config_with_single_value_twin_fields_still_loads(tmp_path):
    old = tmp_path / "config.yaml"
    old.write_text(
        "profile: quick\ntwin:\n  test_reverse_fraction: 0.3\n  test_lateral_offset_m: 0.5\n"
        "  pole_change_fraction: 0.02\n  car_density: 2.0\n  pedestrian_density: 1.0\n"
    )
    twin = load_config(config_file=old).twin
    assert (twin.reverse_fraction, twin.lateral_offset_m, twin.pole_change_fraction) == (
        [0.0, 0.3],
        [0.0, 0.5],
        [0.0, 0.02],
    )
    assert (twin.car_density, twin.pedestrian_density) == ([2.0], [1.0])


def test_a_twin_field_added_since_takes_its_old_value_only_in_a_recorded_configuration(tmp_path):
    from spl.config import read_config
    from spl.config.twin import ADDED_FIELDS, TwinConfig

    default = TwinConfig().ground_loss_share
    assert default != ADDED_FIELDS["ground_loss_share"]  # the case that matters: the default changed since
    # an override (`--set`, a YAML file) sets what it names; every other field is today's default
    assert load_config("quick", overrides={"twin.max_scans": 3}).twin.ground_loss_share == default
    partial = tmp_path / "override.yaml"
    partial.write_text("twin:\n  range_noise_m: 0.04\n")
    assert load_config(config_file=partial).twin.ground_loss_share == default
    # a run's config.yaml written before the field existed: its twin had the old value
    recorded = tmp_path / "config.yaml"
    recorded.write_text("profile: quick\ntwin:\n  max_scans: 3\n")
    assert read_config(recorded).twin.ground_loss_share == ADDED_FIELDS["ground_loss_share"]
