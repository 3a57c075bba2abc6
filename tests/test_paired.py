"""Paired statistics: the hierarchical bootstrap against a brute-force loop, McNemar against the
binomial formula, and the properties a paired comparison must have."""

from __future__ import annotations

from math import comb

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from spl.retrieval import paired


def brute_force_means(cube: np.ndarray, n_resamples: int, seed: int) -> np.ndarray:
    """Draw seeds, draws and landmarks with replacement, in the order cube_means draws them,
    and average the resampled cube element by element."""
    rng = np.random.default_rng(seed)
    n_s, n_d, n_l = cube.shape
    s_idx = rng.integers(0, n_s, size=(n_resamples, n_s))
    d_idx = rng.integers(0, n_d, size=(n_resamples, n_d))
    l_idx = rng.integers(0, n_l, size=(n_resamples, n_l))
    out = np.empty(n_resamples)
    for b in range(n_resamples):
        total = 0.0
        for i in s_idx[b]:
            for j in d_idx[b]:
                for k in l_idx[b]:
                    total += cube[i, j, k]
        out[b] = total / (n_s * n_d * n_l)
    return out


def test_bootstrap_equals_brute_force_on_small_random_ranks():
    rng = np.random.default_rng(4)
    ranks = rng.integers(0, 20, size=(3, 4, 11))  # (training seeds, draws, landmarks)
    hits = (ranks < 5).astype(float)
    got = paired.cube_means(hits, 50, np.random.default_rng(9))
    np.testing.assert_allclose(got, brute_force_means(hits, 50, 9), rtol=1e-12, atol=1e-12)


def test_a_method_against_itself_differs_by_exactly_zero():
    hits = np.random.default_rng(1).random((2, 5, 30)) < 0.4
    result = paired.paired_difference(hits, hits, 200, 0.95)
    assert result == {"diff": 0.0, "ci_low": 0.0, "ci_high": 0.0}


@settings(max_examples=30, deadline=None)
@given(
    arrays(np.bool_, st.tuples(st.integers(1, 3), st.integers(1, 3), st.integers(2, 12))),
    arrays(np.bool_, st.tuples(st.integers(1, 3), st.integers(1, 3), st.integers(2, 12))),
)
def test_paired_difference_is_antisymmetric_and_its_interval_holds_no_impossible_value(a, b):
    b = np.resize(b, a.shape)
    ab = paired.paired_difference(a, b, 100, 0.9, seed=3)
    ba = paired.paired_difference(b, a, 100, 0.9, seed=3)
    assert ab["diff"] == pytest.approx(-ba["diff"])
    assert ab["ci_low"] == pytest.approx(-ba["ci_high"]) and ab["ci_high"] == pytest.approx(-ba["ci_low"])
    assert -100.0 <= ab["ci_low"] <= ab["ci_high"] <= 100.0


def test_one_seed_and_one_draw_resample_only_the_queries():
    hits_a = np.array([[[1, 1, 1, 0]]], bool)
    hits_b = np.array([[[0, 1, 1, 0]]], bool)
    result = paired.paired_difference(hits_a, hits_b, 2000, 0.95, seed=0)
    assert result["diff"] == pytest.approx(25.0)
    assert result["ci_low"] == 0.0 and result["ci_high"] >= 50.0  # one query of four can be drawn 0..4 times


def test_mcnemar_on_a_hand_made_table_matches_the_binomial_value():
    # 2 x 2 table of 40 paired queries: both hit 12, A only 9 (b), B only 2 (c), neither 17.
    a = np.array([1] * 12 + [1] * 9 + [0] * 2 + [0] * 17, bool)
    b = np.array([1] * 12 + [0] * 9 + [1] * 2 + [0] * 17, bool)
    result = paired.mcnemar_exact(a, b)
    expected = 2 * sum(comb(11, i) for i in range(0, 3)) / 2**11  # P(X <= 2) twice, X ~ Bin(11, 1/2)
    assert (result["b"], result["c"]) == (9, 2)
    assert result["p"] == pytest.approx(expected) and result["p"] == pytest.approx(0.06543, abs=1e-5)


def test_mcnemar_without_discordant_pairs_or_with_equal_ones_is_one():
    same = np.array([1, 0, 1], bool)
    assert paired.mcnemar_exact(same, same)["p"] == 1.0
    assert paired.mcnemar_exact(np.array([1, 0], bool), np.array([0, 1], bool))["p"] == 1.0


def test_resample_weights_count_every_draw():
    w = paired.resample_weights(7, 25, np.random.default_rng(0))
    assert w.shape == (25, 7) and (w.sum(axis=1) == 7).all() and (w >= 0).all()


def _add_at_weights(n: int, n_resamples: int, rng: np.random.Generator) -> np.ndarray:
    """The weights as `np.add.at` counted them, one draw at a time."""
    picks = rng.integers(0, n, size=(n_resamples, n))
    weights = np.zeros((n_resamples, n))
    np.add.at(weights, (np.arange(n_resamples)[:, None], picks), 1.0)
    return weights


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 40), n_resamples=st.integers(1, 60), seed=st.integers(0, 10_000))
def test_resample_weights_are_the_counts_of_every_draw(n, n_resamples, seed):
    got = paired.resample_weights(n, n_resamples, np.random.default_rng(seed))
    np.testing.assert_array_equal(got, _add_at_weights(n, n_resamples, np.random.default_rng(seed)))
    assert got.dtype == np.float64


def _einsum_means(cube: np.ndarray, weights: tuple) -> np.ndarray:
    """`weighted_means` as one three-operand einsum per sum (how it summed before its matrix products)."""
    w_s, w_d, w_l = weights
    held = np.isfinite(cube)
    total = np.einsum("bl,bl->b", np.einsum("sdl,bs,bd->bl", np.where(held, cube, 0.0), w_s, w_d), w_l)
    count = np.einsum("bl,bl->b", np.einsum("sdl,bs,bd->bl", held.astype(np.float64), w_s, w_d), w_l)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1e-300), np.nan)


@settings(max_examples=40, deadline=None)
@given(
    shape=st.tuples(st.integers(1, 3), st.integers(1, 5), st.integers(1, 40)),
    kind=st.sampled_from(["hits", "differences", "means"]),
    seed=st.integers(0, 10_000),
)
def test_weighted_means_give_the_einsums_bytes(shape, kind, seed):
    """Hits and differences of hits sum as integers (any order, the same bytes); other cubes (07's
    per-landmark means) keep the einsum."""
    rng = np.random.default_rng(seed)
    if kind == "hits":
        cube = (rng.random(shape) < 0.5).astype(np.float64)
    elif kind == "differences":
        cube = ((rng.random(shape) < 0.5).astype(np.float64) - (rng.random(shape) < 0.5)) * 100.0
    else:
        cube = rng.integers(0, 4, shape) / 3.0
    cube[rng.random(shape) < 0.3] = np.nan
    weights = tuple(_add_at_weights(n, 50, rng) for n in shape)
    np.testing.assert_array_equal(paired.weighted_means(cube, weights), _einsum_means(cube, weights))


def test_weights_drawn_again_are_kept_and_leave_the_generator_where_drawing_would():
    first, second = np.random.default_rng([5, 1]), np.random.default_rng([5, 1])
    a = paired.bootstrap_weights((2, 3, 17), 40, first)
    b = paired.bootstrap_weights((2, 3, 17), 40, second)
    assert all(x is y for x, y in zip(a, b)) and not a[2].flags.writeable
    fresh = np.random.default_rng([5, 1])
    expected = [_add_at_weights(n, 40, fresh) for n in (2, 3, 17)]
    for got, want in zip(b, expected):
        np.testing.assert_array_equal(got, want)
    assert first.random() == second.random() == fresh.random()  # each generator advanced past the draws
    other = paired.bootstrap_weights((2, 3, 17), 40, np.random.default_rng([5, 2]))
    assert not np.array_equal(other[2], a[2])


@settings(max_examples=200, deadline=None)
@given(n=st.integers(0, 1023), share=st.floats(0, 0.5))
def test_binomial_tail_is_the_float_quotient_bit_for_bit(n, share):
    k = int(share * n)
    assert paired.binomial_two_sided(k, n) == min(1.0, 2.0 * sum(comb(n, i) for i in range(k + 1)) / 2.0**n)


def test_binomial_tail_past_the_float_range_of_two_to_the_n():
    assert paired.binomial_two_sided(1000, 2000) == pytest.approx(1.0, abs=0.1)  # balanced: p near 1
    assert paired.binomial_two_sided(0, 3000) == 0.0  # 2**-2999 underflows to zero, not an error
    assert 0 < paired.binomial_two_sided(950, 2000) < 0.05
