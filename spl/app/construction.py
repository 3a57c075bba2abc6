"""What decides the verdict: the SPL dataset's construction crossed (detector x local-map extent).

    .venv/bin/python scripts/construction_table.py OUT_FOLDER RUN_DIR [RUN_DIR ...]

Each run is a whole study (01-06) on the same twin, one cell of the crossing: `detect.method`
(`spl`, `polex`) x `detect.extent` (`disc` of `detect.max_range`, `square` of `detect.square_m`).
`cells` gives one row per run: what the encoders saw (training tracks and images, views per track,
points per image, the share of landmarks that are true poles and of merged tracks, from the twin's
truth; the landmarks' spacing), what was asked (landmarks, SPL queries per draw and their range)
and what was found (SL and CL Recall@1/5/10, CL - SL paired on all, seen and unseen landmarks and
per range bin, with McNemar). `effects` gives the effect of each factor on CL - SL: for every pair
of cells that differ in that factor alone, the difference of their CL - SL, with a percentile
interval from the two cells' bootstrap replicates (hierarchical: training seeds, draws, queries),
drawn independently because two cells share no query; where both levels of the other factor are
present the two simple effects are also averaged (the main effect).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from spl.app.sensitivity import PAIR, query_counts
from spl.retrieval import paired
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.stages.evaluate import grid, summary

FACTORS = {"detector": ("spl", "polex"), "extent": ("disc", "square")}
RANGE_BINS = ("<= 5 m", "(5, 10] m", "> 10 m")


def levels(run: Run) -> dict[str, str]:
    return {"detector": run.config.detect.method, "extent": run.config.detect.extent}


def construction_label(run: Run) -> str:
    detect = run.config.detect
    extent = f"{detect.square_m:g} m square" if detect.extent == "square" else f"{detect.max_range:g} m disc"
    return f"{detect.method}, {extent}"


def training_data(run: Run) -> dict[str, float]:
    """What the encoders trained on: tracks and images of the training role, views per track,
    points per image; and what the landmarks are, by the twin's truth where it has one."""
    split = catalog.split(run)
    observations = catalog.observations(run)
    session = run.config.encoder_session
    trained = set(split.loc[split["role"] == "train", "track_id"])
    images = observations[(observations["session"] == session) & observations["track_id"].isin(trained)]
    views = images.groupby("track_id").size()
    landmarks = catalog.landmarks(run)
    tracks = catalog.tracks(run)
    out = {
        "training_tracks": float(len(trained)),
        "training_images": float(len(images)),
        "views_per_track_median": float(views.median()) if len(views) else np.nan,
        "points_per_image_median": float(images["n_points"].median()) if len(images) else np.nan,
        "landmarks": float(len(landmarks)),
        "landmark_spacing_median_m": _spacing(landmarks[["x", "y"]].to_numpy()),
    }
    if "gt_pole_id" in landmarks.columns and (landmarks["gt_pole_id"] >= 0).any():
        out["true_pole_share"] = float((landmarks["gt_pole_id"] >= 0).mean())
        purity = tracks.set_index("track_id")["purity"] if "purity" in tracks.columns else None
        if purity is not None:
            out["merged_track_share"] = float((purity.reindex(landmarks["train_track_id"]) < 1.0).mean())
    return out


def _spacing(xy: np.ndarray) -> float:
    """Median distance from a landmark to its nearest other landmark (the database's density)."""
    if len(xy) < 2:
        return np.nan
    from scipy.spatial import cKDTree

    distance, _ = cKDTree(xy).query(xy, k=2)
    return float(np.median(distance[:, 1]))


def _paired_rows(run: Run) -> pd.DataFrame:
    table = catalog.recall_tables(run)["recall_paired"]
    size = run.config.evaluate.database_size
    return table[(table["database"] == size) & (table["method_a"] == PAIR[0]) & (table["method_b"] == PAIR[1])]


def found(run: Run) -> dict[str, float]:
    """SL and CL Recall@K and CL - SL paired (all, seen, unseen, per range bin) at the headline database."""
    overall = summary.headline(catalog.recall_tables(run)["recall_overall"], run.config.evaluate.database_size)
    out: dict[str, float] = {}
    for method in PAIR:
        row = overall[overall["method"] == method]
        for k in (1, 5, 10):
            for column in (f"R@{k}", f"R@{k}_ci_low", f"R@{k}_ci_high"):
                out[f"{method}_{column}"] = float(row[column].iloc[0]) if len(row) else np.nan
    rows = _paired_rows(run)
    cells = [("all", "all"), ("seen", "all"), ("unseen", "all")] + [("all", b) for b in RANGE_BINS]
    for landmarks, range_bin in cells:
        row = rows[(rows["landmarks"] == landmarks) & (rows["range_bin"] == range_bin)]
        name = landmarks if range_bin == "all" else range_bin
        for column in ("n_query", "diff_R@1", "diff_R@1_ci_low", "diff_R@1_ci_high", "mcnemar_b", "mcnemar_c"):
            out[f"cl_sl_{name}_{column}"] = float(row[column].iloc[0]) if len(row) else np.nan
    return out


def replicates(run: Run, n_resamples: int, seed: int) -> np.ndarray:
    """Bootstrap replicates of CL - SL R@1 (% points) on the headline cell, as 06 resamples it."""
    ranks = grid.headline_ranks(run)
    a, b = (ranks[ranks["method"] == m] for m in PAIR)
    if a.empty or b.empty:
        return np.full(n_resamples, np.nan)
    draws = np.unique(a["seed"])
    landmarks = np.unique(pd.concat([a, b])["landmark_id"])
    seeds = (np.unique(a["train_seed"]), np.unique(b["train_seed"]))
    ca, cb = summary.paired_cubes(a, b, 1, seeds, draws, landmarks)
    return paired.cube_means((ca - cb) * 100.0, n_resamples, np.random.default_rng(seed))


def cells(runs: list[Run]) -> pd.DataFrame:
    """One row per run: its levels, what the encoders saw, what was asked and what was found."""
    rows = []
    for run in runs:
        session = run.config.test_sessions[0]
        row = {"run": run.dir.name, **levels(run), "construction": construction_label(run)}
        row.update(training_data(run))
        row.update(query_counts(run, session))
        row.update(found(run))
        rows.append(row)
    return pd.DataFrame(rows)


def effects(runs: list[Run], table: pd.DataFrame, n_resamples: int = 2000, level: float = 0.95) -> pd.DataFrame:
    """The effect of each factor on CL - SL (% points): every simple effect (the other factor held)
    and, where both are there, their mean, each with its percentile interval."""
    return effects_from(table, all_replicates(runs, n_resamples), level)


def all_replicates(runs: list[Run], n_resamples: int = 2000) -> dict[str, np.ndarray]:
    """Each run's bootstrap replicates of CL - SL R@1 (by run name), independent streams."""
    return {run.dir.name: replicates(run, n_resamples, seed=run.config.seed + i) for i, run in enumerate(runs)}


def effects_from(table: pd.DataFrame, draws: dict[str, np.ndarray], level: float = 0.95) -> pd.DataFrame:
    """`effects` from the cells' table and each run's bootstrap replicates of its CL - SL (by run name)."""
    by_levels = {(r["detector"], r["extent"]): r for _, r in table.iterrows()}
    rows = []
    for factor, (low, high) in FACTORS.items():
        other = next(f for f in FACTORS if f != factor)
        simple = []
        for held in FACTORS[other]:
            key = {factor: low, other: held}
            lo = by_levels.get((key["detector"], key["extent"]))
            key[factor] = high
            hi = by_levels.get((key["detector"], key["extent"]))
            if lo is None or hi is None:
                continue
            value = hi["cl_sl_all_diff_R@1"] - lo["cl_sl_all_diff_R@1"]
            spread = draws[hi["run"]] - draws[lo["run"]]
            simple.append((value, spread))
            rows.append(_effect_row(factor, f"{high} − {low}", f"{other} {held}", value, spread, level))
        if len(simple) == 2:
            value = (simple[0][0] + simple[1][0]) / 2
            spread = (simple[0][1] + simple[1][1]) / 2
            rows.append(_effect_row(factor, f"{high} − {low}", "mean over " + other, value, spread, level))
    return pd.DataFrame(rows, columns=["factor", "contrast", "held", "effect", "ci_low", "ci_high"])


def _effect_row(factor: str, contrast: str, held: str, value: float, spread: np.ndarray, level: float) -> dict:
    low, high = paired.interval(spread, level)
    return {"factor": factor, "contrast": contrast, "held": held, "effect": value, "ci_low": low, "ci_high": high}


def formatted(table: pd.DataFrame, min_queries: int = 20) -> pd.DataFrame:
    """The cells as a reader sees them: a value with its interval in one cell; 'too few (n)' below
    `min_queries` queries per draw."""

    def recall(row, method: str, k: int) -> str:
        value, low, high = (row[f"{method}_R@{k}{s}"] for s in ("", "_ci_low", "_ci_high"))
        return f"{value:.2f} [{low:.1f}, {high:.1f}]"

    def difference(row, name: str) -> str:
        n = row[f"cl_sl_{name}_n_query"]
        if not np.isfinite(n):
            return "not paired"
        if n < min_queries:
            return f"too few ({n:.1f})"
        value, low, high = (row[f"cl_sl_{name}_diff_R@1{s}"] for s in ("", "_ci_low", "_ci_high"))
        return f"{value:+.2f} [{low:+.1f}, {high:+.1f}] ({n:.1f})"

    out = pd.DataFrame({"construction": table["construction"], "run": table["run"]})
    if "commit" in table.columns:  # cells kept from an earlier call may have run at another commit
        out["commit"] = table["commit"].fillna("").astype(str)
    out["training tracks / images"] = [f"{r.training_tracks:.0f} / {r.training_images:.0f}" for r in table.itertuples()]
    out["views per track, points per image (median)"] = [
        f"{r.views_per_track_median:.0f}, {r.points_per_image_median:.0f}" for r in table.itertuples()
    ]
    if "true_pole_share" in table.columns:
        out["landmarks: true poles, merged tracks"] = [
            f"{r.true_pole_share:.3f}, {getattr(r, 'merged_track_share', np.nan):.3f}" for r in table.itertuples()
        ]
    out["landmarks (spacing, m)"] = [
        f"{r.landmarks:.0f} ({r.landmark_spacing_median_m:.1f})" for r in table.itertuples()
    ]
    out["SPL queries per draw (range p10/p50/p90, m)"] = [
        f"{r.spl_queries_per_draw:.1f} ({r.query_range_p10:.1f}/{r.query_range_p50:.1f}/{r.query_range_p90:.1f})"
        for r in table.itertuples()
    ]
    for method in PAIR[::-1]:
        out[f"{method.upper()} R@1"] = [recall(r, method, 1) for _, r in table.iterrows()]
    for name in ("all", "seen", "unseen", *RANGE_BINS):
        out[f"CL − SL, {name} (queries)"] = [difference(r, name) for _, r in table.iterrows()]
    out["McNemar b / c"] = [
        f"{r['cl_sl_all_mcnemar_b']:.0f} / {r['cl_sl_all_mcnemar_c']:.0f}" for _, r in table.iterrows()
    ]
    return out


def effects_formatted(table: pd.DataFrame) -> pd.DataFrame:
    out = table[["factor", "contrast", "held"]].copy()
    out["effect on CL − SL, R@1 points [95 %]"] = [
        f"{r.effect:+.2f} [{r.ci_low:+.1f}, {r.ci_high:+.1f}]" for r in table.itertuples()
    ]
    return out
