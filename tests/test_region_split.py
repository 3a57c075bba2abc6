"""`train.split: region`: whole stretches of the route held out as a new area, a buffer
around them, and no trained or validation image that could share ground with a held-out pole's."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from spl import stages
from spl.config import load_config
from spl.errors import ConfigError
from spl.runs import catalog
from spl.runs.pipeline import run_stage
from spl.stages.train.sampler import training_set
from spl.stages.train.split import Region, hold_out_region, pole_spacing, split_tracks, validation_set
from tests.test_evaluate import _small_study

SESSION = "2012-05-26"


def route_session(length_m=600.0, spacing_m=4.0, bend=0.002, seed=0) -> pd.DataFrame:
    """Observations of poles on both sides of a gently curving route, each pole seen from the
    scans within 20 m of it, with a few centimetres of centre jitter per observation."""
    rng = np.random.default_rng(seed)
    s = np.arange(0.0, length_m, 2.4)  # a scan every 2.4 m, as the paper twin's
    heading = bend * s
    route = np.column_stack([np.cumsum(np.cos(heading)) * 2.4, np.cumsum(np.sin(heading)) * 2.4])
    k = np.arange(0, len(s), max(1, int(round(spacing_m / 2.4))))
    normal = np.column_stack([-np.sin(heading[k]), np.cos(heading[k])])
    side = np.where(np.arange(len(k)) % 2 == 0, 1.0, -1.0)
    poles = route[k] + (side * rng.uniform(3, 8, len(k)))[:, None] * normal
    rows = []
    for track, pole in enumerate(poles):
        seen = np.flatnonzero(np.linalg.norm(route - pole, axis=1) < 20)
        for scan in seen:
            centre = pole + rng.normal(0, 0.03, 2)
            delta = centre - route[scan]
            rows.append(
                (
                    len(rows),
                    SESSION,
                    int(1e6 * scan),
                    track,
                    centre[0],
                    centre[1],
                    np.hypot(*delta),
                    np.arctan2(delta[1], delta[0]),
                    20,
                )
            )
    return pd.DataFrame(
        rows, columns=["obs_id", "session", "utime", "track_id", "x", "y", "range", "bearing", "n_points"]
    )


def _split(obs, region, seed=0):
    return split_tracks(obs, SESSION, 2, 0.15, 0.15, seed, region)


def test_the_held_out_area_never_reaches_training_or_validation_and_no_image_touches_it():
    obs = route_session()
    radius = 3.0
    region = Region(0.3, 100.0, 2 * radius + pole_spacing(obs))
    split = _split(obs, region)
    roles = split.set_index("track_id")["role"]
    held = roles.index[roles == "new_area"].to_numpy()
    assert len(held) >= 0.3 * (roles != "too_few_views").sum()
    assert (roles == "buffer").any() and (roles == "train").any() and (roles == "validation").any()
    trained = training_set(obs, SESSION, 2, roles.index[roles == "train"].to_numpy())
    assert not np.isin(trained.track_ids, held).any()
    validation = validation_set(obs, SESSION, roles.index[roles == "validation"].to_numpy(), 50, 5, 0)
    assert not np.isin(validation.db_labels, held).any() and not np.isin(validation.query_labels, held).any()
    # geometrically: every trained or validation observation's image disc is apart from every held-out one's
    used = obs[obs["track_id"].isin(roles.index[roles.isin(["train", "validation", "unseen"])])]
    apart = cKDTree(obs[obs["track_id"].isin(held)][["x", "y"]].to_numpy()).query(used[["x", "y"]].to_numpy())[0]
    assert apart.min() > 2 * radius


def test_the_area_is_whole_stretches_of_the_route_and_two_seeds_hold_out_different_ones():
    obs = route_session(length_m=900.0)
    region = Region(0.3, 150.0, 8.0)
    held = [set(hold_out_region(obs, np.unique(obs["track_id"]), region, seed)[0]) for seed in (0, 1)]
    assert held[0] != held[1]
    # the held-out tracks of one seed are a few contiguous runs along the route (tracks are numbered along it)
    runs = np.flatnonzero(np.diff(sorted(held[0])) > 1)
    assert len(runs) + 1 <= int(np.ceil(0.3 * 900 / 150)) + 1


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 1000),
    block=st.floats(30.0, 300.0),
    buffer=st.floats(0.0, 15.0),
    share=st.floats(0.05, 0.6),
    bend=st.floats(-0.01, 0.01),
)
def test_every_track_left_in_use_is_at_least_the_buffer_from_the_held_out_area(seed, block, buffer, share, bend):
    obs = route_session(length_m=400.0, bend=bend, seed=seed % 7)
    tracks = np.unique(obs["track_id"])
    new_area, buffered = hold_out_region(obs, tracks, Region(share, block, buffer), seed)
    assert len(new_area) >= share * len(tracks) and not set(new_area) & set(buffered)
    kept = obs[~obs["track_id"].isin(np.concatenate([new_area, buffered]))]
    inside = obs[obs["track_id"].isin(new_area)]
    if len(kept) and len(inside):
        gaps = cKDTree(inside[["x", "y"]].to_numpy()).query(kept[["x", "y"]].to_numpy())[0]
        assert gaps.min() >= buffer
    # and the buffer is no wider than asked: each buffered track has an observation within it
    for track in buffered:
        mine = obs[obs["track_id"] == track][["x", "y"]].to_numpy()
        assert cKDTree(inside[["x", "y"]].to_numpy()).query(mine)[0].min() < buffer


def test_the_track_split_is_the_default_and_region_parameters_are_checked():
    obs = route_session()
    assert load_config("quick").train.split == "track"
    plain = _split(obs, None)
    assert set(plain["role"]) <= {"train", "validation", "unseen", "too_few_views"}
    for bad in ({"train.split": "area"}, {"train.region_share": 1.0}, {"train.region_block_m": 0.0}):
        with pytest.raises(ConfigError, match="train."):
            load_config("quick", overrides=bad).validate()


def _evaluated_with_a_new_area(tmp_path):
    """The small study's 06, its split rewritten by hand: tracks 0-11 trained, 12-21 a new area."""
    run = _small_study(tmp_path)
    split = catalog.split(run)
    roles = np.where(split["track_id"] < 12, "train", np.where(split["track_id"] < 22, "new_area", "unseen"))
    split.assign(role=roles).to_parquet(run.path(stages.TRAIN, "split.parquet"), index=False)
    run_stage(stages.EVALUATE, run, progress=False, figures=False)
    return run


def test_06_reports_the_new_area_beside_seen_and_unseen(tmp_path):
    run = _evaluated_with_a_new_area(tmp_path)
    overall = catalog.recall_tables(run)["recall_overall"]
    main = overall[(overall["database"] == 0) & (overall["method"] == "cl") & (overall["range_bin"] == "all")]
    n = main.set_index("landmarks")["n_query"]
    assert set(n.index) == {"all", "seen", "unseen", "new_area"}
    assert n["seen"] + n["unseen"] + n["new_area"] == pytest.approx(n["all"])
    paired = catalog.recall_tables(run)["recall_paired"]
    assert "new_area" in set(paired["landmarks"])


def test_06_gives_every_subset_with_any_observation_as_the_query(tmp_path):
    run = _evaluated_with_a_new_area(tmp_path)
    held = catalog.all_query_tables(run)
    table = held["recall_all_queries"]
    main = table[(table["database"] == 0) & (table["method"] == "cl") & (table["range_bin"] == "all")]
    n = main.set_index("landmarks")["n_query"]
    assert set(n.index) == {"all", "seen", "unseen", "new_area"}
    assert n["seen"] + n["unseen"] + n["new_area"] == pytest.approx(n["all"])
    sets = catalog.recall_tables(run)["recall_sets"]
    same = sets[(sets["query_set"] == "all") & (sets["method"] == "cl")].iloc[0]
    assert main.set_index("landmarks").loc["all", "R@1"] == pytest.approx(same["R@1"])  # the `all` set's own row
    assert held["recall_all_queries_paired"].empty  # no SL in this run: nothing to pair CL with


def test_a_subset_without_queries_is_a_row_of_0_queries_not_absent():
    from spl.stages.evaluate import summary

    rng = np.random.default_rng(0)
    rows = [
        {
            "method": method,
            "train_seed": 0,
            "database": 0,
            "database_entries": 20,
            "seed": draw,
            "obs_id": q,
            "landmark_id": q,
            "landmarks": "seen" if q < 6 else "unseen",  # no query of the new area in this session
            "range_bin": "> 10 m",
            "rank": int(rng.integers(0, 4)),
        }
        for method in ("cl", "sl")
        for draw in (0, 1)
        for q in range(10)
    ]
    ranks = pd.DataFrame(rows)
    stats = dict(ks=[1], range_labels=["> 10 m"], n_resamples=50, level=0.95, seed=0)
    region = summary.subsets_of(region_split=True)
    table = summary.recall_table(ranks, ["cl", "sl"], by_range=False, subsets=region, **stats)
    new_area = table[table["landmarks"] == "new_area"].set_index("method")
    assert list(new_area.index) == ["cl", "sl"] and (new_area["n_query"] == 0).all()
    assert new_area["R@1"].isna().all()
    assert set(table["landmarks"]) == {"all", "seen", "unseen", "new_area"}
    paired = summary.paired_table(ranks, ["cl", "sl"], subsets=region, **stats)
    cell = paired[(paired["landmarks"] == "new_area") & (paired["range_bin"] == "all")].iloc[0]
    assert cell["n_query"] == 0 and np.isnan(cell["diff_R@1"]) and cell["mcnemar_b"] == 0
    # without the run's subsets, the rows decide, as before: the new area does not appear
    assert "new_area" not in set(summary.recall_table(ranks, ["cl"], by_range=False, **stats)["landmarks"])
    assert summary.subsets_of(unseen_session=True) == ("all", "unseen_session")
