"""06_range_analysis: the protocol's draws, Recall@K, bootstrap intervals and the stage."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spl import stages
from spl.config import load_config
from spl.retrieval import protocol
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.atomic import write_json, write_parquet
from spl.runs.pipeline import run_stage
from spl.stages.evaluate import summary
from spl.stages.evaluate.tables import paper_style


def observations(n_landmarks=30, per_track=6, seed=0):
    """Both sessions' observations of n common landmarks plus one track seen only in training."""
    ids = [*range(n_landmarks), -1]  # the last track is no landmark
    return _sessions({"2012-05-26": ids, "2012-08-04": ids}, per_track, seed)


def _sessions(landmarks_of: dict[str, list[int]], per_track: int, seed: int) -> pd.DataFrame:
    """`per_track` random observations of one track per (session, listed landmark id; -1: not a
    landmark, its track the list position), track ids offset by 1000 per session."""
    rng = np.random.default_rng(seed)
    rows = []
    for offset, (session, ids) in zip(range(0, 1000 * len(landmarks_of), 1000), landmarks_of.items()):
        for position, lm in enumerate(ids):
            for k in range(per_track):
                n_points = int(rng.integers(1, 40))
                rows.append(
                    {
                        "session": session,
                        "utime": k,
                        "track_id": offset + (lm if lm >= 0 else position),
                        "landmark_id": lm,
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
    db, q = _one_test(protocol.draw(obs, "2012-05-26", ["2012-08-04"], seed=3))
    assert db["landmark_id"].is_unique and sorted(db["landmark_id"]) == list(range(30))
    assert set(db["obs_id"]).isdisjoint(q["obs_id"])
    picked = obs.set_index("obs_id").loc[q["obs_id"]]
    assert (picked["session"] == "2012-08-04").all() and picked["is_spl"].all()
    no_spl = obs[(obs.session == "2012-08-04") & (obs.landmark_id >= 0)].groupby("landmark_id")["is_spl"].any()
    assert set(q["landmark_id"]) == set(no_spl.index[no_spl])  # a landmark without SPL has no query
    db2, q2 = _one_test(protocol.draw(obs, "2012-05-26", ["2012-08-04"], seed=3))
    pd.testing.assert_frame_equal(db, db2)
    assert not _one_test(protocol.draw(obs, "2012-05-26", ["2012-08-04"], seed=4))[0]["obs_id"].equals(db["obs_id"])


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


def test_interval_contains_the_estimate_and_narrows_with_more_queries():
    rng = np.random.default_rng(0)
    widths = []
    for n in (40, 400):
        frame = pd.DataFrame({"train_seed": 0, "seed": 0, "landmark_id": np.arange(n), "rank": rng.integers(0, 20, n)})
        row = summary.recall_row(frame, [1, 5], np.array([0]), np.array([0]), 2000, 0.95, seed=0)
        for k in (1, 5):
            assert row[f"R@{k}_ci_low"] <= row[f"R@{k}"] <= row[f"R@{k}_ci_high"]
            assert row[f"R@{k}"] == pytest.approx(100 * np.mean(frame["rank"] < k))
        widths.append(row["R@1_ci_high"] - row["R@1_ci_low"])
    assert widths[1] < widths[0]


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 40), st.integers(0, 2**16))
def test_a_database_of_size_n_holds_n_landmarks_with_each_query_landmark_once(size, seed):
    obs = observations(n_landmarks=30)
    db, q = _one_test(protocol.draw(obs, "2012-05-26", ["2012-08-04"], seed=seed, database_size=size))
    assert len(db) == min(size, 30) and db["landmark_id"].is_unique
    assert set(q["landmark_id"]) <= set(db["landmark_id"]) and q["landmark_id"].is_unique
    full_db, full_q = _one_test(protocol.draw(obs, "2012-05-26", ["2012-08-04"], seed=seed))
    assert len(q) == min(size, len(full_q))  # queried landmarks come first
    kept = full_db[full_db["landmark_id"].isin(db["landmark_id"])].reset_index(drop=True)
    pd.testing.assert_frame_equal(db, kept)  # the same observations: only the landmark set shrinks


def test_paired_table_of_a_method_against_itself_is_exactly_zero():
    rng = np.random.default_rng(2)
    rows = [
        {
            "method": m,
            "train_seed": s,
            "database": 0,
            "database_entries": 20,
            "seed": d,
            "landmark_id": lm,
            "landmarks": "seen" if lm % 2 else "unseen",
            "range_bin": "> 10 m",
            "rank": r,
        }
        for s in (0, 1)
        for d in (0, 1, 2)
        for lm in range(15)
        for r in [int(rng.integers(0, 20))]
        for m in ("cl", "copy")
    ]
    table = summary.paired_table(pd.DataFrame(rows), ["cl", "copy"], [1, 5], ["> 10 m"], 300, 0.95, seed=0)
    for column in ("diff_R@1", "diff_R@1_ci_low", "diff_R@1_ci_high", "diff_R@5", "diff_R@5_ci_high"):
        assert (table[column] == 0.0).all(), column
    assert (table["mcnemar_b"] == 0).all() and (table["mcnemar_p_max"] == 1.0).all()


def test_range_bins_are_closed_on_the_right():
    labels = protocol.range_bins(np.array([0.5, 5.0, 5.01, 10.0, 10.5]), [5.0, 10.0])
    assert labels.tolist() == ["<= 5 m", "<= 5 m", "(5, 10] m", "(5, 10] m", "> 10 m"]


def _small_study(tmp_path, patterns=None, **overrides) -> Run:
    """A run with 03's observations and landmarks, 04's images (one per-landmark pattern) and 05's
    split and embeddings (cl: perfect), as 06 reads them."""
    obs = observations()
    settings = {
        "output_root": str(tmp_path),
        "evaluate.n_seeds": 3,
        "evaluate.bootstrap": 200,
        "evaluate.extra_database_sizes": [10],
        "train.methods": ["cl", "raw"],
        "evaluate.baselines": ["fourier", "ringkey"],  # no scans here for fpfh (tested in test_baselines)
    }
    run = Run.create(load_config("quick", overrides={**settings, **overrides}))
    run.stage_dir(stages.TRACK)
    write_parquet(run.path(stages.TRACK, "observations.parquet"), obs)
    write_parquet(
        run.path(stages.TRACK, "landmarks.parquet"),
        pd.DataFrame(
            {
                "landmark_id": np.arange(30),
                "x": 0.0,
                "y": 0.0,
                "train_track_id": np.arange(30),
                "test_track_id": 1000 + np.arange(30),
            }
        ),
    )
    rng = np.random.default_rng(1)
    # Images: a per-landmark pattern, so raw retrieval beats chance; cl: perfect embeddings.
    patterns = rng.integers(0, 2, (31, 80, 360)).astype(np.uint8) * 200 if patterns is None else patterns
    lm = np.where(obs["landmark_id"] >= 0, obs["landmark_id"], 30)
    run.stage_dir(stages.POLE_IMAGE)
    np.save(run.path(stages.POLE_IMAGE, "images.npy"), patterns[lm])
    run.path(stages.TRAIN, "cl/seed0/embeddings.npy").parent.mkdir(parents=True)
    np.save(run.path(stages.TRAIN, "cl/seed0/embeddings.npy"), np.eye(31, dtype=np.float32)[lm])
    roles = np.where(np.arange(31) < 20, "train", "unseen")
    write_parquet(run.path(stages.TRAIN, "split.parquet"), pd.DataFrame({"track_id": np.arange(31), "role": roles}))
    write_json(run.path(stages.TRAIN, "raw/method.json"), {"method": "raw"})
    return run


def test_stage_writes_tables_for_every_method(tmp_path):
    run = _small_study(tmp_path)
    result = run_stage(stages.EVALUATE, run, progress=False, figures=False)
    assert result.counts["methods"] == ["cl", "raw", "fourier", "ringkey"] and result.counts["landmarks"] == 30
    tables = catalog.recall_tables(run)
    overall = tables["recall_overall"].set_index(["database", "landmarks", "method"])
    assert overall.loc[(0, "all", "cl"), "R@1"] == 100.0 and overall.loc[(0, "all", "cl"), "draws"] == 3
    assert overall.loc[(0, "all", "raw"), "R@1"] == 100.0  # identical patterns per landmark
    assert overall.loc[(0, "all", "fourier"), "R@1"] == 100.0
    # Half the cells lit in every pattern: every 4 x 6 block holds a return, so all ring keys are
    # equal and every entry ties with the right one (ties count against the query).
    assert overall.loc[(0, "all", "ringkey"), "R@1"] == 0.0
    assert overall.loc[(0, "all", "cl"), "chance_R@1"] == pytest.approx(100 / 30)
    assert overall.loc[(10, "all", "cl"), "database_entries"] == 10
    assert overall.loc[(10, "all", "cl"), "chance_R@1"] == pytest.approx(10.0)
    seen, unseen = overall.loc[(0, "seen", "cl"), "n_query"], overall.loc[(0, "unseen", "cl"), "n_query"]
    assert seen + unseen == pytest.approx(overall.loc[(0, "all", "cl"), "n_query"])
    by_range = summary.headline(tables["recall_by_range"], 0)
    assert set(by_range["range_bin"]) == {"all", "<= 5 m", "(5, 10] m", "> 10 m"}
    binned = by_range[by_range.range_bin != "all"]
    assert (
        binned.groupby("method")["n_query"]
        .sum()
        .round(6)
        .eq(summary.headline(tables["recall_overall"], 0).set_index("method")["n_query"].round(6))
        .all()
    )
    paired = tables["recall_paired"]
    first = paired.iloc[0]
    assert (first["method_a"], first["method_b"]) == ("cl", "raw") and first["diff_R@1"] == 0.0
    _, queries = catalog.draws(run)
    assert sorted(queries["seed"].unique()) == [0, 1, 2] and sorted(queries["database"].unique()) == [0, 10]
    styled = paper_style(summary.headline(tables["recall_overall"], 0))
    assert {"ours", "paper (NCLT)"} <= set(styled["data"])


def _sparse_patterns(seed: int, n: int = 31) -> np.ndarray:
    """Pole-Image-like patterns: a few percent of the cells lit, some rows and sectors empty."""
    rng = np.random.default_rng(seed)
    return ((rng.random((n, 80, 360)) < 0.02) * rng.integers(1, 256, (n, 80, 360))).astype(np.uint8)


def test_ranks_and_tables_do_not_depend_on_the_workers(tmp_path, monkeypatch):
    """06 ranks a draw's jobs in pool tasks: the same bytes from one process as from two."""
    from spl.stages.evaluate import stage

    monkeypatch.setattr(stage, "POOL_MIN_PAIRS", 0)  # a pool even for this small study
    outputs = {}
    for workers in (1, 2):
        run = _small_study(tmp_path / str(workers), _sparse_patterns(3), workers=workers)
        run_stage(stages.EVALUATE, run, progress=False, figures=False)
        folder = run.dir / stages.EVALUATE.name
        outputs[workers] = {p.name: p.read_bytes() for p in folder.iterdir() if p.suffix in (".csv", ".parquet")}
    assert outputs[1] == outputs[2] and "ranks.parquet" in outputs[1]


def test_row_descriptors_are_each_methods_descriptors_of_the_rows_asked(tmp_path):
    from spl.descriptors import fourier, ringkey
    from spl.descriptors.methods import RowDescriptors
    from spl.descriptors.raw import raw_embeddings
    from spl.runs import catalog

    run = _small_study(tmp_path, _sparse_patterns(4))
    rows = np.array([40, 3, 17, 3, 90, 41, 0])  # a row twice: kept once, in first-seen order
    described = RowDescriptors(run, rows)
    assert described.rows.tolist() == [40, 3, 17, 90, 41, 0]
    images = np.asarray(catalog.images(run))
    for asked in (described.rows, np.array([0, 90, 3]), np.array([17])):
        expected = {
            "cl": np.asarray(catalog.embeddings(run, "cl", 0))[asked],
            "fourier": fourier.describe(images[asked]).astype(np.float64),  # kept as it is compared
            "ringkey": ringkey.describe(images[asked], run.config.image.z_max),
        }
        for method, values in expected.items():
            got = described.get(method, asked)
            assert got.dtype == values.dtype
            np.testing.assert_array_equal(got, values)
        raw = described.get("raw", asked).toarray()
        np.testing.assert_array_equal(raw, raw_embeddings(images, asked).astype(np.float64))
    # all the rows in their order: the descriptors held, not a copy
    assert described.get("ringkey", described.rows) is described.get("ringkey", described.rows.copy())


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 9), batch=st.integers(1, 4))
def test_raw_sparse_holds_raw_embeddings_bits_and_compares_as_their_cosines(seed, n, batch):
    from spl.descriptors import raw as methods
    from spl.descriptors.raw import raw_embeddings

    images = _sparse_patterns(seed, n)
    if n > 1:
        images[1] = 0  # an empty image: the zero vector
    old, methods.RAW_BATCH = methods.RAW_BATCH, batch  # blocks cut anywhere
    try:
        sparse = methods.raw_sparse(images)
    finally:
        methods.RAW_BATCH = old
    dense = raw_embeddings(images, np.arange(n)).astype(np.float64)
    np.testing.assert_array_equal(sparse.toarray(), dense)
    # summed over the shared cells only, in another order than the dense product: ~1e-15, far below 1e-9
    np.testing.assert_allclose(methods.sparse_cosine(sparse, sparse), dense @ dense.T, rtol=0, atol=1e-13)
    assert methods.raw_sparse(images[:0]).shape == (0, 80 * 360)


def test_every_method_against_cl_reads_either_order_of_a_pair_and_says_too_few():
    from spl.stages.evaluate.tables import versus_style

    def recall(method, bin_, n, r1):
        row = {"method": method, "range_bin": bin_, "n_query": n}
        for k in (1, 5, 10):
            row.update({f"R@{k}": r1 * k, f"R@{k}_ci_low": r1 * k - 1, f"R@{k}_ci_high": r1 * k + 1})
        return row

    by_range = pd.DataFrame(
        [
            recall(m, b, n, r)
            for m, r in (("cl", 3.0), ("sl", 2.0), ("fpfh", 1.0))
            for b, n in (("all", 50), ("<= 5 m", 4), ("> 10 m", 46))
        ]
    )
    paired = pd.DataFrame(
        [
            {
                "method_a": "sl",
                "method_b": "cl",
                "range_bin": "all",
                "diff_R@1": -1.0,
                "diff_R@1_ci_low": -2.5,
                "diff_R@1_ci_high": 0.5,
            },
            {
                "method_a": "cl",
                "method_b": "fpfh",
                "range_bin": "all",
                "diff_R@1": 2.0,
                "diff_R@1_ci_low": 1.0,
                "diff_R@1_ci_high": 3.0,
            },
        ]
    )
    table = versus_style(by_range, paired).set_index("method")
    assert table.loc["SL", "CL - method, R@1"] == "+1.00 [-0.5, +2.5]"  # stored as SL - CL: sign and bounds flipped
    assert table.loc["FPFH", "CL - method, R@1"] == "+2.00 [+1.0, +3.0]"
    assert table.loc["CL", "CL - method, R@1"] == ""
    assert table.loc["CL", "R@1 <= 5 m"] == "too few (4.0)"
    assert table.loc["FPFH", "R@1 > 10 m"] == "1.00 [0.0, 2.0] (46.0)"
    assert table.loc["SL", "R@5"] == "10.00 [9.0, 11.0]"


def _one_test(drawn):
    """(database, queries) of a draw with one test session (2012-08-04)."""
    database, queries = drawn
    return database, queries["2012-08-04"]


# --------------------------------------------------------------------------- more than one test session

TRAIN, JANUARY, AUGUST = "2012-05-26", "2012-01-15", "2012-08-04"


def three_sessions(seed=0, per_track=6):
    """Training session: landmarks 0..29; January sees 0..19, August 10..29 (each its own tracks)."""
    return _sessions({TRAIN: list(range(30)), JANUARY: list(range(20)), AUGUST: list(range(10, 30))}, per_track, seed)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), size=st.sampled_from([0, 5, 25]))
def test_each_test_session_draws_its_own_queries_and_adding_one_changes_no_other(seed, size):
    obs = three_sessions(seed % 7)
    database, queries = protocol.draw(obs, TRAIN, [JANUARY, AUGUST], seed, size)
    by_obs = obs.set_index("obs_id")
    for session, q in queries.items():
        assert (by_obs.loc[q["obs_id"], "session"] == session).all()  # each query from its own session
        assert by_obs.loc[q["obs_id"], "is_spl"].all()
        assert set(q["landmark_id"]) <= set(database["landmark_id"])
    # A landmark matched in January only has queries there only (and one matched in August only, there).
    assert set(queries[JANUARY]["landmark_id"]) <= set(range(20))
    assert set(queries[AUGUST]["landmark_id"]) <= set(range(10, 30))
    # Without August, the database and January's queries are exactly the same draw.
    alone_db, alone_q = protocol.draw(obs[obs["session"] != AUGUST], TRAIN, [JANUARY], seed, size)
    if size == 0:
        pd.testing.assert_frame_equal(alone_db.drop(columns="row"), database.drop(columns="row"))
        pd.testing.assert_frame_equal(alone_q[JANUARY].drop(columns="row"), queries[JANUARY].drop(columns="row"))


def test_the_stage_evaluates_every_test_session_on_the_same_database(tmp_path):
    obs = three_sessions()
    cfg = load_config(
        "quick",
        overrides={
            "output_root": str(tmp_path),
            "data.sessions": [JANUARY, TRAIN, AUGUST],
            "data.train_session": TRAIN,
            "evaluate.n_seeds": 2,
            "evaluate.bootstrap": 100,
            "train.methods": ["cl", "raw"],
            "evaluate.baselines": ["fourier"],
        },
    )
    run = Run.create(cfg)
    run.stage_dir(stages.TRACK)
    write_parquet(run.path(stages.TRACK, "observations.parquet"), obs)
    landmarks = pd.DataFrame({"landmark_id": np.arange(30), "x": 0.0, "y": 0.0, "train_track_id": np.arange(30)})
    write_parquet(run.path(stages.TRACK, "landmarks.parquet"), landmarks)
    rng = np.random.default_rng(1)
    patterns = rng.integers(0, 2, (30, 80, 360)).astype(np.uint8) * 200
    run.stage_dir(stages.POLE_IMAGE)
    np.save(run.path(stages.POLE_IMAGE, "images.npy"), patterns[obs["landmark_id"]])
    # cl: right in January, wrong in August (each August observation embeds as another landmark).
    label = np.where(obs["session"] == AUGUST, (obs["landmark_id"] + 1) % 30, obs["landmark_id"])
    run.path(stages.TRAIN, "cl/seed0/embeddings.npy").parent.mkdir(parents=True)
    np.save(run.path(stages.TRAIN, "cl/seed0/embeddings.npy"), np.eye(30, dtype=np.float32)[label])
    write_parquet(run.path(stages.TRAIN, "split.parquet"), pd.DataFrame({"track_id": np.arange(30), "role": "train"}))
    write_json(run.path(stages.TRAIN, "raw/method.json"), {"method": "raw"})
    result = run_stage(stages.EVALUATE, run, progress=False, figures=False)
    assert set(result.counts["queries_first_draw_by_session"]) == {JANUARY, AUGUST}
    ranks = catalog.ranks(run)
    sessions = obs.set_index("obs_id").loc[ranks["obs_id"], "session"].to_numpy()
    assert (sessions == ranks["session"].to_numpy()).all()  # every query's rank row names its own session
    database, queries = catalog.draws(run)
    assert "session" not in database.columns and set(queries["session"]) == {JANUARY, AUGUST}
    matrix = catalog.session_matrix(run).set_index(["session", "method"])
    assert matrix.loc[(JANUARY, "cl"), "R@1"] == 100.0 and matrix.loc[(AUGUST, "cl"), "R@1"] == 0.0
    assert matrix.loc[(JANUARY, "raw"), "R@1"] == 100.0 and matrix.loc[(AUGUST, "raw"), "R@1"] == 100.0
    assert (matrix["database_entries"] == 30).all()
    # The single-session tables show the first test session (January, as listed), the others on request.
    first = catalog.recall_tables(run)["recall_overall"]
    assert set(first["session"]) == {JANUARY}
    august = catalog.recall_tables(run, AUGUST)["recall_paired"]
    cl_raw = august[(august["method_a"] == "cl") & (august["method_b"] == "raw") & (august["range_bin"] == "all")]
    assert cl_raw["diff_R@1"].iloc[0] == -100.0


def test_the_season_matrix_table_has_a_column_per_session_and_k_and_a_paired_row():
    from spl.stages.evaluate.tables import matrix_style

    def row(session, method, n, r1):
        cells = {"session": session, "method": method, "database_entries": 30, "n_query": n}
        for k in (1, 5):
            cells.update({f"R@{k}": r1 * k, f"R@{k}_ci_low": r1 * k - 1, f"R@{k}_ci_high": r1 * k + 1})
        for k in (1, 5):
            cells.update(
                {f"cl_minus_sl_R@{k}": -k, f"cl_minus_sl_R@{k}_ci_low": -k - 1, f"cl_minus_sl_R@{k}_ci_high": 0.5}
            )
        return cells

    matrix = pd.DataFrame(
        [row(JANUARY, "sl", 40, 8.0), row(JANUARY, "cl", 40, 6.0), row(AUGUST, "sl", 5, 9.0), row(AUGUST, "cl", 5, 7.0)]
    )
    table = matrix_style(matrix).set_index("method")
    assert list(table.columns) == [f"{s} R@{k}" for s in (JANUARY, AUGUST) for k in (1, 5)]
    assert table.loc["#query (per draw)", f"{JANUARY} R@1"] == "40.0"
    assert table.loc["SL", f"{JANUARY} R@5"] == "40.00 [39.0, 41.0]"
    assert table.loc["CL", f"{JANUARY} R@1"] == "6.00 [5.0, 7.0]"
    assert table.loc["CL", f"{AUGUST} R@1"] == "too few"  # 5 queries per draw < evaluate.min_queries (20)
    assert table.loc["CL - SL, paired", f"{JANUARY} R@5"] == "-5.00 [-6.0, +0.5]"
    assert table.loc["CL - SL, paired", f"{AUGUST} R@1"] == "too few"
