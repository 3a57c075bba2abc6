"""The sensitivity table (spl/app/sensitivity.py): the verdict of each twin variant's finished study."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from spl import stages
from spl.app import report, sensitivity
from spl.config import load_config
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.atomic import write_csv
from spl.runs.pipeline import run_stage
from tests.test_evaluate import _small_study, observations


def _noisy(lm: np.ndarray, noise: float, seed: int) -> np.ndarray:
    """One-hot landmark embeddings plus noise: retrieval that finds some landmarks and misses others."""
    rng = np.random.default_rng(seed)
    return (np.eye(31, dtype=np.float32)[lm] + noise * rng.standard_normal((len(lm), 31))).astype(np.float32)


def _study(tmp_path, run_id: str, **twin) -> Run:
    """06 of the small study with SL and CL over two training seeds (SL the less noisy), and a
    scorecard in 01, on a twin that sets `twin`."""
    overrides = {
        "run_id": run_id,
        "train.methods": ["sl", "cl"],
        "train.seeds": 2,
        "evaluate.baselines": [],
        **{f"twin.{k}": v for k, v in twin.items()},
    }
    run = _small_study(tmp_path, **overrides)
    obs = observations()
    lm = np.where(obs["landmark_id"] >= 0, obs["landmark_id"], 30)
    for method, noise in (("sl", 0.45), ("cl", 0.6)):
        for seed in (0, 1):
            path = run.path(stages.TRAIN, f"{method}/seed{seed}/embeddings.npy")
            path.parent.mkdir(parents=True, exist_ok=True)
            np.save(path, _noisy(lm, noise, seed + (10 if method == "cl" else 0)))
    run_stage(stages.EVALUATE, run, progress=False, figures=False)
    run.stage_dir(stages.DECODE)
    card = pd.DataFrame(
        {
            "session": "2012-08-04",
            "statistic": ["points per scan", "upward-laser share", "return share, two lowest lasers"],
            "twin": [30000.0, 0.4, 0.9],
            "real": [24000.0, 0.32, 0.6],
            "ratio": [1.25, 1.25, 1.5],
        }
    )
    write_csv(run.path(stages.DECODE, "fidelity.csv"), card)
    write_csv(run.path(stages.DECODE, "fidelity_per_laser.csv"), pd.DataFrame({"session": []}))
    return run


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sensitivity")
    return _study(tmp, "reference"), _study(tmp, "noisy", range_noise_m=0.04)


def test_the_reference_row_is_06s_own_headline(runs):
    reference, _ = runs
    row = sensitivity.table([sensitivity.Variant("reference", reference)]).iloc[0]
    tables = catalog.recall_tables(reference)
    overall = tables["recall_overall"]
    head = overall[(overall["database"] == 0) & (overall["landmarks"] == "all") & (overall["range_bin"] == "all")]
    head = head.set_index("method")
    for method in ("sl", "cl"):
        assert row[f"{method}_R@1"] == pytest.approx(head.loc[method, "R@1"], abs=1e-9)
        assert row[f"{method}_R@1_ci_low"] == pytest.approx(head.loc[method, "R@1_ci_low"], abs=1e-9)
    paired = tables["recall_paired"]
    cell = paired[
        (paired["method_a"] == "cl")
        & (paired["method_b"] == "sl")
        & (paired["database"] == 0)
        & (paired["landmarks"] == "all")
        & (paired["range_bin"] == "all")
    ].iloc[0]
    for mine, theirs in (("", ""), ("_ci_low", "_ci_low"), ("_ci_high", "_ci_high")):
        column = "cl_minus_sl_R@1" if not mine else f"cl_minus_sl{mine}"
        assert row[column] == pytest.approx(cell[f"diff_R@1{theirs}"], abs=1e-9)
    assert row["mcnemar_p_median"] == pytest.approx(cell["mcnemar_p_median"])
    assert row["train_seeds"] == 2 and row["change"] == "" and row["session"] == "2012-08-04"
    # 0 < SL recall < 100: the comparison is not degenerate
    assert 0 < row["sl_R@1"] < 100 and row["sl_R@1"] != row["cl_R@1"]


def test_queries_and_fidelity_are_counted_from_the_runs_files(runs):
    reference, _ = runs
    row = sensitivity.table([sensitivity.Variant("reference", reference)]).iloc[0]
    _, queries = catalog.draws(reference)
    spl = queries[(queries["query_set"] == "spl") & (queries["database"] == 0)]
    assert row["spl_queries_per_draw"] == pytest.approx(len(spl) / spl["seed"].nunique())
    assert row["query_range_p50"] == pytest.approx(np.quantile(spl["range"], 0.5))
    assert row["query_range_p10"] < row["query_range_p50"] < row["query_range_p90"]
    assert (row["points_vs_real"], row["upward_share_vs_real"], row["lowest_lasers_vs_real"]) == (1.25, 1.25, 1.5)
    assert np.isnan(row["ground_share_vs_real"])  # not in this scorecard: NaN, not a number made up


def test_one_seed_rows_are_computed_over_seed_0_only(runs):
    reference, _ = runs
    row = sensitivity.table([sensitivity.Variant("seed 0", reference, seeds=1)]).iloc[0]
    ranks = catalog.ranks(reference)
    keep = (ranks["query_set"] == "spl") & (ranks["database"] == 0) & (ranks["train_seed"] == 0)
    hits = {m: (ranks[keep & (ranks["method"] == m)].sort_values(["seed", "obs_id"])["rank"] < 1) for m in ("sl", "cl")}
    assert row["train_seeds"] == 1
    assert row["sl_R@1"] == pytest.approx(100.0 * hits["sl"].mean())
    assert row["cl_R@1"] == pytest.approx(100.0 * hits["cl"].mean())
    # paired on the same queries: the difference of the two recalls
    assert row["cl_minus_sl_R@1"] == pytest.approx(row["cl_R@1"] - row["sl_R@1"])
    assert row["cl_minus_sl_per_seed"] == f"{row['cl_minus_sl_R@1']:+.2f}"
    both = sensitivity.table([sensitivity.Variant("both", reference)]).iloc[0]
    per_seed = [float(v) for v in both["cl_minus_sl_per_seed"].split(" / ")]
    assert len(per_seed) == 2 and np.mean(per_seed) == pytest.approx(both["cl_minus_sl_R@1"], abs=0.01)


def test_a_variant_names_the_twin_parameters_it_changes(runs, tmp_path):
    reference, noisy = runs
    frame = sensitivity.table([sensitivity.Variant("reference", reference), sensitivity.Variant("noise", noisy)])
    assert frame["change"].tolist() == ["", "range_noise_m=0.04"]
    config = load_config("quick", overrides={"output_root": str(tmp_path), "twin.car_density": [8.0]})
    assert sensitivity.twin_changes(reference, Run.create(config)) == "car_density=[8.0]"


def test_too_few_queries_show_their_count_not_a_recall(runs):
    reference, _ = runs
    frame = sensitivity.table([sensitivity.Variant("reference", reference)])
    n = frame["spl_queries_per_draw"].iloc[0]
    shown = sensitivity.formatted(frame, min_queries=int(n) + 1).iloc[0]
    assert shown["R@1 SL"] == f"too few ({n:.0f})" and shown["CL − SL R@1"] == f"too few ({n:.0f})"
    enough = sensitivity.formatted(frame, min_queries=1).iloc[0]
    assert enough["R@1 SL"].startswith(f"{frame['sl_R@1'].iloc[0]:.2f} [")
    assert enough["change"] == "(reference)"


def test_survives_reads_the_sign_of_every_interval():
    frame = pd.DataFrame(
        {
            "variant": ["a", "b", "c"],
            "cl_minus_sl_ci_low": [-6.0, -3.0, 0.5],
            "cl_minus_sl_ci_high": [-1.0, 0.2, 2.0],
        }
    )
    verdict = sensitivity.survives(frame)
    assert verdict["per_variant"] == {"a": "SL ahead", "b": "no difference shown", "c": "CL ahead"}
    assert not verdict["all_agree"]
    assert sensitivity.survives(frame.iloc[:1])["all_agree"]


def test_the_report_shows_the_table_written_for_its_run(runs, tmp_path):
    reference, noisy = runs
    out = tmp_path / "reports" / "reference"
    assert report._sensitivity_section(out, 1) == []  # no table: no section
    frame = sensitivity.table([sensitivity.Variant("reference", reference), sensitivity.Variant("noise", noisy)])
    out.mkdir(parents=True)
    write_csv(out / "sensitivity.csv", frame)
    page = "".join(report._sensitivity_section(out, 1))
    assert "The verdict under the twin" in page and "range_noise_m=0.04" in page and "(reference)" in page
    assert "Every variant reaches the same conclusion" in page or "do not agree" in page


def test_bad_specs_say_what_was_expected(runs):
    reference, _ = runs
    with pytest.raises(ValueError, match="SEEDS must be a whole number >= 1, got 'x'"):
        sensitivity.parse_spec(f"{reference.dir}:label:x")
    assert sensitivity.parse_spec(f"{reference.dir}").label == "reference"
    assert sensitivity.parse_spec(f"{reference.dir}:ref:1").seeds == 1
