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
    """The docs' results are the study's (paper profile, three training seeds) from a commit, not a
    working tree; each says which kernels computed it."""
    for run in loaded[0] + loaded[1]:
        assert run.manifest["profile"] == "paper", run.run_id
        assert run.config.train.seeds == 3, run.run_id
        assert not run.manifest["git"].get("dirty"), f"{run.run_id} was computed with uncommitted changes"
        assert run.manifest["platform"]["mode"] in ("portable", "native")
        assert json.loads((run.dir / "manifest.json").read_text())["stages"]
