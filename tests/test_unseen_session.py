"""`train.session`: the encoders train on one session's tracks, the database is drawn
from another and queries come from a third, so no database landmark is a training class."""

from __future__ import annotations

import importlib

import numpy as np
import pandas as pd
import pytest

from spl import stages
from spl.config import load_config
from spl.errors import ConfigError
from spl.retrieval import protocol
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.pipeline import cache_key, run_stage
from spl.stages.train.stage import training_inputs
from tests.test_evaluate import _small_study
from tests.test_region_split import SESSION, route_session

ENCODER, DATABASE, QUERIES = "2012-01-15", SESSION, "2012-08-04"
THREE = {"data.sessions": [ENCODER, DATABASE, QUERIES], "data.train_session": DATABASE}


def three_sessions():
    """The same route seen in three sessions, track ids unique over the sessions (as 03 writes them)."""
    frames = []
    for k, session in enumerate((ENCODER, DATABASE, QUERIES)):
        obs = route_session(seed=k)
        shifted = dict(track_id=obs["track_id"] + 1000 * k, obs_id=obs["obs_id"] + 10**6 * k)
        frames.append(obs.assign(session=session, **shifted))
    return pd.concat(frames, ignore_index=True)


def test_the_encoders_train_and_validate_on_their_own_session_only():
    obs = three_sessions()
    config = load_config("quick", overrides={**THREE, "train.session": ENCODER})
    config.validate()
    split, ts, validation = training_inputs(obs, config)
    own = set(obs.loc[obs["session"] == ENCODER, "track_id"])
    assert set(split["track_id"]) == own
    assert set(obs.iloc[ts.rows]["session"]) == {ENCODER}
    assert set(obs.iloc[np.concatenate([validation.db_rows, validation.query_rows])]["session"]) == {ENCODER}
    assert config.test_sessions == [QUERIES]  # the encoders' session is queried by nothing
    default = load_config("quick", overrides=THREE)
    assert default.encoder_session == DATABASE and not default.unseen_session
    assert default.test_sessions == [ENCODER, QUERIES]
    _, ts_default, _ = training_inputs(obs, default)
    assert set(obs.iloc[ts_default.rows]["session"]) == {DATABASE}


def test_train_session_is_checked_against_the_sessions():
    with pytest.raises(ConfigError, match="train.session '2011-01-01' is not one of data.sessions"):
        load_config("quick", overrides={**THREE, "train.session": "2011-01-01"}).validate()
    with pytest.raises(ConfigError, match="leaves no test session"):  # two sessions: nothing left to query
        load_config("quick", overrides={"train.session": "2012-08-04"}).validate()
    load_config("quick", overrides={**THREE, "train.session": DATABASE}).validate()  # = the default


def test_every_landmark_is_of_the_unseen_session_group():
    landmarks = pd.DataFrame({"landmark_id": [0, 1, 2], "train_track_id": [5, 6, 7]})
    split = pd.DataFrame({"track_id": [5, 6], "role": ["train", "unseen"]})
    assert protocol.landmark_groups(landmarks, split) == {0: "seen", 1: "unseen", 2: "too_few_views"}
    assert set(protocol.landmark_groups(landmarks, split, unseen_session=True).values()) == {"unseen_session"}


def test_the_encoders_session_enters_every_stage_key(tmp_path):
    settings = {**THREE, "output_root": str(tmp_path)}
    base = Run.create(load_config("quick", overrides=settings))
    other = Run.create(load_config("quick", overrides={**settings, "run_id": "b", "train.session": ENCODER}))
    for stage in (stages.TRACK, stages.EVALUATE):  # 03: which sessions are test sessions; 06: the groups
        module = importlib.import_module(stage.module)
        assert cache_key(stage, base, module) != cache_key(stage, other, module)


def test_06_reports_every_landmark_as_unseen_session(tmp_path):
    run = _small_study(tmp_path, **THREE, **{"train.session": ENCODER})
    run_stage(stages.EVALUATE, run, progress=False, figures=False)
    overall = catalog.recall_tables(run)["recall_overall"]
    main = overall[(overall["database"] == 0) & (overall["method"] == "cl") & (overall["range_bin"] == "all")]
    n = main.set_index("landmarks")["n_query"]
    assert set(n.index) == {"all", "unseen_session"}
    assert n["unseen_session"] == pytest.approx(n["all"]) and n["all"] > 0
    paired = catalog.recall_tables(run)["recall_paired"]
    assert set(paired["landmarks"]) == {"all", "unseen_session"}


def test_the_settings_rows_are_cl_minus_sl_over_all_ranges_per_subset_and_are_drawn():
    from spl.stages.evaluate import summary
    from spl.stages.evaluate.figures import paired_by_setting

    rows = []
    for pair in (("cl", "sl"), ("cl", "raw")):
        for landmarks in ("all", "seen", "unseen", "validation"):
            for range_bin in ("all", "<= 10 m"):
                rows.append(
                    dict(method_a=pair[0], method_b=pair[1], database=0, landmarks=landmarks, range_bin=range_bin)
                )
    paired = pd.DataFrame(rows).assign(
        n_query=50.0, **{"diff_R@1": -2.0, "diff_R@1_ci_low": -4.0, "diff_R@1_ci_high": 1.0, "mcnemar_p_median": 0.2}
    )
    picked = summary.settings_rows(paired, 0, "track split")
    assert list(picked["landmarks"]) == ["all", "seen", "unseen"]  # validation is no setting; one range bin
    assert set(picked["method_b"]) == {"sl"} and set(picked["run"]) == {"track split"}
    assert list(picked["setting"]) == [summary.SETTING_NAMES[s] for s in ("all", "seen", "unseen")]
    fig = paired_by_setting(picked.assign(n_query=[50.0, 50.0, 5.0]))
    labels = [t.get_text() for t in fig.axes[0].get_yticklabels()]
    assert labels == [f"track split: {name}" for name in picked["setting"]]  # top to bottom, in row order
    assert "too few queries" in [t.get_text() for t in fig.axes[0].texts]  # 5 queries per draw: no point
