"""Recall against distance, the effective range, and CL - SL per distance, with intervals.

For a method and variant the hits at K form an array H[training seed, draw, landmark, distance]:
the mean hit over that landmark's bearings at that distance (NaN where it has no position or
is not in the draw's database). Landmarks, not positions, are the resampled unit: the bearings
of one pole share its shape and surroundings. One hierarchical bootstrap (training seeds,
draws and landmarks resampled with replacement, as spl/retrieval/paired.py) draws every distance
from the same resample, so a resampled curve is a curve, and the effective range (where
Recall@1 first falls below `sweep.effective_share` of its value at the nearest distance,
interpolated linearly between distances) gets its interval from the resampled curves. A curve
that never falls that low within the sweep is censored: its range is "beyond the farthest
distance" (inf in the tables).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from spl.retrieval.paired import bootstrap_weights, interval, weighted_means


def hit_array(ranks: pd.DataFrame, k: int, seeds, draws, landmarks, distances) -> np.ndarray:
    """(seeds, draws, landmarks, distances) mean hit at K over bearings; NaN where none."""
    frame = ranks.assign(hit=(ranks["rank"].to_numpy() < k).astype(np.float64))
    mean = frame.groupby(["train_seed", "seed", "landmark_id", "distance"], sort=False)["hit"].mean().reset_index()
    out = np.full((len(seeds), len(draws), len(landmarks), len(distances)), np.nan)
    out[
        np.searchsorted(seeds, mean["train_seed"]),
        np.searchsorted(draws, mean["seed"]),
        np.searchsorted(landmarks, mean["landmark_id"]),
        np.searchsorted(distances, mean["distance"]),
    ] = mean["hit"].to_numpy()
    return out


def bootstrap_curves(hits: np.ndarray, n_resamples: int, rng: np.random.Generator) -> np.ndarray:
    """(n_resamples, distances) mean of each distance's cells under one joint resample of seeds,
    draws and landmarks (NaN where a resample drew no cell with a value)."""
    weights = bootstrap_weights(hits.shape[:3], n_resamples, rng)
    return np.stack([weighted_means(hits[..., x], weights) for x in range(hits.shape[3])], axis=1)


def crossing(curves: np.ndarray, distances: np.ndarray, share: float, reference: str = "first") -> np.ndarray:
    """(n,) first distance beyond the reference where each curve falls below `share` of its value
    there (linear between distances); inf when it never does, NaN when that value is 0 or unknown.

    `reference` "first": the nearest distance (the definition of the effective range); "peak":
    the curve's highest point (for curves that rise before they fall).
    """
    curves = np.atleast_2d(curves)
    n, m = curves.shape
    start = np.zeros(n, np.int64) if reference == "first" else np.argmax(np.nan_to_num(curves, nan=-1.0), axis=1)
    ref = curves[np.arange(n), start]
    below = (curves < share * ref[:, None]) & (np.arange(m)[None, :] > start[:, None])
    first = np.where(below.any(axis=1), below.argmax(axis=1), -1)
    out = np.full(n, np.inf)
    rows = np.flatnonzero(first > 0)
    i = first[rows]
    r0, r1 = curves[rows, i - 1], curves[rows, i]
    thr = share * ref[rows]
    frac = np.where(r0 > r1, (r0 - thr) / np.maximum(r0 - r1, 1e-12), 0.0)
    out[rows] = distances[i - 1] + frac * (distances[i] - distances[i - 1])
    out[~(np.isfinite(ref) & (ref > 0))] = np.nan
    return out


def censored_interval(values: np.ndarray, level: float) -> tuple[float, float]:
    """Percentile interval of bootstrap values that may be inf (censored): the order statistics at
    (n - 1) alpha (rounded down) and (n - 1) (1 - alpha) (rounded up), so an interval never
    interpolates towards inf; NaNs dropped."""
    values = np.sort(values[~np.isnan(values)])
    if not len(values):
        return float("nan"), float("nan")
    alpha = (1 - level) / 2
    last = len(values) - 1
    low = values[int(np.floor(alpha * last + 1e-9))]  # 1e-9: (1 - 0.9) / 2 * 100 is 4.999...
    high = values[int(np.ceil((1 - alpha) * last - 1e-9))]
    return float(low), float(high)


def _axes(ranks: pd.DataFrame):
    return (
        np.unique(ranks["train_seed"]),
        np.unique(ranks["seed"]),
        np.unique(ranks["landmark_id"]),
    )


def recall_by_distance(
    ranks: pd.DataFrame,
    distances: list[float],
    ks: list[int],
    n_resamples: int,
    level: float,
    seed: int,
    min_queries: int,
) -> pd.DataFrame:
    """Per method, variant and distance: queries, landmarks, R@K with its interval, too_few."""
    distances = np.asarray(distances, dtype=np.float64)
    rows = []
    for (method, variant), frame in ranks.groupby(["method", "variant"], sort=False):
        seeds, draws, landmarks = _axes(frame)
        per = frame.groupby("distance")
        n_query = per.size() / (len(seeds) * len(draws))
        n_landmarks = per["landmark_id"].nunique()
        stats = {}
        for i, k in enumerate(ks):
            hits = hit_array(frame, k, seeds, draws, landmarks, distances)
            curves = bootstrap_curves(hits, n_resamples, np.random.default_rng([seed, i]))
            with np.errstate(invalid="ignore"):
                point = np.nanmean(hits, axis=(0, 1, 2))
            stats[k] = (point, curves)
        for j, distance in enumerate(distances):
            row = {
                "method": method,
                "variant": variant,
                "distance": distance,
                "n_query": float(n_query.get(distance, 0.0)),
                "n_landmarks": int(n_landmarks.get(distance, 0)),
            }
            for k, (point, curves) in stats.items():
                low, high = interval(curves[:, j], level)
                row.update({f"R@{k}": point[j] * 100, f"R@{k}_ci_low": low * 100, f"R@{k}_ci_high": high * 100})
            row["too_few"] = row["n_query"] < min_queries
            rows.append(row)
    return pd.DataFrame(rows)


def effective_ranges(
    ranks: pd.DataFrame, distances: list[float], share: float, n_resamples: int, level: float, seed: int
) -> pd.DataFrame:
    """Per method and variant: Recall@1 at the nearest distance, the effective range and its interval."""
    distances = np.asarray(distances, dtype=np.float64)
    rows = []
    for (method, variant), frame in ranks.groupby(["method", "variant"], sort=False):
        seeds, draws, landmarks = _axes(frame)
        hits = hit_array(frame, 1, seeds, draws, landmarks, distances)
        with np.errstate(invalid="ignore"):
            point = np.nanmean(hits, axis=(0, 1, 2))
        curves = bootstrap_curves(hits, n_resamples, np.random.default_rng([seed, 101]))
        row = {"method": method, "variant": variant, "R@1_nearest": point[0] * 100}
        row["threshold"] = share * row["R@1_nearest"]
        peak = int(np.nanargmax(point)) if np.isfinite(point).any() else 0
        row.update({"R@1_peak": point[peak] * 100, "peak_m": float(distances[peak])})
        for reference, name in (("first", "effective_m"), ("peak", "effective_from_peak_m")):
            boot = crossing(curves, distances, share, reference)
            low, high = censored_interval(boot, level)
            row[name] = float(crossing(point[None], distances, share, reference)[0])
            row.update(
                {f"{name}_ci_low": low, f"{name}_ci_high": high, f"{name}_censored": float(np.mean(np.isinf(boot)))}
            )
        rows.append(row)
    return pd.DataFrame(rows)


def paired_by_distance(
    ranks: pd.DataFrame,
    a: str,
    b: str,
    distances: list[float],
    ks: list[int],
    n_resamples: int,
    level: float,
    seed: int,
) -> pd.DataFrame:
    """A - B per variant and distance (percentage points) on the same sweep queries and draws, the
    training seeds paired by index, with the joint bootstrap interval."""
    distances = np.asarray(distances, dtype=np.float64)
    rows = []
    for variant, frame in ranks.groupby("variant", sort=False):
        fa, fb = frame[frame["method"] == a], frame[frame["method"] == b]
        if fa.empty or fb.empty:
            continue
        _, draws, landmarks = _axes(frame)
        stats = {}
        for i, k in enumerate(ks):
            ha = hit_array(fa, k, np.unique(fa["train_seed"]), draws, landmarks, distances)
            hb = hit_array(fb, k, np.unique(fb["train_seed"]), draws, landmarks, distances)
            if len(ha) > 1 and len(hb) > 1:  # paired seed by seed; one seed (raw) meets every seed
                ha, hb = ha[: min(len(ha), len(hb))], hb[: min(len(ha), len(hb))]
            diff = ha - hb
            with np.errstate(invalid="ignore"):
                point = np.nanmean(diff, axis=(0, 1, 2))
            stats[k] = (point, bootstrap_curves(diff, n_resamples, np.random.default_rng([seed, 200 + i])))
        for j, distance in enumerate(distances):
            row = {"method_a": a, "method_b": b, "variant": variant, "distance": distance}
            for k, (point, curves) in stats.items():
                low, high = interval(curves[:, j], level)
                row.update(
                    {f"diff_R@{k}": point[j] * 100, f"diff_R@{k}_ci_low": low * 100, f"diff_R@{k}_ci_high": high * 100}
                )
            rows.append(row)
    return pd.DataFrame(rows)
