"""Stage 06_range_analysis: database/query retrieval, Recall@K overall and by query range.

Reads `03_track/observations.parquet`, `04_pole_image/images.npy` (for `raw`) and every
method's `05_train/<method>/embeddings.npy`. Writes `database.parquet` and `queries.parquet`
(every seed's draw), `ranks.parquet` (each query's rank per method and seed: recompute any
recall from it), `recall_overall.csv`, `recall_by_range.csv`, `recall_curve.csv` and
figures. Point estimates are means over `evaluate.n_seeds` draws (± their standard
deviation); intervals are bootstrap percentiles over queries.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from spl import catalog
from spl.artifacts import write_csv, write_parquet
from spl.config import Config
from spl.evaluate import protocol
from spl.evaluate.methods import available_methods, method_embeddings
from spl.pipeline import StageContext, StageOutput


def summarise(ranks: pd.DataFrame, config: Config, group: str) -> pd.DataFrame:
    """One row per method (and range bin): mean ± std over seeds and bootstrap interval."""
    ev = config.evaluate
    ks = list(ev.ks)
    rows = []
    keys = ["method"] + ([group] if group else [])
    seeds = sorted(ranks["seed"].unique())
    for key, frame in ranks.groupby(keys, sort=False):
        key = key if isinstance(key, tuple) else (key,)
        # Every seed counts, also those whose draw put no query in this bin (0 queries).
        per_seed = [frame.loc[frame["seed"] == s, "rank"].to_numpy() for s in seeds]
        with_queries = [r for r in per_seed if len(r)]
        recalls = np.array([protocol.recall_at(r, ks) for r in with_queries])
        low, high = protocol.bootstrap_interval(with_queries, ks, ev.bootstrap, ev.ci, seed=config.seed)
        row = dict(zip(keys, key))
        row["range_bin"] = row.get("range_bin", "all")
        row["n_query"] = float(np.mean([len(r) for r in per_seed]))
        for i, k in enumerate(ks):
            row[f"R@{k}"] = recalls[:, i].mean()
        for i, k in enumerate(ks):
            row[f"R@{k}_std"] = recalls[:, i].std(ddof=1) if len(with_queries) > 1 else np.nan
            row[f"R@{k}_ci_low"], row[f"R@{k}_ci_high"] = low[i], high[i]
        row["seeds"] = len(with_queries)
        rows.append(row)
    columns = ["method", "range_bin", "n_query"] + [f"R@{k}" for k in ks]
    out = pd.DataFrame(rows)
    return out[columns + [c for c in out.columns if c not in columns]] if rows else pd.DataFrame(columns=columns)


RANK_COLUMNS = ["method", "seed", "obs_id", "landmark_id", "range", "n_points", "range_bin", "rank"]


def compute(ctx: StageContext) -> StageOutput:
    """Draw databases and queries, rank, and tabulate Recall@K for every method."""
    config, ev = ctx.config, ctx.config.evaluate
    observations = catalog.observations(ctx.run)
    methods = available_methods(config, ctx.run)
    databases, queries, ranks = _rank_every_draw(ctx, observations, methods)
    write_parquet(ctx.output("database.parquet"), pd.concat(databases, ignore_index=True))
    write_parquet(ctx.output("queries.parquet"), pd.concat(queries, ignore_index=True))
    write_parquet(ctx.output("ranks.parquet"), ranks)
    write_csv(ctx.output("recall_overall.csv"), summarise(ranks, config, ""))
    write_csv(ctx.output("recall_by_range.csv"), _by_range(ranks, config, methods))
    curve = pd.DataFrame(
        [
            {"method": m, "k": k, "recall": protocol.recall_at(g["rank"].to_numpy(), [k])[0] if len(g) else np.nan}
            for m, g in ranks.groupby("method", sort=False)
            for k in range(1, ev.curve_k + 1)
        ]
    )
    write_csv(ctx.output("recall_curve.csv"), curve)
    n_landmarks = int(observations.loc[observations["landmark_id"] >= 0, "landmark_id"].nunique())
    first = queries[0] if queries else pd.DataFrame()
    return StageOutput(
        counts={
            "methods": methods,
            "landmarks": n_landmarks,
            "queries_first_seed": len(first),
            "landmarks_without_spl_query": n_landmarks - len(first),
            "seeds": ev.n_seeds,
        }
    )


def _rank_every_draw(ctx: StageContext, observations: pd.DataFrame, methods: list[str]):
    """(databases, queries, ranks) over `evaluate.n_seeds` draws, every method on the same draws."""
    config, ev = ctx.config, ctx.config.evaluate
    databases, queries, ranks = [], [], []
    for k in range(ev.n_seeds):
        seed = config.seed + k
        database, query = protocol.draw(observations, config.train_session, config.test_session, seed)
        databases.append(database)
        queries.append(query)
        if query.empty:
            continue
        bins = protocol.range_bins(query["range"].to_numpy(), ev.range_edges)
        for method in methods:
            q = method_embeddings(ctx.run, method, query["row"].to_numpy())
            d = method_embeddings(ctx.run, method, database["row"].to_numpy())
            r = protocol.correct_ranks(q, d, query["landmark_id"].to_numpy(), database["landmark_id"].to_numpy())
            ranks.append(
                pd.DataFrame(
                    {
                        "method": method,
                        "seed": seed,
                        "obs_id": query["obs_id"],
                        "landmark_id": query["landmark_id"],
                        "range": query["range"],
                        "n_points": query["n_points"],
                        "range_bin": bins,
                        "rank": r,
                    }
                )
            )
    ranks = pd.concat(ranks, ignore_index=True) if ranks else pd.DataFrame(columns=RANK_COLUMNS)
    return databases, queries, ranks


def _by_range(ranks: pd.DataFrame, config: Config, methods: list[str]) -> pd.DataFrame:
    """summarise by range bin, methods as configured and bins from near to far."""
    by_range = summarise(ranks, config, "range_bin")
    if by_range.empty:
        return by_range
    labels = protocol.range_bin_labels(config.evaluate.range_edges)
    return (
        by_range.assign(m=by_range["method"].map(methods.index), b=by_range["range_bin"].map(labels.index))
        .sort_values(["m", "b"])
        .drop(columns=["m", "b"])
        .reset_index(drop=True)
    )
