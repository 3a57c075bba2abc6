"""The robustness breakdown: query sets by point count, and recall over range x point count.

Range and sparsity are confounded in a session (a far pole is also a sparse one), so the
breakdown draws its queries by point count: besides the paper's `spl` set (fewer than
`track.spl_max_points` points) and `all` (any observation), one set per band of
`evaluate.point_edges` (default [1, 10), [10, 30), [30, 100), [100, 300), >= 300 points).
Every set is drawn like the paper's queries (one random observation of each landmark's
test-session track in the set, per draw, against the same database draws), and each band
set's queries are then binned by range on the finer `evaluate.grid_range_edges`: a cell of
the grid is (range bin, point band), and every observation falls in exactly one cell.
A cell with fewer than `evaluate.min_queries` queries per draw is reported as too few.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from spl.runs import catalog
from spl.stages.evaluate import summary

SPL, ALL = "spl", "all"


def band_labels(edges: list[int]) -> list[str]:
    """Point-count band names: '[1, 10)', '[10, 30)', ..., '>= 300'."""
    lows = [1, *edges]
    return [f"[{a}, {b})" for a, b in zip(lows[:-1], lows[1:])] + [f">= {edges[-1]}"]


def point_bands(n_points: np.ndarray, edges: list[int]) -> np.ndarray:
    """The band label of each point count (every count >= 1 falls in exactly one band)."""
    labels = np.array(band_labels(edges))
    return labels[np.searchsorted(np.asarray(edges), np.asarray(n_points), side="right")]


def query_set_masks(observations: pd.DataFrame, spl_max_points: int, edges: list[int]) -> dict[str, np.ndarray]:
    """Which observations each query set may draw from: spl, all, and one set per point band."""
    n_points = observations["n_points"].to_numpy()
    masks = {SPL: n_points < spl_max_points, ALL: np.ones(len(observations), bool)}
    bands = point_bands(n_points, edges)
    for label in band_labels(edges):
        masks[label] = bands == label
    return masks


def grid_table(
    ranks: pd.DataFrame,
    methods: list[str],
    ks: list[int],
    bands: list[str],
    range_labels: list[str],
    n_resamples: int,
    level: float,
    seed: int,
    min_queries: int,
) -> pd.DataFrame:
    """Recall@K per method and (range bin, point band) cell, from the band sets' queries."""
    rows = []
    for method in methods:
        mine = ranks[ranks["method"] == method]
        seeds, draws = np.unique(mine["train_seed"]), np.unique(mine["seed"])
        for band in bands:
            for label in range_labels:
                cell = mine[(mine["query_set"] == band) & (mine["grid_range_bin"] == label)]
                row = {"method": method, "range_bin": label, "point_band": band}
                row.update(summary.recall_row(cell, ks, seeds, draws, n_resamples, level, seed))
                row["too_few"] = bool(row["n_query"] < min_queries)
                rows.append(row)
    return pd.DataFrame(rows)


def paired_grid(
    ranks: pd.DataFrame,
    a: str,
    b: str,
    ks: list[int],
    bands: list[str],
    range_labels: list[str],
    n_resamples: int,
    level: float,
    seed: int,
    min_queries: int,
) -> pd.DataFrame:
    """A - B per grid cell, paired on the same queries, with the hierarchical bootstrap interval."""

    pair = ranks[ranks["method"].isin([a, b])]
    draws = np.unique(pair["seed"])
    seeds = tuple(np.unique(pair.loc[pair["method"] == m, "train_seed"]) for m in (a, b))
    rows = []
    for band in bands:
        for label in range_labels:
            cell = pair[(pair["query_set"] == band) & (pair["grid_range_bin"] == label)]
            landmarks = np.unique(cell["landmark_id"])
            row = {"method_a": a, "method_b": b, "range_bin": label, "point_band": band}
            a_rows, b_rows = cell[cell["method"] == a], cell[cell["method"] == b]
            row.update(summary.paired_cell(a_rows, b_rows, ks, seeds, draws, landmarks, n_resamples, level, seed))
            row["too_few"] = bool(row["n_query"] < min_queries)
            rows.append(row)
    return pd.DataFrame(rows)


def headline_ranks(run, seeds: int | None = None) -> pd.DataFrame:
    """06's rank rows of the headline cell: SPL queries of the first test session at the headline
    database size, training seeds 0..seeds-1 where given (untrained methods kept)."""
    ranks = catalog.ranks(run)
    size = run.config.evaluate.database_size
    keep = (ranks["query_set"] == SPL) & (ranks["database"] == size)
    if "session" in ranks.columns:  # the first test session: the one every single-session table shows
        keep &= ranks["session"] == run.config.test_sessions[0]
    if seeds is not None:
        keep &= ranks["train_seed"] < seeds  # untrained methods have seed -1
    return ranks[keep]
