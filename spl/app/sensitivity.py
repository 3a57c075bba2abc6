"""The verdict under the twin's known errors: one row per finished study on a twin variant.

    .venv/bin/python scripts/sensitivity_table.py OUT.csv RUN_DIR[:LABEL[:SEEDS]] ...

Each run is a whole study (`spl synth` through 06) on its own twin; the first run is the
reference whose twin the others change. A row says how far the variant's twin is from the real
NCLT scan (01's scorecard, twin / real), what queries it yields (06's SPL queries of the first
test session at the headline database: how many per draw, at what range) and what the study
concludes on them: Recall@1 of SL and CL with their intervals, and CL - SL paired on the same
queries with its hierarchical bootstrap interval (over the training seeds used, the draws and the
queries) and McNemar's median p. `SEEDS` restricts a row to training seeds 0..SEEDS-1, so that a
three-seed reference can stand beside one-seed variants like for like.

The variants' queries are not the reference's (each twin has its own detections and tracks), so
rows are compared by their conclusions, never paired with each other. `change` lists the twin
parameters in which a run differs from the first, read from the runs' configurations.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from spl.config import HEADLINE_PAIR
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.stages.evaluate import grid, summary

#: 01's scorecard statistics a row shows (twin / real of the first test session), by column
FIDELITY = {
    "points_vs_real": "points per scan",
    "upward_share_vs_real": "upward-laser share",
    "lowest_lasers_vs_real": "return share, two lowest lasers",
    "ground_share_vs_real": "ground-return share",
}
QUANTILES = (0.1, 0.5, 0.9)  # of the SPL queries' range
PAIR = HEADLINE_PAIR  # the study's question: CL - SL


@dataclass
class Variant:
    label: str
    run: Run
    seeds: int | None = None  # training seeds 0..seeds-1; None: every seed the run trained


def parse_spec(spec: str) -> Variant:
    """RUN_DIR[:LABEL[:SEEDS]] -> Variant (the label defaults to the run folder's name)."""
    run_dir, _, rest = spec.partition(":")
    label, _, seeds = rest.partition(":")
    run = Run.open(run_dir)
    if seeds and not (seeds.isdigit() and int(seeds) >= 1):
        raise ValueError(f"{spec}: SEEDS must be a whole number >= 1, got '{seeds}'")
    return Variant(label or run.dir.name, run, int(seeds) if seeds else None)


def twin_changes(reference: Run, run: Run) -> str:
    """The twin parameters `run` sets differently from `reference` ("" when none)."""
    ref, own = asdict(reference.config.twin), asdict(run.config.twin)
    return "; ".join(f"{key}={own[key]}" for key in own if own[key] != ref.get(key))


def fidelity_ratios(run: Run, session: str) -> dict:
    """twin / real of FIDELITY's statistics in `session` (NaN where the run has no scorecard)."""
    held = catalog.fidelity(run)
    card = held[0] if held is not None else pd.DataFrame(columns=["session", "statistic", "ratio"])
    mine = card[card["session"] == session].set_index("statistic")["ratio"]
    return {column: float(mine.get(statistic, np.nan)) for column, statistic in FIDELITY.items()}


def query_counts(run: Run, session: str) -> dict:
    """SPL queries per draw of the headline database in `session`, and quantiles of their range (m)."""
    _, queries = catalog.draws(run)
    keep = (queries["query_set"] == grid.SPL) & (queries["database"] == run.config.evaluate.database_size)
    if "session" in queries.columns:
        keep &= queries["session"] == session
    mine = queries[keep]
    out = {"spl_queries_per_draw": float(mine.groupby("seed").size().mean()) if len(mine) else 0.0}
    for q in QUANTILES:
        out[f"query_range_p{round(q * 100)}"] = float(np.quantile(mine["range"], q)) if len(mine) else np.nan
    return out


def verdict(run: Run, seeds: int | None) -> dict:
    """R@1 of SL and CL with intervals, and CL - SL paired with its interval and McNemar's median p."""
    ev = run.config.evaluate
    stats = dict(n_resamples=ev.bootstrap, level=ev.ci, seed=run.config.seed)
    ranks = grid.headline_ranks(run, seeds)
    out: dict = {}
    by_method = {m: ranks[ranks["method"] == m] for m in PAIR}
    for method, rows in by_method.items():
        seeds_used, draws = np.unique(rows["train_seed"]), np.unique(rows["seed"])
        if rows.empty:
            out.update({f"{method}_R@1": np.nan, f"{method}_R@1_ci_low": np.nan, f"{method}_R@1_ci_high": np.nan})
            continue
        row = summary.recall_row(rows, [1], seeds_used, draws, **stats)
        out.update({f"{method}_{c}": row[c] for c in ("R@1", "R@1_ci_low", "R@1_ci_high")})
    a, b = (by_method[m] for m in PAIR)
    out["train_seeds"] = int(len(np.unique(a["train_seed"]))) if len(a) else 0
    out["cl_minus_sl_per_seed"] = " / ".join(f"{d:+.2f}" for d in per_seed_differences(a, b))
    if a.empty or b.empty:
        missing = ("cl_minus_sl_R@1", "cl_minus_sl_ci_low", "cl_minus_sl_ci_high", "mcnemar_p_median")
        out.update(dict.fromkeys(missing, np.nan))
        return out
    draws = np.unique(a["seed"])
    landmarks = np.unique(pd.concat([a, b])["landmark_id"])
    seeds_ab = (np.unique(a["train_seed"]), np.unique(b["train_seed"]))
    cell = summary.paired_cell(a, b, [1], seeds_ab, draws, landmarks, **stats, mcnemar=True)
    out.update(
        {
            "cl_minus_sl_R@1": cell["diff_R@1"],
            "cl_minus_sl_ci_low": cell["diff_R@1_ci_low"],
            "cl_minus_sl_ci_high": cell["diff_R@1_ci_high"],
            "mcnemar_p_median": cell.get("mcnemar_p_median", np.nan),
        }
    )
    return out


def per_seed_differences(a: pd.DataFrame, b: pd.DataFrame) -> list[float]:
    """CL - SL R@1 of each training seed on its own (both methods rank the same queries in every
    draw, so the paired mean is the difference of the recalls): how far one seed's verdict moves."""
    out = []
    for seed in np.unique(a["train_seed"]):
        mine, theirs = a[a["train_seed"] == seed], b[b["train_seed"] == seed]
        if len(mine) and len(theirs):
            out.append(100.0 * ((mine["rank"] < 1).mean() - (theirs["rank"] < 1).mean()))
    return out


def table(variants: list[Variant]) -> pd.DataFrame:
    """One row per variant, the first the reference (see the module doc for the columns)."""
    if not variants:
        raise ValueError("give at least one run")
    reference = variants[0].run
    rows = []
    for variant in variants:
        run = variant.run
        session = run.config.test_sessions[0]
        row = {"variant": variant.label, "run": run.dir.name, "change": twin_changes(reference, run)}
        row["session"] = session
        row.update(fidelity_ratios(run, session))
        row.update(query_counts(run, session))
        row.update(verdict(run, variant.seeds))
        rows.append(row)
    return pd.DataFrame(rows)


def survives(frame: pd.DataFrame) -> dict:
    """Which sign of CL - SL every row's interval supports: 'SL ahead' (the interval below 0),
    'CL ahead' (above 0) or 'no difference shown' (it holds 0), and whether all rows agree."""

    def side(row) -> str:
        if row["cl_minus_sl_ci_high"] < 0:
            return "SL ahead"
        if row["cl_minus_sl_ci_low"] > 0:
            return "CL ahead"
        return "no difference shown"

    sides = frame.apply(side, axis=1).tolist()
    return {"per_variant": dict(zip(frame["variant"], sides, strict=True)), "all_agree": len(set(sides)) == 1}


def formatted(frame: pd.DataFrame, min_queries: int) -> pd.DataFrame:
    """The table as docs/results.md and the report show it: a value with its interval in one cell, and
    "too few (n)" instead of a recall where a variant has fewer than `min_queries` SPL queries per draw."""

    def interval(row, value: str, low: str, high: str, signed: bool = False) -> str:
        if row["spl_queries_per_draw"] < min_queries:
            return f"too few ({row['spl_queries_per_draw']:.0f})"
        number = "{:+.2f}" if signed else "{:.2f}"
        return f"{number.format(row[value])} [{number.format(row[low])}, {number.format(row[high])}]"

    out = pd.DataFrame({"variant": frame["variant"], "change": frame["change"].replace("", "(reference)")})
    out["train seeds"] = frame["train_seeds"]
    for column, statistic in FIDELITY.items():
        out[f"{statistic} ×real"] = frame[column].map(lambda v: f"{v:.2f}")
    out["SPL queries per draw"] = frame["spl_queries_per_draw"].map(lambda v: f"{v:.0f}")
    out["query range p10/p50/p90 (m)"] = [
        "/".join(f"{row[f'query_range_p{round(q * 100)}']:.1f}" for q in QUANTILES) for _, row in frame.iterrows()
    ]
    out["R@1 SL"] = [interval(r, "sl_R@1", "sl_R@1_ci_low", "sl_R@1_ci_high") for _, r in frame.iterrows()]
    out["R@1 CL"] = [interval(r, "cl_R@1", "cl_R@1_ci_low", "cl_R@1_ci_high") for _, r in frame.iterrows()]
    out["CL − SL R@1"] = [
        interval(r, "cl_minus_sl_R@1", "cl_minus_sl_ci_low", "cl_minus_sl_ci_high", signed=True)
        for _, r in frame.iterrows()
    ]
    out["CL − SL per seed"] = frame["cl_minus_sl_per_seed"].fillna("")
    out["McNemar p (median)"] = frame["mcnemar_p_median"].map(lambda v: f"{v:.3g}")
    return out
