"""06_range_analysis: the protocol's draws, Recall@K, bootstrap intervals and the stage."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spl import catalog, stages
from spl.artifacts import Run, write_parquet
from spl.config import load_config
from spl.evaluate import protocol
from spl.evaluate.tables import paper_style
from spl.pipeline import run_stage


def observations(n_landmarks=30, per_track=6, seed=0):
    """Both sessions' observations of n common landmarks plus one track seen only in training."""
    rng = np.random.default_rng(seed)
    rows = []
    for session, offset in (("2012-05-26", 0), ("2012-08-04", 1000)):
        for lm in range(n_landmarks + 1):
            for k in range(per_track):
                n_points = int(rng.integers(1, 40))
                rows.append(
                    {
                        "session": session,
                        "utime": k,
                        "track_id": offset + lm,
                        "landmark_id": lm if lm < n_landmarks else -1,
                        "range": float(rng.uniform(2, 30)),
                        "n_points": n_points,
                        "is_spl": n_points < 10,
                    }
                )
    obs = pd.DataFrame(rows)
    obs.insert(0, "obs_id", np.arange(len(obs)))
    return obs


def test_draw_invariants_and_determinism():
    obs = observations()
    db, q = protocol.draw(obs, "2012-05-26", "2012-08-04", seed=3)
    assert db["landmark_id"].is_unique and sorted(db["landmark_id"]) == list(range(30))
    assert set(db["obs_id"]).isdisjoint(q["obs_id"])
    picked = obs.set_index("obs_id").loc[q["obs_id"]]
    assert (picked["session"] == "2012-08-04").all() and picked["is_spl"].all()
    no_spl = obs[(obs.session == "2012-08-04") & (obs.landmark_id >= 0)].groupby("landmark_id")["is_spl"].any()
    assert set(q["landmark_id"]) == set(no_spl.index[no_spl])  # a landmark without SPL has no query
    db2, q2 = protocol.draw(obs, "2012-05-26", "2012-08-04", seed=3)
    pd.testing.assert_frame_equal(db, db2)
    assert not protocol.draw(obs, "2012-05-26", "2012-08-04", seed=4)[0]["obs_id"].equals(db["obs_id"])


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 20), st.integers(2, 30), st.integers(0, 2**16))
def test_recall_matches_brute_force(n_query, n_db, seed):
    rng = np.random.default_rng(seed)
    db = rng.normal(size=(n_db, 8))
    db /= np.linalg.norm(db, axis=1, keepdims=True)
    truth = rng.integers(0, n_db, n_query)
    queries = db[truth] + rng.normal(scale=0.8, size=(n_query, 8))
    queries /= np.linalg.norm(queries, axis=1, keepdims=True)
    ranks = protocol.correct_ranks(queries, db, truth + 100, np.arange(n_db) + 100)
    for k in (1, 5, 10):
        hits = [truth[i] in np.argsort(-(db @ queries[i]), kind="stable")[:k] for i in range(n_query)]
        assert protocol.recall_at(ranks, [k])[0] == pytest.approx(100 * np.mean(hits))


def test_ties_count_against_the_query():
    db = np.eye(4)
    empty = np.zeros((1, 4))  # an empty image is equally (un)like everything
    assert protocol.correct_ranks(empty, db, np.array([2]), np.arange(4)).tolist() == [3]


def test_bootstrap_interval_contains_the_estimate_and_narrows():
    rng = np.random.default_rng(0)
    widths = []
    for n in (40, 400):
        ranks = rng.integers(0, 20, n)
        low, high = protocol.bootstrap_interval([ranks], [1, 5], 2000, 0.95)
        point = protocol.recall_at(ranks, [1, 5])
        assert (low <= point).all() and (point <= high).all()
        widths.append(high - low)
    assert (widths[1] < widths[0]).all()


def test_range_bins_are_closed_on_the_right():
    labels = protocol.range_bins(np.array([0.5, 5.0, 5.01, 10.0, 10.5]), [5.0, 10.0])
    assert labels.tolist() == ["<= 5 m", "<= 5 m", "(5, 10] m", "(5, 10] m", "> 10 m"]


def test_stage_writes_tables_for_every_method(tmp_path):
    obs = observations()
    cfg = load_config(
        "quick",
        overrides={
            "output_root": str(tmp_path),
            "evaluate.n_seeds": 3,
            "evaluate.bootstrap": 200,
            "train.methods": ["cl", "raw"],
        },
    )
    run = Run.create(cfg)
    run.stage_dir(stages.TRACK)
    write_parquet(run.path(stages.TRACK, "observations.parquet"), obs)
    rng = np.random.default_rng(1)
    # Images: a per-landmark pattern, so raw retrieval beats chance; cl: perfect embeddings.
    patterns = rng.integers(0, 2, (31, 80, 360)).astype(np.uint8) * 200
    lm = np.where(obs["landmark_id"] >= 0, obs["landmark_id"], 30)
    run.stage_dir(stages.POLE_IMAGE)
    np.save(run.path(stages.POLE_IMAGE, "images.npy"), patterns[lm])
    onehot = np.eye(31, dtype=np.float32)[lm]
    run.path(stages.TRAIN, "cl/embeddings.npy").parent.mkdir(parents=True)
    np.save(run.path(stages.TRAIN, "cl/embeddings.npy"), onehot)
    result = run_stage(stages.EVALUATE, run, progress=False)
    assert result.counts["methods"] == ["cl", "raw"] and result.counts["landmarks"] == 30
    tables = catalog.recall_tables(run)
    overall = tables["recall_overall"].set_index("method")
    assert overall.loc["cl", "R@1"] == 100.0 and overall.loc["cl", "seeds"] == 3
    assert overall.loc["raw", "R@1"] == 100.0  # identical patterns per landmark
    by_range = tables["recall_by_range"]
    assert list(by_range["range_bin"].unique()) == ["<= 5 m", "(5, 10] m", "> 10 m"]
    assert by_range.groupby("method")["n_query"].sum().round(6).eq(overall["n_query"].round(6)).all()
    _, queries = catalog.draws(run)
    assert sorted(queries["seed"].unique()) == [0, 1, 2]
    styled = paper_style(tables["recall_overall"])
    assert {"ours", "paper (NCLT)"} <= set(styled["data"])
