"""Statistics of hits on paired data: every method is scored on the same queries of the same draws.

A query's outcome is a hit at K (its landmark ranks within the top K). Hits are arranged as
a cube H[training seed, draw, landmark] (one query per landmark per draw; the landmarks that
have a query are the same in every draw). Two sources of randomness can be resampled besides
the queries: the training seeds (the encoders) and the draws (which observation is the
database entry and which the query). The hierarchical bootstrap here resamples all three with
replacement (seeds, draws and landmarks independently), so an interval covers each source
that was varied; with one seed or one draw that source contributes nothing.

For two methods A and B the statistic is the mean paired difference of hits, A - B, over the
cube: the same resampled indices for both, so what the two share (a hard query, a lucky
draw) cancels. McNemar's exact test compares hit@1 of two methods on one set of paired
queries (one seed, one draw): the two-sided binomial test of the discordant pairs.
"""

from __future__ import annotations

import itertools
from collections import OrderedDict
from math import comb

import numpy as np


def resample_weights(n: int, n_resamples: int, rng: np.random.Generator) -> np.ndarray:
    """(n_resamples, n) how often each of n units is drawn when n are drawn with replacement."""
    picks = rng.integers(0, n, size=(n_resamples, n))
    flat = (picks + (np.arange(n_resamples) * n)[:, None]).ravel()  # one bin per (resample, unit)
    return np.bincount(flat, minlength=n_resamples * n).reshape(n_resamples, n).astype(np.float64)


def cube_means(cube: np.ndarray, n_resamples: int, rng: np.random.Generator) -> np.ndarray:
    """Bootstrap means of a (seeds, draws, landmarks) cube, resampling each axis independently.

    NaN marks a cell without a query (a landmark outside a draw's database, a query outside a
    range bin): a resample averages the cells it drew that hold one (NaN if it drew none). The
    weights are drawn seeds first, then draws, then landmarks, so a brute-force loop drawing
    indices in the same order reproduces every resample exactly.
    """
    cube = np.asarray(cube, dtype=np.float64)
    if cube.ndim != 3 or 0 in cube.shape:
        raise ValueError(f"expected a non-empty (seeds, draws, landmarks) cube, got shape {cube.shape}")
    return weighted_means(cube, bootstrap_weights(cube.shape, n_resamples, rng))


def bootstrap_weights(shape: tuple[int, int, int], n_resamples: int, rng: np.random.Generator) -> tuple:
    """(seed, draw, landmark) resample weights, each (n_resamples, n), drawn in that order (read-only).

    Weights depend on the shape and the generator's state alone, and 06's tables draw the same ones
    for every method (and pair of methods) of a cell: kept by (shape, resamples, state), a repeat
    returns them and leaves `rng` where drawing them would have."""
    key = (tuple(shape), n_resamples, repr(rng.bit_generator.state))
    if key in _WEIGHTS:
        _WEIGHTS.move_to_end(key)
        weights, rng.bit_generator.state = _WEIGHTS[key]
        return weights
    weights = tuple(resample_weights(n, n_resamples, rng) for n in shape)
    for w in weights:
        w.setflags(write=False)
    _WEIGHTS[key] = (weights, rng.bit_generator.state)
    while sum(w.nbytes for ws, _ in _WEIGHTS.values() for w in ws) > WEIGHTS_BYTES and len(_WEIGHTS) > 1:
        _WEIGHTS.popitem(last=False)
    return weights


WEIGHTS_BYTES = 256 << 20  # kept weights, least recently used dropped first (06's tables: ~150 MB)
_WEIGHTS: OrderedDict = OrderedDict()


def weighted_means(cube: np.ndarray, weights: tuple) -> np.ndarray:
    """(n_resamples,) means of a (seeds, draws, landmarks) cube under resample weights (NaN: no cell)."""
    w_s, w_d, w_l = weights
    held = np.isfinite(cube)
    values = np.where(held, cube, 0.0)
    if np.array_equal(values, np.round(values)):
        total, count = _integer_sums(values, held, weights)
    else:
        total = np.einsum("bl,bl->b", np.einsum("sdl,bs,bd->bl", values, w_s, w_d), w_l)
        count = np.einsum("bl,bl->b", np.einsum("sdl,bs,bd->bl", held.astype(np.float64), w_s, w_d), w_l)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1e-300), np.nan)


def _integer_sums(values: np.ndarray, held: np.ndarray, weights: tuple) -> tuple[np.ndarray, np.ndarray]:
    """`weighted_means`' sums of an integer cube (hits, differences of hits) as matrix products. Every
    term and partial sum is an integer (at most max |value| x seeds x draws x landmarks, far below
    2**53), so any order of summation gives the einsum's bytes; the three-operand einsum loops over
    every (resample, seed, draw, landmark) and was a third of 06's tables."""
    w_s, w_d, w_l = weights
    pairs = (w_s[:, :, None] * w_d[:, None, :]).reshape(len(w_s), -1)  # (resamples, seeds x draws)
    cells = values.shape[0] * values.shape[1]
    total = np.einsum("bl,bl->b", pairs @ values.reshape(cells, -1), w_l)
    count = np.einsum("bl,bl->b", pairs @ held.reshape(cells, -1).astype(np.float64), w_l)
    return total, count


def interval(values: np.ndarray, level: float) -> tuple[float, float]:
    """Percentile interval of bootstrap values (resamples without any query left out)."""
    values = values[np.isfinite(values)]
    if not len(values):
        return float("nan"), float("nan")
    alpha = (1 - level) / 2
    return float(np.quantile(values, alpha)), float(np.quantile(values, 1 - alpha))


def paired_difference(
    hits_a: np.ndarray, hits_b: np.ndarray, n_resamples: int, level: float, seed: int = 0
) -> dict[str, float]:
    """Mean of A - B over the cube (in % points) with its hierarchical paired bootstrap interval."""
    diff = (np.asarray(hits_a, dtype=np.float64) - np.asarray(hits_b, dtype=np.float64)) * 100.0
    means = cube_means(diff, n_resamples, np.random.default_rng(seed))
    low, high = interval(means, level)
    return {
        "diff": float(np.nanmean(diff)) if np.isfinite(diff).any() else float("nan"),
        "ci_low": low,
        "ci_high": high,
    }


def mcnemar_exact(hits_a: np.ndarray, hits_b: np.ndarray) -> dict[str, float]:
    """Exact McNemar test on paired binary outcomes: b = A hit, B miss; c = A miss, B hit.

    p = P(|X - n/2| >= |b - n/2|) for X ~ Binomial(n = b + c, 1/2), two-sided (1 when n = 0).
    """
    a, b_ = np.asarray(hits_a, bool), np.asarray(hits_b, bool)
    b, c = int((a & ~b_).sum()), int((~a & b_).sum())
    return {"b": b, "c": c, "p": binomial_two_sided(min(b, c), b + c)}


def binomial_two_sided(k: int, n: int) -> float:
    """Two-sided exact binomial p-value of k successes (k <= n / 2) in n trials at p = 1/2."""
    if n == 0:
        return 1.0
    # integers divided exactly (2.0**n overflows past n = 1023); dividing by a power of two only
    # shifts the exponent, so below that this is the float quotient bit for bit
    tail = sum(comb(n, i) for i in range(0, k + 1)) / (1 << n)
    return float(min(1.0, 2.0 * tail))


def mcnemar_per_run(ca: np.ndarray, cb: np.ndarray) -> dict:
    """McNemar on paired 0/1 cubes (hit@1) for each (training seed, draw): discordant counts summed,
    p median and max (each run's pairs are one test; runs share queries, so they are not pooled)."""
    tests = []
    for s, d in itertools.product(range(ca.shape[0]), range(ca.shape[1])):
        held = np.isfinite(ca[s, d])
        if held.any():
            tests.append(mcnemar_exact(ca[s, d, held] > 0, cb[s, d, held] > 0))
    if not tests:
        return {"mcnemar_b": 0, "mcnemar_c": 0, "mcnemar_p_median": np.nan, "mcnemar_p_max": np.nan}
    p = np.array([t["p"] for t in tests])
    return {
        "mcnemar_b": sum(t["b"] for t in tests),
        "mcnemar_c": sum(t["c"] for t in tests),
        "mcnemar_p_median": float(np.median(p)),
        "mcnemar_p_max": float(p.max()),
    }
