"""`spl score BENCHMARK predictions.parquet`: a ranking made elsewhere scored with the study's exact
protocol, against an `spl export` folder.

A prediction is a similarity (higher is more alike) for every (draw, query, database entry) of the
benchmark's draws (`schema.json`'s `predictions`). Each query's rank is computed as 06 computes it
(similarities rounded to `protocol.SIMILARITY_DECIMALS`, an entry as similar as the query's own
landmark ranking before it), and the tables are 06's own functions on those ranks: Recall@K with
its interval and chance level (`recall_overall.csv`), by range (`recall_by_range.csv`), and paired
against every method of the study (`recall_paired.csv`, from `reference_ranks.parquet`, on the same
draws and queries). A missing, duplicated or unknown prediction is an error that names it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from spl.app.export import read_protocol
from spl.config import read_config
from spl.errors import InputFormatError
from spl.retrieval import protocol
from spl.runs.atomic import write_csv
from spl.stages.evaluate import grid, summary
from spl.stages.evaluate.stage import RANK_COLUMNS, per_session, query_meta, recall_stats

REQUIRED = ["seed", "database", "session", "query_set", "query_obs_id", "entry_obs_id", "similarity"]
DRAW_KEY = ["seed", "database", "session", "query_set"]


def read_predictions(path: Path) -> pd.DataFrame:
    try:
        frame = pd.read_parquet(path)
    except (OSError, ValueError) as err:
        raise InputFormatError(f"{path}: not a readable parquet file ({err})") from err
    missing = [c for c in REQUIRED if c not in frame.columns]
    if missing:
        raise InputFormatError(f"{path}: missing column(s) {', '.join(missing)} (expected {', '.join(REQUIRED)})")
    similarity = pd.to_numeric(frame["similarity"], errors="coerce").to_numpy(np.float64)
    bad = ~np.isfinite(similarity)
    if bad.any():
        row = int(np.argmax(bad))
        raise InputFormatError(
            f"{path}: row {row}: similarity {frame['similarity'].iloc[row]}, expected a finite number"
        )
    if "method" not in frame.columns:
        frame = frame.assign(method=path.stem)
    if "train_seed" not in frame.columns:
        frame = frame.assign(train_seed=-1)
    return frame.assign(similarity=similarity)


def prediction_ranks(benchmark: Path, predictions: pd.DataFrame, source: Path) -> pd.DataFrame:
    """RANK_COLUMNS of every predicted method, training seed and draw (those of the benchmark's
    queries the predictions cover: every (query, entry) pair of a draw, or none of the draw)."""
    config = read_config(benchmark / "config.yaml")
    ev = config.evaluate
    database, queries = pd.read_parquet(benchmark / "database.parquet"), pd.read_parquet(benchmark / "queries.parquet")
    groups = dict(zip(*[pd.read_parquet(benchmark / "landmarks.parquet")[c] for c in ("landmark_id", "group")]))
    blocks = []
    for (method, train_seed), mine in predictions.groupby(["method", "train_seed"], sort=False):
        for key, asked in mine.groupby(DRAW_KEY, sort=True):
            seed, size, session, name = key
            entries = database[(database["seed"] == seed) & (database["database"] == size)]
            query = queries[
                (queries["seed"] == seed)
                & (queries["database"] == size)
                & (queries["session"] == session)
                & (queries["query_set"] == name)
            ]
            if entries.empty or query.empty:
                raise InputFormatError(f"{source}: {method}: no draw {dict(zip(DRAW_KEY, key))} in {benchmark}")
            sim = _matrix(asked, query["obs_id"].to_numpy(), entries["obs_id"].to_numpy(), f"{source}: {method} {key}")
            ranks = protocol.correct_ranks(
                sim, None, query["landmark_id"].to_numpy(), entries["landmark_id"].to_numpy(), lambda q, _: q
            )
            meta = query_meta(query, session, name, size, len(entries), seed, groups, ev)
            blocks.append(meta.assign(method=method, train_seed=int(train_seed), rank=ranks)[RANK_COLUMNS])
    return pd.concat(blocks, ignore_index=True)


def _matrix(asked: pd.DataFrame, query_ids: np.ndarray, entry_ids: np.ndarray, where: str) -> np.ndarray:
    """(Q, D) similarities of one draw's queries and entries, every pair given exactly once."""
    q_index = pd.Index(query_ids).get_indexer(asked["query_obs_id"].to_numpy())
    d_index = pd.Index(entry_ids).get_indexer(asked["entry_obs_id"].to_numpy())
    unknown = (q_index < 0) | (d_index < 0)
    if unknown.any():
        row = asked.iloc[int(np.argmax(unknown))]
        raise InputFormatError(
            f"{where}: query {row['query_obs_id']} / entry {row['entry_obs_id']} is not a query and a database "
            "entry of that draw"
        )
    flat = q_index * len(entry_ids) + d_index
    counts = np.bincount(flat, minlength=len(query_ids) * len(entry_ids))
    if (counts != 1).any():
        cell = int(np.argmax(counts != 1))
        what = "missing" if counts[cell] == 0 else f"given {counts[cell]} times"
        raise InputFormatError(
            f"{where}: the similarity of query {query_ids[cell // len(entry_ids)]} and entry "
            f"{entry_ids[cell % len(entry_ids)]} is {what} ({int((counts == 0).sum())} pairs missing in all); "
            "every (query, entry) pair of a draw needs one"
        )
    sim = np.empty(len(query_ids) * len(entry_ids), np.float64)
    sim[flat] = asked["similarity"].to_numpy(np.float64)
    return sim.reshape(len(query_ids), len(entry_ids))


def score(benchmark: str | os.PathLike, predictions: str | os.PathLike, out: str | os.PathLike | None = None) -> dict:
    """{table name: frame} of the predicted methods, written into `out` (default: beside the
    predictions, `<stem>_scores/`)."""
    benchmark, predictions = Path(benchmark), Path(predictions)
    read_protocol(benchmark)
    config = read_config(benchmark / "config.yaml")
    ranks = prediction_ranks(benchmark, read_predictions(predictions), predictions)
    methods = list(dict.fromkeys(ranks["method"]))
    reference = pd.read_parquet(benchmark / "reference_ranks.parquet")
    clash = sorted(set(methods) & set(reference["method"]))
    if clash:
        raise InputFormatError(f"{predictions}: method(s) {clash} are the study's own names; name yours otherwise")
    stats, tests = recall_stats(config), list(config.test_sessions)
    spl = ranks[ranks["query_set"] == grid.SPL]
    tables = {
        "recall_overall": per_session(spl, tests, lambda r: summary.recall_table(r, methods, by_range=False, **stats)),
        "recall_by_range": per_session(spl, tests, lambda r: summary.recall_table(r, methods, by_range=True, **stats)),
    }
    both = pd.concat([spl, reference[reference["query_set"] == grid.SPL]], ignore_index=True)
    pairs = [(mine, theirs) for mine in methods for theirs in dict.fromkeys(reference["method"])]
    tables["recall_paired"] = per_session(both, tests, lambda r: summary.paired_table(r, methods, pairs=pairs, **stats))
    out = Path(out) if out is not None else predictions.with_name(f"{predictions.stem}_scores")
    for name, table in tables.items():
        write_csv(out / f"{name}.csv", table)
    return tables
