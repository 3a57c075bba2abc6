"""docs/results.md and the README's headline table are what scripts/results.py writes from the
committed run snapshots (docs/runs/): a number typed into either, or a snapshot renewed without
re-rendering them, fails here. That the script prints a run's own numbers is tested on the quick
run (tests/test_e2e.py)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def results():
    spec = importlib.util.spec_from_file_location("spl_results_script", ROOT / "scripts" / "results.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def loaded(results):
    snapshots = results.snapshots()
    assert snapshots, "docs/runs holds no run snapshot: scripts/results.py --snapshot docs/runs runs/paper"
    return results.load(snapshots)


@pytest.fixture(scope="module")
def rendered(loaded):
    return loaded[0]


def test_docs_results_is_what_the_snapshots_give(results, loaded):
    whole, localized = loaded
    assert results.RESULTS.read_text() == results.document(whole, localized=localized), (
        "docs/results.md differs from its snapshots: python scripts/results.py --write"
    )


def test_the_readme_headline_is_what_the_snapshots_give(results, rendered):
    readme = results.README.read_text()
    assert results.readme_with(results.headline_block(rendered), readme) == readme, (
        "the README's headline differs from the snapshots: python scripts/results.py --write"
    )


def test_every_snapshot_is_a_paper_profile_run_of_committed_code(loaded):
    """The docs' results are the study's (paper profile, or the same study at 10 Hz: fullrate; three
    training seeds) from a commit, not a working tree; each says which kernels computed it."""
    for run in loaded[0] + loaded[1]:
        assert run.manifest["profile"] in ("paper", "fullrate"), run.run_id
        assert run.config.train.seeds == 3, run.run_id
        assert not run.manifest["git"].get("dirty"), f"{run.run_id} was computed with uncommitted changes"
        assert run.manifest["platform"]["mode"] in ("portable", "native")
        assert json.loads((run.dir / "manifest.json").read_text())["stages"]


def test_the_sparse_sentence_reads_the_sweeps_cells(results):
    """07's cells as the verdict states them: a number with its queries, or too few, per band."""
    import pandas as pd

    base = dict(scale="range bin", range_bin="(5, 10]", distance=float("nan"), method_a="cl", method_b="sl")
    rows = [
        {
            **base,
            "variant": "true",
            "band": "1-5",
            "diff_R@1": 4.321,
            "diff_R@1_ci_low": -1.04,
            "diff_R@1_ci_high": 9.96,
            "n_query": 812.0,
            "too_few": False,
        },
        {
            **base,
            "variant": "true",
            "band": "6-10",
            "diff_R@1": 0.0,
            "diff_R@1_ci_low": 0.0,
            "diff_R@1_ci_high": 0.0,
            "n_query": 12.0,
            "too_few": True,
        },
        {
            **base,
            "variant": "true",
            "band": "1-5",
            "range_bin": "> 10",
            "diff_R@1": -50.0,
            "diff_R@1_ci_low": -60.0,
            "diff_R@1_ci_high": -40.0,
            "n_query": 900.0,
            "too_few": False,
        },
    ]
    from spl.config import load_config

    run = results.RunResults.__new__(results.RunResults)
    run.config = load_config("paper")
    run.sparse = pd.DataFrame(rows)
    run.sparse_recall = None
    assert run.sparse_cell("true", "1-5") == "+4.32 [-1.0, +10.0] (812 queries per draw)"
    cell = {"scale": "range bin", "range_bin": "(5, 10]", "variant": "true", "band": "1-5"}
    run.sparse_recall = pd.DataFrame([{**cell, "method": "cl", "R@1": 9.234}, {**cell, "method": "sl", "R@1": 12.01}])
    assert run.sparse_cell("true", "1-5") == "+4.32 [-1.0, +10.0] (SL 12.0 %, CL 9.2 %; 812 queries per draw)"
    run.sparse_recall = None
    assert run.sparse_cell("true", "6-10") == "too few (12 queries per draw)"
    assert run.sparse_cell("detected", "1-5") == "not swept"
    sentence = run.sparse_sentence()
    assert "1-5 points +4.32 [-1.0, +10.0] (812 queries per draw), 6-10 points too few" in sentence
    assert run.sparse_answer("true") == "too few queries to say"
    run.sparse.loc[1, ["diff_R@1", "diff_R@1_ci_low", "diff_R@1_ci_high", "too_few"]] = [3.0, 1.0, 5.0, False]
    assert run.sparse_answer("true") == "no difference shown"  # the 1-5 interval holds zero
    run.sparse.loc[0, "diff_R@1_ci_low"] = 0.5
    assert run.sparse_answer("true") == "yes, CL is ahead"
    run.sparse.loc[[0, 1], ["diff_R@1_ci_low", "diff_R@1_ci_high"]] = [[-3.0, -1.0], [-4.0, -0.5]]
    assert run.sparse_answer("true") == "no, SL is ahead"
    missed = [{**cell, "band": b, "method": m, "R@1": 0.05} for b in ("1-5", "6-10") for m in ("cl", "sl")]
    run.sparse_recall = pd.DataFrame(missed)
    assert run.sparse_answer("true").startswith("not testable")
    run.sparse = None
    assert run.sparse_sentence() == "" and run.sparse_cell("true", "1-5") == "not run"


def test_the_window_table_keeps_one_sessions_rows_and_the_section_reads_them(results, tmp_path):
    import pandas as pd

    spec = importlib.util.spec_from_file_location("spl_window_script", ROOT / "scripts" / "window_table.py")
    window = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(window)
    stats = {
        "success_1m": 80.0,
        "success_1m_ci_low": 75.0,
        "success_1m_ci_high": 85.0,
        "no_fix": 15.0,
        "no_fix_ci_low": 10.0,
        "no_fix_ci_high": 20.0,
        "wrong_fix": 5.0,
        "wrong_fix_ci_low": 2.0,
        "wrong_fix_ci_high": 8.0,
        "median_hypotheses": 41.0,
        "places": 302,
    }
    summary = pd.DataFrame(
        [
            {"session": "s1", "view": "all", "method": "sl+map", **stats},
            {"session": "s1", "view": "all", "method": "raw", **stats},  # not a method the table keeps
            {"session": "s2", "view": "all", "method": "sl+map", **stats},  # another session
        ]
    )
    first = pd.DataFrame(
        [
            {
                "session": "s1",
                "view": "all",
                "method": "sl+map",
                "median_m_to_first_fix": 0.0,
                "p90_m_to_first_fix": 42.4,
                "never_fixed": 0.0,
            }
        ]
    )
    paired = pd.DataFrame(
        [
            {"session": s, "view": "all", "method_a": a, "method_b": b, "diff_success_1m": d}
            | {"diff_success_1m_ci_low": d - 2.0, "diff_success_1m_ci_high": d + 2.0}
            for s, a, b, d in (
                ("s1", "sl+map", "geometry", 3.5),
                ("s1", "cl", "sl", 9.0),
                ("s2", "sl+map", "geometry", 7.0),
            )
        ]
    )
    rows = window.window_rows(summary, first, 20.0, "s1", "polex, 30 m square", paired)
    assert len(rows) == 1 and rows.iloc[0]["window_m"] == 20.0 and rows.iloc[0]["p90_m_to_first_fix"] == 42.4
    assert rows.iloc[0]["vs_geometry"] == 3.5 and rows.iloc[0]["construction"] == "polex, 30 m square"
    rows.to_csv(tmp_path / "window.csv", index=False)
    text = "\n".join(results.window_section(tmp_path / "window.csv"))
    expected = (
        "| polex, 30 m square | all | 20 | sl+map | 80.0 [75.0, 85.0] | 5.0 [2.0, 8.0] | 15.0 | +3.5 [+1.5, +5.5] |"
    )
    assert expected + " 41 | 0.0, 42.4 |" in text
    sentence = results.window_sentence(tmp_path / "window.csv")
    assert "polex, 30 m square, every pole in view: 20 m +3.5 [+1.5, +5.5] (ahead at 20 m)" in sentence
    assert window.window_rows(summary, first, 0.0, "s1")["construction"].tolist() == [""]  # no pairs: no column
