"""The robustness breakdown: query sets, the range x point-count grid, too few, brute force."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spl.retrieval import protocol
from spl.stages.evaluate import grid
from tests.test_evaluate import observations


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(1, 2000), min_size=1, max_size=60))
def test_point_bands_partition_every_count(counts):
    edges = [10, 30, 100, 300]
    bands = grid.point_bands(np.array(counts), edges)
    labels = grid.band_labels(edges)
    assert set(bands) <= set(labels)
    lows, highs = [1, *edges], [*edges, np.inf]
    for n, band in zip(counts, bands):
        i = labels.index(band)
        assert lows[i] <= n < highs[i]  # exactly one band holds it


def test_range_bins_and_bands_put_every_observation_in_one_cell():
    obs = observations(n_landmarks=30, per_track=10)
    ranges = protocol.range_bins(obs["range"].to_numpy(), [5, 10, 15, 20, 25])
    bands = grid.point_bands(obs["n_points"].to_numpy(), [10, 30, 100, 300])
    cells = pd.Series(list(zip(ranges, bands)))
    assert cells.notna().all() and len(cells) == len(obs)
    masks = grid.query_set_masks(obs, 10, [10, 30, 100, 300])
    band_sets = [masks[label] for label in grid.band_labels([10, 30, 100, 300])]
    assert (np.sum(band_sets, axis=0) == 1).all()  # the band sets partition the observations
    assert (masks[grid.SPL] == band_sets[0]).all() and masks[grid.ALL].all()


def test_every_query_of_a_set_satisfies_its_filter():
    obs = observations(n_landmarks=30, per_track=10)
    masks = grid.query_set_masks(obs, 10, [10, 30, 100, 300])
    database, spl = _one_test(protocol.draw(obs, "2012-05-26", ["2012-08-04"], seed=2))
    for k, (name, mask) in enumerate(masks.items()):
        q = protocol.draw_queries(obs, "2012-08-04", database, mask, seed=2, stream=k)
        picked = obs.set_index("obs_id").loc[q["obs_id"]]
        assert mask[q["row"]].all(), name
        assert (picked["session"] == "2012-08-04").all() and q["landmark_id"].is_unique
        allowed = obs[mask & (obs.session == "2012-08-04") & (obs.landmark_id >= 0)]
        assert set(q["landmark_id"]) == set(allowed["landmark_id"]) & set(database["landmark_id"])


def _ranks(rng, n_landmarks=40):
    rows = []
    bands = grid.band_labels([10, 30])
    bins = protocol.range_bin_labels([10, 20])
    for method in ("cl", "sl"):
        for draw in range(3):
            for lm in range(n_landmarks):
                band, rbin = bands[lm % 3], bins[(lm // 3) % 3]
                rows.append(
                    {
                        "method": method,
                        "train_seed": 0,
                        "seed": draw,
                        "landmark_id": lm,
                        "query_set": band,
                        "grid_range_bin": rbin,
                        "rank": int(rng.integers(0, 15)),
                    }
                )
    return pd.DataFrame(rows), bands, bins


def test_grid_cells_agree_with_a_brute_force_recount_and_small_cells_are_too_few():
    ranks, bands, bins = _ranks(np.random.default_rng(5))
    table = grid.grid_table(ranks, ["cl", "sl"], [1, 5], bands, bins, 100, 0.95, seed=0, min_queries=5)
    for _, row in table.iterrows():
        cell = ranks[
            (ranks.method == row.method) & (ranks.query_set == row.point_band) & (ranks.grid_range_bin == row.range_bin)
        ]
        assert row["n_query"] == pytest.approx(len(cell) / 3)
        if len(cell):
            for k in (1, 5):
                assert row[f"R@{k}"] == pytest.approx(100 * np.mean(cell["rank"] < k))
        assert row["too_few"] == (len(cell) / 3 < 5)
    assert table["too_few"].any() and not table["too_few"].all()


def test_paired_grid_of_a_method_against_itself_is_zero():
    ranks, bands, bins = _ranks(np.random.default_rng(6))
    ranks = pd.concat([ranks[ranks.method == "cl"], ranks[ranks.method == "cl"].assign(method="copy")])
    table = grid.paired_grid(ranks, "cl", "copy", [1], bands, bins, 100, 0.95, seed=0, min_queries=1)
    filled = table[table["n_query"] > 0]
    assert len(filled) and (filled[["diff_R@1", "diff_R@1_ci_low", "diff_R@1_ci_high"]] == 0).all().all()


def _one_test(drawn):
    """(database, queries) of a draw with one test session (2012-08-04)."""
    database, queries = drawn
    return database, queries["2012-08-04"]
