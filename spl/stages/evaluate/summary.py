"""Recall tables from ranks: per method, and per pair of methods on the same queries.

`ranks.parquet` holds one row per (method, training seed, database size, draw, query). For a
group of rows (a method, a database size, a landmark subset, a range bin) the hits at K form
a cube over (training seeds, draws, landmarks) with NaN where a landmark has no query in
that draw or bin (spl/retrieval/paired.py). Every table reports:

- `n_query`: queries per (training seed, draw), averaged;
- `R@K`: the mean over every (seed, draw, query); `R@K_seed_std` the spread of the per-seed
  recalls (training randomness), `R@K_draw_std` that of the per-draw recalls (which
  observations were drawn); `R@K_ci_low/high` the hierarchical bootstrap interval over
  seeds, draws and queries;
- `chance_R@K`: K over the database size (what a random ranking scores).

A method without training randomness (`raw`) has one "seed" (-1), paired with every seed of
the other method.
"""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd

from spl.config import HEADLINE_PAIR
from spl.retrieval import paired

ALL = "all"
NEW_AREA = "new_area"  # landmarks of the held-out area (`train.split: region`)
UNSEEN_SESSION = "unseen_session"  # every landmark, where the encoders trained on another session
#: The landmark subsets of a table, in order; new_area and unseen_session only where a run has them.
SUBSETS = (ALL, "seen", "unseen", NEW_AREA, UNSEEN_SESSION)


def hit_cube(frame: pd.DataFrame, k: int, seeds: np.ndarray, draws: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """(seeds, draws, landmarks) hits at K of `frame`'s queries; NaN where there is none."""
    cube = np.full((len(seeds), len(draws), len(landmarks)), np.nan)
    s = np.searchsorted(seeds, frame["train_seed"].to_numpy())
    d = np.searchsorted(draws, frame["seed"].to_numpy())
    lm = np.searchsorted(landmarks, frame["landmark_id"].to_numpy())
    cube[s, d, lm] = (frame["rank"].to_numpy() < k).astype(np.float64)
    return cube


def _axis_means(cube: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
    held = np.isfinite(cube)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.nansum(cube, axis=axes) / held.sum(axis=axes)


def _std(values: np.ndarray) -> float:
    values = values[np.isfinite(values)]
    return float(np.std(values, ddof=1)) * 100.0 if len(values) > 1 else np.nan


def recall_row(frame: pd.DataFrame, ks: list[int], seeds, draws, n_resamples: int, level: float, seed: int) -> dict:
    """One table row of a group of rank rows (see the module doc for the columns)."""
    landmarks = np.unique(frame["landmark_id"].to_numpy())
    row = {"n_query": len(frame) / (len(seeds) * len(draws))}
    for i, k in enumerate(ks):
        cube = hit_cube(frame, k, seeds, draws, landmarks)
        row[f"R@{k}"] = float(np.nanmean(cube)) * 100.0 if len(frame) else np.nan
        row[f"R@{k}_seed_std"] = _std(_axis_means(cube, (1, 2)))
        row[f"R@{k}_draw_std"] = _std(_axis_means(cube, (0, 2)))
        if len(frame):
            means = paired.cube_means(cube, n_resamples, np.random.default_rng([seed, i]))
            row[f"R@{k}_ci_low"], row[f"R@{k}_ci_high"] = (v * 100.0 for v in paired.interval(means, level))
        else:
            row[f"R@{k}_ci_low"] = row[f"R@{k}_ci_high"] = np.nan
    return row


def subsets_of(unseen_session: bool = False, region_split: bool = False) -> tuple[str, ...]:
    """The landmark subsets every table of a run has, with or without queries: with `train.session`
    no landmark is a training class (all, unseen_session); with `train.split: region` the held-out
    area is one more (all, seen, unseen, new_area)."""
    if unseen_session:
        return (ALL, UNSEEN_SESSION)
    return (ALL, "seen", "unseen", NEW_AREA) if region_split else (ALL, "seen", "unseen")


def _groups(ranks: pd.DataFrame, range_labels: list[str] | None, subsets: tuple[str, ...] | None = None):
    """(database, landmarks subset, range bin, the database's rows, the cell's rows) of every table
    cell; every configured range bin and every subset of `subsets` is a cell, with or without
    queries (None: the subsets the rows themselves hold, all, seen and unseen always)."""
    if subsets is None:
        present = set(ranks["landmarks"])
        subsets = subsets_of(UNSEEN_SESSION in present, NEW_AREA in present)
    subsets = [(name, None if name == ALL else name) for name in subsets]
    for database, frame in ranks.groupby("database", sort=False):
        bins = [(ALL, None)] + [(b, b) for b in (range_labels or [])]
        for (subset, group), (label, value) in itertools.product(subsets, bins):
            rows = frame if group is None else frame[frame["landmarks"] == group]
            rows = rows if value is None else rows[rows["range_bin"] == value]
            yield database, subset, label, frame, rows


def recall_table(
    ranks: pd.DataFrame,
    methods: list[str],
    ks: list[int],
    range_labels: list[str],
    n_resamples: int,
    level: float,
    seed: int,
    by_range: bool,
    subsets: tuple[str, ...] | None = None,
) -> pd.DataFrame:
    """Recall@K per method, database size and landmark subset (`subsets`, see `_groups`) [and range bin]."""
    rows = []
    for method in methods:
        mine = ranks[ranks["method"] == method]
        for database, subset, label, frame, group in _groups(mine, range_labels if by_range else None, subsets):
            seeds, draws = np.unique(frame["train_seed"]), np.unique(frame["seed"])
            entries = int(frame["database_entries"].iloc[0])
            row = {
                "method": method,
                "database": int(database),
                "database_entries": entries,
                "landmarks": subset,
                "range_bin": label,
            }
            row.update(recall_row(group, ks, seeds, draws, n_resamples, level, seed))
            row.update({f"chance_R@{k}": 100.0 * min(k, entries) / entries for k in ks})
            row.update(train_seeds=len(seeds), draws=len(draws))
            rows.append(row)
    table = pd.DataFrame(rows)
    if table.empty:
        return table
    order = {label: i for i, label in enumerate([ALL, *range_labels])}
    table["_b"] = table["range_bin"].map(order)
    table["_m"] = table["method"].map(methods.index)
    table["_s"] = table["landmarks"].map(SUBSETS.index)
    return (
        table.sort_values(["database", "_s", "_m", "_b"], kind="stable")
        .drop(columns=["_b", "_m", "_s"])
        .reset_index(drop=True)
    )


def method_pairs(methods: list[str]) -> list[tuple[str, str]]:
    """Every pair once; CL against SL first (the study's question), then in method order."""
    pairs = list(itertools.combinations(methods, 2))
    if set(HEADLINE_PAIR) <= set(methods):
        pairs = [HEADLINE_PAIR] + [p for p in pairs if set(p) != set(HEADLINE_PAIR)]
    return pairs


def paired_cubes(
    a: pd.DataFrame,
    b: pd.DataFrame,
    k: int,
    seeds: tuple[np.ndarray, np.ndarray],
    draws: np.ndarray,
    landmarks: np.ndarray,
):
    """The two methods' hit cubes on the queries both have; a method with one training seed (raw)
    is paired with every seed of the other."""
    ca, cb = hit_cube(a, k, seeds[0], draws, landmarks), hit_cube(b, k, seeds[1], draws, landmarks)
    n = max(len(seeds[0]), len(seeds[1]))
    ca = np.broadcast_to(ca, (n, *ca.shape[1:])) if len(seeds[0]) == 1 else ca
    cb = np.broadcast_to(cb, (n, *cb.shape[1:])) if len(seeds[1]) == 1 else cb
    if ca.shape != cb.shape:
        raise ValueError(f"cannot pair {len(seeds[0])} and {len(seeds[1])} training seeds")
    both = np.isfinite(ca) & np.isfinite(cb)
    return np.where(both, ca, np.nan), np.where(both, cb, np.nan)


def paired_table(
    ranks: pd.DataFrame,
    methods: list[str],
    ks: list[int],
    range_labels: list[str],
    n_resamples: int,
    level: float,
    seed: int,
    pairs: list[tuple[str, str]] | None = None,
    subsets: tuple[str, ...] | None = None,
) -> pd.DataFrame:
    """A - B per pair of methods on the same queries (`pairs`, default every pair of `methods`):
    mean paired difference of hit@K with its hierarchical bootstrap interval; McNemar's exact test
    on hit@1 per (training seed, draw)."""
    rows = []
    for a, b in method_pairs(methods) if pairs is None else pairs:
        pair = ranks[ranks["method"].isin([a, b])]
        for database, subset, label, frame, group in _groups(pair, range_labels, subsets):
            draws = np.unique(frame["seed"])
            seeds = tuple(np.unique(frame.loc[frame["method"] == m, "train_seed"]) for m in (a, b))
            landmarks = np.unique(group["landmark_id"])
            ga, gb = group[group["method"] == a], group[group["method"] == b]
            row = {"method_a": a, "method_b": b, "database": int(database), "landmarks": subset, "range_bin": label}
            row.update(paired_cell(ga, gb, ks, seeds, draws, landmarks, n_resamples, level, seed, mcnemar=True))
            rows.append(row)
    return pd.DataFrame(rows)


def paired_cell(
    a: pd.DataFrame,
    b: pd.DataFrame,
    ks: list[int],
    seeds,
    draws: np.ndarray,
    landmarks: np.ndarray,
    n_resamples: int,
    level: float,
    seed: int,
    mcnemar: bool = False,
) -> dict:
    """n_query and, per K, A - B with its interval for one table cell (and McNemar on hit@1)."""
    out = {}
    for i, k in enumerate(ks):
        ca, cb = paired_cubes(a, b, k, seeds, draws, landmarks)
        out["n_query"] = float(np.isfinite(ca).sum() / (ca.shape[0] * ca.shape[1]))
        stats = (
            paired.paired_difference(ca, cb, n_resamples, level, seed=seed + i)
            if landmarks.size
            else {"diff": np.nan, "ci_low": np.nan, "ci_high": np.nan}
        )
        out.update(
            {
                f"diff_R@{k}": stats["diff"],
                f"diff_R@{k}_ci_low": stats["ci_low"],
                f"diff_R@{k}_ci_high": stats["ci_high"],
            }
        )
        if mcnemar and k == 1:
            out.update(paired.mcnemar_per_run(ca, cb))
    return out


def headline(table: pd.DataFrame, database_size: int) -> pd.DataFrame:
    """The rows of a recall table at one database size over all landmarks (Tables I and II)."""
    if table.empty:
        return table
    return table[(table["database"] == database_size) & (table["landmarks"] == ALL)].reset_index(drop=True)


#: How the figure and tables across runs name each landmark subset (where the encoder has been).
SETTING_NAMES = {
    ALL: "all landmarks",
    "seen": "seen (trained tracks)",
    "unseen": "unseen track (interleaved)",
    NEW_AREA: "new area (held-out stretches)",
    UNSEEN_SESSION: "unseen session",
}


def settings_rows(
    paired: pd.DataFrame, database_size: int, run_label: str, a: str = HEADLINE_PAIR[0], b: str = HEADLINE_PAIR[1]
) -> pd.DataFrame:
    """A - B on hit@K over all ranges at one database size, one row per landmark subset the run
    has (seen, unseen, new_area, unseen_session; `all` too), labelled `run_label`: the rows the
    comparison across runs (`generalization_figure`) reads."""
    rows = paired[
        (paired["method_a"] == a)
        & (paired["method_b"] == b)
        & (paired["database"] == database_size)
        & (paired["range_bin"] == ALL)
    ]
    rows = rows[rows["landmarks"].isin(SUBSETS)].copy()
    rows["setting"] = rows["landmarks"].map(SETTING_NAMES)
    rows.insert(0, "run", run_label)
    return rows.reset_index(drop=True)
