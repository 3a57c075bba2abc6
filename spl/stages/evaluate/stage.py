"""Stage 06_range_analysis: database/query retrieval, Recall@K overall, by range, and paired.

Reads `03_track/observations.parquet` and `landmarks.parquet`, `04_pole_image/images.npy`
(for `raw`), `05_train/split.parquet` and every method's embeddings of every training seed.
For each database size (`evaluate.database_size`, then `extra_database_sizes`) and each of
`evaluate.n_seeds` draws, every method and training seed ranks the same queries; every test
session (`config.test_sessions`) has its own queries against the same database draw, and every
table has one block of rows per test session (column `session`, first). Writes
`database.parquet` and `queries.parquet` (every draw), `ranks.parquet` (each query's rank per
method, training seed, database size and draw: recompute any number from it),
`recall_overall.csv`, `recall_by_range.csv`, `recall_paired.csv` (spl/stages/evaluate/summary.py)
and `recall_curve.csv`. Landmarks are `seen` (their training-session track was trained on),
`unseen` (held out of everything), `validation` or `too_few_views` (05_train's split).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from spl.compute import parallel
from spl.config import HEADLINE_PAIR, Config
from spl.descriptors import registry
from spl.descriptors.methods import RowDescriptors, available_methods, descriptor, point_methods, training_seeds
from spl.descriptors.points import PointDescriptors
from spl.retrieval import protocol
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.atomic import write_csv, write_parquet
from spl.runs.pipeline import StageContext, StageOutput
from spl.stages.evaluate import grid, summary

RANK_COLUMNS = [
    "method",
    "session",
    "query_set",
    "train_seed",
    "database",
    "database_entries",
    "seed",
    "obs_id",
    "landmark_id",
    "landmarks",
    "range",
    "n_points",
    "range_bin",
    "grid_range_bin",
    "rank",
]
#: Fewer (query, database entry) pairs are ranked in the stage's process: a spawned worker takes
#: seconds to start (torch), ~2 M pairs' ranking (the paper profile: 37 M).
POOL_MIN_PAIRS = 2_000_000


def input_fingerprint(config: Config) -> dict:
    """The user's descriptors' code (`evaluate.extra_descriptors` outside this package)."""
    return registry.fingerprint(config)


def compute(ctx: StageContext) -> StageOutput:
    """Draw databases and queries, rank, and tabulate Recall@K for every method."""
    config, ev = ctx.config, ctx.config.evaluate
    observations = catalog.observations(ctx.run)
    methods = available_methods(config, ctx.run)
    groups = protocol.landmark_groups(catalog.landmarks(ctx.run), catalog.split(ctx.run), config.unseen_session)
    masks = grid.query_set_masks(observations, config.track.spl_max_points, ev.point_edges)
    sets = {name: masks[name] for name in query_sets(config)}
    databases, queries, jobs = [], [], []
    for size in [ev.database_size, *ev.extra_database_sizes]:
        d, q, j = _draw_every_seed(config, observations, size, groups, sets)
        databases += d
        queries += q
        jobs += j
    by_points = [descriptor(ctx.run, m) for m in point_methods(config, methods)]
    points = PointDescriptors(ctx.run, by_points, observations=observations, mapper=ctx.map)  # the table read
    if by_points:  # one pass over the scans for every row any draw uses
        points.start(np.concatenate([np.concatenate([d["row"], q["row"]]) for d, q, _ in jobs]).astype(np.int64))
    ranks = _rank_jobs(ctx, methods, jobs, points)
    ranks = pd.concat(ranks, ignore_index=True) if ranks else pd.DataFrame(columns=RANK_COLUMNS)
    write_parquet(ctx.output("database.parquet"), pd.concat(databases, ignore_index=True))
    write_parquet(ctx.output("queries.parquet"), pd.concat(queries, ignore_index=True))
    write_parquet(ctx.output("ranks.parquet"), ranks)
    stats, tests = recall_stats(config, groups), config.test_sessions
    spl = ranks[ranks["query_set"] == grid.SPL]  # the paper's queries: Tables I and II, the paired table
    overall = per_session(spl, tests, lambda r: summary.recall_table(r, methods, by_range=False, **stats))
    write_csv(ctx.output("recall_overall.csv"), overall)
    by_range = per_session(spl, tests, lambda r: summary.recall_table(r, methods, by_range=True, **stats))
    write_csv(ctx.output("recall_by_range.csv"), by_range)
    paired_rows = per_session(spl, tests, lambda r: summary.paired_table(r, methods, **stats))
    write_csv(ctx.output("recall_paired.csv"), paired_rows)
    curve = per_session(spl, tests, lambda r: _curve(r, ev.database_size, ev.curve_k))
    write_csv(ctx.output("recall_curve.csv"), curve)
    write_csv(ctx.output("recall_sessions.csv"), session_matrix(overall, paired_rows, ev.database_size))
    out = StageOutput(outputs=_breakdown(ctx, ranks, methods, list(sets), stats))
    n_landmarks = int(observations.loc[observations["landmark_id"] >= 0, "landmark_id"].nunique())
    first = pd.concat([q for q in queries if q["seed"].eq(config.seed).all()]) if queries else pd.DataFrame()
    first = first[first["database"] == ev.database_size] if len(first) else first
    spl_first = first[first["query_set"] == grid.SPL] if len(first) else first
    out.counts = {
        "methods": methods,
        "training_seeds": config.train.seeds,
        "landmarks": n_landmarks,
        "landmarks_by_group": pd.Series(groups).value_counts().to_dict(),
        "queries_first_draw": int(len(spl_first)),
        "queries_first_draw_by_session": spl_first["session"].value_counts().reindex(tests, fill_value=0).to_dict()
        if len(spl_first)
        else {},
        "draws": ev.n_seeds,
        "database_sizes": [ev.database_size, *ev.extra_database_sizes],
        "query_sets": list(sets),
    }
    queried = spl_first["landmark_id"].nunique() if len(spl_first) else 0
    out.counts["landmarks_without_spl_query"] = n_landmarks - int(queried)  # in any test session
    if points.done.any():
        out.counts["point_descriptors"] = int(points.done.sum())
    if points.unreadable_scans:
        reason = "unreadable scan (described as one without points)"
        out.skipped = {"counts": {d.name: {reason: points.unreadable_scans} for d in by_points}}
    return out


def per_session(ranks: pd.DataFrame, sessions: list[str], table) -> pd.DataFrame:
    """`table(rows)` of each test session's rank rows, stacked, with `session` as first column."""
    blocks = []
    for session in sessions:
        block = table(ranks[ranks["session"] == session])
        if len(block):
            blocks.append(block.assign(session=session)[["session", *block.columns]])
    return pd.concat(blocks, ignore_index=True) if blocks else pd.DataFrame(columns=["session"])


def session_matrix(overall: pd.DataFrame, paired_rows: pd.DataFrame, database_size: int) -> pd.DataFrame:
    """The season matrix: per (test session, method) the headline Recall@K with its interval and,
    with CL and SL, CL - SL paired on the session's queries (headline database, all landmarks)."""
    if overall.empty:
        return overall
    rows = overall[(overall["database"] == database_size) & (overall["landmarks"] == summary.ALL)]
    rows = rows[rows["range_bin"] == summary.ALL]
    keep = ["session", "method", "database_entries", "n_query"] + [
        c for c in rows.columns if c.startswith("R@") and (c[2:].isdigit() or c.endswith(("_ci_low", "_ci_high")))
    ]
    matrix = rows[keep].reset_index(drop=True)
    if paired_rows.empty:
        return matrix
    cl_sl = paired_rows[
        (paired_rows["method_a"] == HEADLINE_PAIR[0])
        & (paired_rows["method_b"] == HEADLINE_PAIR[1])
        & (paired_rows["database"] == database_size)
        & (paired_rows["landmarks"] == summary.ALL)
        & (paired_rows["range_bin"] == summary.ALL)
    ]
    diff = [c for c in cl_sl.columns if c.startswith("diff_R@")]
    renamed = cl_sl[["session", *diff]].rename(columns={c: "cl_minus_sl_" + c[len("diff_") :] for c in diff})
    return matrix.merge(renamed, on="session", how="left")


def query_sets(config: Config) -> list[str]:
    """The configured query sets in order, `bands` expanded to one set per point band."""
    names = []
    for name in config.evaluate.query_sets:
        names += grid.band_labels(config.evaluate.point_edges) if name == "bands" else [name]
    return list(dict.fromkeys([grid.SPL, *names]))  # spl always: it is the headline


def recall_stats(config: Config, groups: dict | None = None) -> dict:
    """The recall and paired tables' parameters: K, range bins, resamples, level, seed, and the
    landmark subsets every table has (a subset without queries is a row of 0 queries, not absent):
    those of the run's landmark `groups` (landmark id -> subset) where given, else the configuration's."""
    ev = config.evaluate
    labels = protocol.range_bin_labels(ev.range_edges)
    held = set(groups.values()) if groups is not None else set()
    subsets = summary.subsets_of(
        config.unseen_session or summary.UNSEEN_SESSION in held,
        config.train.split == "region" or summary.NEW_AREA in held,
    )
    return dict(
        ks=list(ev.ks), range_labels=labels, n_resamples=ev.bootstrap, level=ev.ci, seed=config.seed, subsets=subsets
    )


def _breakdown(ctx: StageContext, ranks: pd.DataFrame, methods: list[str], sets: list[str], stats: dict) -> list[str]:
    """recall_sets.csv (every query set, headline database, all landmarks), recall_grid.csv (range x
    point band) and, with CL and SL, recall_grid_paired.csv; with the `all` query set,
    recall_all_queries.csv and recall_all_queries_paired.csv (CL - SL): every landmark subset with
    any observation as the query, for subsets whose SPL queries are too few."""
    config, ev = ctx.config, ctx.config.evaluate
    main = ranks[ranks["database"] == ev.database_size]
    tests = config.test_sessions

    def every_set(rows: pd.DataFrame) -> pd.DataFrame:
        return pd.concat(
            [
                summary.headline(
                    summary.recall_table(rows[rows["query_set"] == name], methods, by_range=False, **stats),
                    ev.database_size,
                ).assign(query_set=name)
                for name in sets
            ],
            ignore_index=True,
        )

    write_csv(ctx.output("recall_sets.csv"), per_session(main, tests, every_set))
    bands = [b for b in grid.band_labels(ev.point_edges) if b in sets]
    cells = dict(
        bands=bands,
        range_labels=protocol.range_bin_labels(ev.grid_range_edges),
        n_resamples=ev.bootstrap,
        level=ev.ci,
        seed=config.seed,
        min_queries=ev.min_queries,
    )
    grid_rows = per_session(main, tests, lambda r: grid.grid_table(r, methods, [1, 5], **cells))
    write_csv(ctx.output("recall_grid.csv"), grid_rows)
    written = []
    both = set(HEADLINE_PAIR) <= set(methods)
    if both:
        paired_grid = per_session(main, tests, lambda r: grid.paired_grid(r, *HEADLINE_PAIR, [1, 5], **cells))
        write_csv(ctx.output("recall_grid_paired.csv"), paired_grid)
        written.append("recall_grid_paired.csv")
    if grid.ALL in sets:
        any_query = main[main["query_set"] == grid.ALL]
        table = per_session(any_query, tests, lambda r: summary.recall_table(r, methods, by_range=False, **stats))
        write_csv(ctx.output("recall_all_queries.csv"), table)
        written.append("recall_all_queries.csv")
        if both:
            pairs = [HEADLINE_PAIR]
            paired = per_session(any_query, tests, lambda r: summary.paired_table(r, methods, pairs=pairs, **stats))
            write_csv(ctx.output("recall_all_queries_paired.csv"), paired)
            written.append("recall_all_queries_paired.csv")
    return written


def _draw_every_seed(
    config: Config,
    observations: pd.DataFrame,
    size: int,
    groups: dict[int, str],
    sets: dict[str, np.ndarray],
):
    """(databases, queries, [(database, query, meta) to rank]) of `evaluate.n_seeds` draws at one
    database size; every test session, query set, method and training seed is ranked on the same
    database draws."""
    ev = config.evaluate
    databases, queries, jobs = [], [], []
    for k in range(ev.n_seeds):
        seed = config.seed + k
        database, spl = protocol.draw(observations, config.train_session, config.test_sessions, seed, size)
        databases.append(database.assign(database=size))
        for index, session in enumerate(config.test_sessions):
            for stream, (name, allowed) in enumerate(sets.items()):
                query = (
                    spl[session]
                    if name == grid.SPL
                    else protocol.draw_queries(observations, session, database, allowed, seed, stream, index)
                )
                queries.append(query.assign(database=size, query_set=name, session=session))
                if not query.empty:
                    meta = query_meta(query, session, name, size, len(database), seed, groups, ev)
                    jobs.append((database, query, meta))
    return databases, queries, jobs


def query_meta(
    query: pd.DataFrame, session: str, name: str, size: int, entries: int, seed: int, groups: dict[int, str], ev
):
    return pd.DataFrame(
        {
            "session": session,
            "query_set": name,
            "database": size,
            "database_entries": entries,
            "seed": seed,
            "obs_id": query["obs_id"],
            "landmark_id": query["landmark_id"],
            "landmarks": query["landmark_id"].map(groups),
            "range": query["range"],
            "n_points": query["n_points"],
            "range_bin": protocol.range_bins(query["range"].to_numpy(), ev.range_edges),
            "grid_range_bin": protocol.range_bins(query["range"].to_numpy(), ev.grid_range_edges),
        }
    )


def _rank_jobs(ctx: StageContext, methods: list[str], jobs: list, points: PointDescriptors) -> list[pd.DataFrame]:
    """Every job's ranks per method and training seed, in the order jobs x methods x training seeds.

    One task per draw and database size (its test sessions and query sets rank against the same
    database entries: described once per method), on `workers` spawned local processes beside the
    pool that reads the point-based methods' scans (`PointDescriptors.start`); those methods rank
    last, here."""
    late = point_methods(ctx.config, methods)
    early = [m for m in methods if m not in late]
    keys = [(meta["seed"].iloc[0], meta["database"].iloc[0]) for _, _, meta in jobs]
    tasks = [
        RankTask(ctx.run, early, [(i, *jobs[i][:2]) for i in range(len(jobs)) if keys[i] == key])
        for key in dict.fromkeys(keys)
    ]
    ranks = {}
    pairs = sum(len(query) * len(database) for database, query, _ in jobs)
    # spawned, not forked: the stage's process runs the fpfh pool's threads by now, and a fork
    # copies the locks they hold; the workers compute at the stage's thread counts (the same bytes)
    pool = parallel.imap_spawned(
        rank_task,
        tasks,
        workers=ctx.config.workers if pairs >= POOL_MIN_PAIRS else 1,
        initializer=parallel.fixed_worker_threads,
        initargs=(ctx.config.train.threads,),
    )
    for done in pool:
        ranks.update(done)
    ranks.update(rank_task(RankTask(ctx.run, late, [(i, d, q) for i, (d, q, _) in enumerate(jobs)], points)))
    return [
        meta.assign(method=m, train_seed=s, rank=ranks[i, m, s])[RANK_COLUMNS]
        for i, (_, _, meta) in enumerate(jobs)
        for m in methods
        for s, _ in training_seeds(ctx.config, m)
    ]


@dataclass
class RankTask:
    """Jobs (index, database, queries) that rank against entries of one draw, for some methods
    (picklable: one pool task; `points` only in the stage's process)."""

    run: Run
    methods: list[str]
    jobs: list[tuple[int, pd.DataFrame, pd.DataFrame]]
    points: PointDescriptors | None = None


def rank_task(task: RankTask) -> dict[tuple[int, str, int], np.ndarray]:
    """{(job, method, training seed): 0-based ranks of the job's queries}; the database entries of all
    of the task's jobs described once, each job's queries once for every method."""
    if not task.methods or not task.jobs:
        return {}
    entries = RowDescriptors(task.run, np.concatenate([d["row"] for _, d, _ in task.jobs]), task.points)
    out = {}
    for job, database, query in task.jobs:
        asked = RowDescriptors(task.run, query["row"].to_numpy(), task.points)
        q_rows, d_rows = query["row"].to_numpy(), database["row"].to_numpy()
        for method in task.methods:
            for train_seed, k_seed in training_seeds(task.run.config, method):
                out[job, method, train_seed] = protocol.correct_ranks(
                    asked.get(method, q_rows, k_seed),
                    entries.get(method, d_rows, k_seed),
                    query["landmark_id"].to_numpy(),
                    database["landmark_id"].to_numpy(),
                    entries.similarity(method, k_seed),
                )
    return out


def _curve(ranks: pd.DataFrame, database: int, curve_k: int) -> pd.DataFrame:
    """Recall@K for K = 1..curve_k per method (every seed's and draw's queries pooled) at the headline
    size, of one test session's ranks."""
    main = ranks[ranks["database"] == database]
    return pd.DataFrame(
        [
            {"method": m, "k": k, "recall": protocol.recall_at(g["rank"].to_numpy(), [k])[0]}
            for m, g in main.groupby("method", sort=False)
            for k in range(1, curve_k + 1)
        ],
        columns=["method", "k", "recall"],
    )
