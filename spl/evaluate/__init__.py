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

from spl.artifacts import Run, StageResult, fingerprint, timed, write_csv, write_parquet
from spl.config import Config
from spl.evaluate import protocol

STAGE = "06_range_analysis"

#: The source paper's Tables I and II (NCLT, train 2012-05-26, test 2012-08-04, 359 landmarks).
PAPER = pd.DataFrame([
    ("cl", "all", 359, 22.01, 47.91, 61.00), ("sl", "all", 359, 17.55, 44.85, 59.61),
    ("cl", "<= 5 m", 40, 37.50, 75.00, 85.00), ("sl", "<= 5 m", 40, 20.00, 60.00, 75.00),
    ("cl", "(5, 10] m", 153, 20.92, 46.41, 62.09), ("sl", "(5, 10] m", 153, 15.03, 40.52, 56.86),
], columns=["method", "range_bin", "n_query", "R@1", "R@5", "R@10"])


def method_embeddings(run: Run, method: str, rows: np.ndarray) -> np.ndarray:
    """Unit embeddings of the given observation rows for one method."""
    from spl.train import load_embeddings, raw_embeddings

    if method == "raw":
        return raw_embeddings(np.load(run.dir / "04_pole_image" / "images.npy", mmap_mode="r"), rows)
    embeddings = load_embeddings(run, method)
    order = np.argsort(rows)
    out = np.empty((len(rows), embeddings.shape[1]), dtype=np.float32)
    out[order] = embeddings[rows[order]]
    return out


def available_methods(config: Config, run: Run) -> list[str]:
    wanted = config.evaluate.methods or config.train.methods
    folder = run.dir / "05_train"
    return [m for m in wanted if m == "raw" or (folder / m / "embeddings.npy").exists()]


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


def run(config: Config, run: Run, force: bool = False, progress: bool | None = None) -> StageResult:
    """Draw databases and queries, rank, and tabulate Recall@K for every method."""
    ev = config.evaluate
    stages = run.manifest().get("stages", {})
    upstream = {s: stages.get(s, {}).get("cache_key", "") for s in ("03_track", "04_pole_image", "05_train")}
    key = fingerprint({"stage": STAGE, "params": config.section("evaluate"), "seed": config.seed, **upstream})
    if not force and (cached := run.cached(STAGE, key)):
        run.record(STAGE, cached)
        return cached
    observations = pd.read_parquet(run.dir / "03_track" / "observations.parquet")
    methods = available_methods(config, run)
    out_dir = run.stage_dir(STAGE)
    with timed() as clock:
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
                q = method_embeddings(run, method, query["row"].to_numpy())
                d = method_embeddings(run, method, database["row"].to_numpy())
                r = protocol.correct_ranks(q, d, query["landmark_id"].to_numpy(), database["landmark_id"].to_numpy())
                ranks.append(pd.DataFrame({"method": method, "seed": seed, "obs_id": query["obs_id"],
                                           "landmark_id": query["landmark_id"], "range": query["range"],
                                           "n_points": query["n_points"], "range_bin": bins, "rank": r}))
        database, query = pd.concat(databases, ignore_index=True), pd.concat(queries, ignore_index=True)
        ranks = (pd.concat(ranks, ignore_index=True) if ranks else
                 pd.DataFrame(columns=["method", "seed", "obs_id", "landmark_id", "range", "n_points", "range_bin", "rank"]))
        write_parquet(out_dir / "database.parquet", database)
        write_parquet(out_dir / "queries.parquet", query)
        write_parquet(out_dir / "ranks.parquet", ranks)
        overall = summarise(ranks, config, "")
        by_range = summarise(ranks, config, "range_bin")
        if not by_range.empty:  # methods as configured, bins from near to far
            labels = protocol.range_bin_labels(ev.range_edges)
            by_range = by_range.assign(
                m=by_range["method"].map(methods.index), b=by_range["range_bin"].map(labels.index)
            ).sort_values(["m", "b"]).drop(columns=["m", "b"]).reset_index(drop=True)
        curve = pd.DataFrame([{"method": m, "k": k, "recall": protocol.recall_at(g["rank"].to_numpy(), [k])[0] if len(g) else np.nan}
                              for m, g in ranks.groupby("method", sort=False) for k in range(1, ev.curve_k + 1)])
        write_csv(out_dir / "recall_overall.csv", overall)
        write_csv(out_dir / "recall_by_range.csv", by_range)
        write_csv(out_dir / "recall_curve.csv", curve)
    n_landmarks = int(observations.loc[observations["landmark_id"] >= 0, "landmark_id"].nunique())
    first = queries[0] if queries else pd.DataFrame()
    counts = {"methods": methods, "landmarks": n_landmarks, "queries_first_seed": len(first),
              "landmarks_without_spl_query": n_landmarks - len(first), "seeds": ev.n_seeds}
    result = StageResult(outputs=["database.parquet", "queries.parquet", "ranks.parquet", "recall_overall.csv",
                                  "recall_by_range.csv", "recall_curve.csv"],
                         counts=counts, cache_key=key, seconds=clock["seconds"])
    run.record(STAGE, result)
    return result


def load_tables(run: Run) -> dict[str, pd.DataFrame]:
    folder = run.dir / STAGE
    return {name: pd.read_csv(folder / f"{name}.csv") for name in ("recall_overall", "recall_by_range", "recall_curve")}


def paper_style(table: pd.DataFrame, ks=(1, 5, 10)) -> pd.DataFrame:
    """Our recalls as 'mean ± std [CI]' strings, next to the paper's numbers (NCLT)."""
    rows = []
    for _, r in table.iterrows():
        row = {"data": "ours", "method": r["method"].upper(), "range": r["range_bin"], "#query": f"{r['n_query']:.1f}",
               "draws": f"{r['seeds']}"}
        for k in ks:
            std = f" ± {r[f'R@{k}_std']:.2f}" if pd.notna(r[f"R@{k}_std"]) else ""
            row[f"R@{k}"] = f"{r[f'R@{k}']:.2f}{std} [{r[f'R@{k}_ci_low']:.1f}, {r[f'R@{k}_ci_high']:.1f}]"
        rows.append(row)
    for _, r in PAPER[PAPER["range_bin"].isin(table["range_bin"].unique())].iterrows():
        row = {"data": "paper (NCLT)", "method": r["method"].upper(), "range": r["range_bin"], "#query": str(r["n_query"]),
               "draws": "1"}
        for k in ks:
            row[f"R@{k}"] = f"{r[f'R@{k}']:.2f}"
        rows.append(row)
    return pd.DataFrame(rows)
