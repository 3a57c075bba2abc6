"""End to end: `spl reproduce` on the quick profile executes every built notebook with papermill.

The quick twin is generated once for the module (it is what CI runs the study on); every
stage's artifacts, the executed notebooks with their recorded parameters and the detection
scores on the twin are checked.
"""

from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pandas as pd
import pytest

from spl import reproduce
from spl.config import load_config

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    sets = [f"output_root={root / 'runs'}", f"data.root={root / 'twin'}"]
    from spl.config import parse_set_flags

    cfg = load_config("quick", overrides=parse_set_flags(sets))
    status = reproduce.reproduce(cfg, sets=sets, report_root=root / "reports")
    return cfg, status


def test_reproduce_runs_every_built_stage(study):
    cfg, status = study
    assert status == 0
    built, missing = reproduce.built_stages()
    assert built == list(reproduce.STAGES) and not missing
    for stage in built:
        executed = cfg.run_dir / "notebooks" / f"{stage}.ipynb"
        nb = nbformat.read(executed, as_version=4)
        injected = [c for c in nb.cells if "injected-parameters" in c.metadata.get("tags", [])]
        assert injected and "quick" in injected[0].source  # papermill recorded the parameters
        errors = [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
        assert not errors, f"{stage}: {errors[0]['ename']}: {errors[0]['evalue']}"
    assert set(missing).isdisjoint(built)


def test_run_folder_holds_config_manifest_and_artifacts(study):
    cfg, _ = study
    manifest = json.loads((cfg.run_dir / "manifest.json").read_text())
    assert {"01_decode", "02_detect"} <= set(manifest["stages"])
    assert manifest["git"]["commit"] is None or len(manifest["git"]["commit"]) == 40
    scans = pd.read_parquet(cfg.run_dir / "01_decode" / "scans.parquet")
    assert set(scans["session"]) == set(cfg.data.sessions)
    assert scans.groupby("session").size().min() >= 100
    for figure in ("trajectories.png", "scan_birdseye.png"):
        assert (cfg.run_dir / "01_decode" / "figures" / figure).stat().st_size > 10_000
    assert (Path(cfg.output_root) / "latest").resolve() == cfg.run_dir.resolve()


def test_report_is_self_contained_and_has_both_tables(study):
    cfg, _ = study
    index = Path(cfg.output_root).parent / "reports" / cfg.resolved_run_id / "index.html"
    page = index.read_text()
    assert "Table I: Recall@K of SPL queries" in page and "Table II: Recall@K by query range" in page
    assert "paper (NCLT)" in page and "data:image/png;base64," in page
    assert "src=\"http" not in page and "href=\"http" not in page  # opens from disk
    for stage in reproduce.STAGES:
        assert (index.parent / f"{stage}.html").exists()
    overall = pd.read_csv(cfg.run_dir / "06_range_analysis" / "recall_overall.csv")
    assert set(overall["method"]) == {"sl", "cl", "raw", "random"}


def test_detection_on_the_quick_twin(study):
    """A regression floor for the extractor on the twin (merged map, 1 m): see 02_detect."""
    cfg, _ = study
    summary = pd.read_parquet(cfg.run_dir / "02_detect" / "score_summary.parquet")
    at_1m = summary[summary["match_radius"] == 1.0]
    assert len(at_1m) == 2
    assert (at_1m["recall"] >= 0.85).all(), at_1m
    assert (at_1m["precision"] >= 0.85).all(), at_1m
    matches = pd.read_parquet(cfg.run_dir / "02_detect" / "score_matches.parquet")
    assert matches["centre_error"].median() <= 0.08


def test_second_run_reuses_every_stage(study):
    cfg, _ = study
    sets = [f"output_root={cfg.output_root}", f"data.root={cfg.data.root}"]
    assert reproduce.reproduce(cfg, sets=sets, report_root=Path(cfg.output_root).parent / "reports") == 0
    manifest = json.loads((cfg.run_dir / "manifest.json").read_text())
    assert all(stage["reused"] for stage in manifest["stages"].values())


def test_a_failing_stage_stops_the_run_and_keeps_its_notebook(tmp_path, capsys):
    """Real data that is not there: 01_decode fails, later notebooks are not run."""
    (tmp_path / "nclt").mkdir()
    sets = [f"output_root={tmp_path / 'runs'}", f"data.root={tmp_path / 'nclt'}"]
    from spl.config import parse_set_flags

    cfg = load_config("nclt", overrides=parse_set_flags(sets))
    assert reproduce.reproduce(cfg, sets=sets, report_root=tmp_path / "reports") == 1
    out = capsys.readouterr().out
    assert "[01_decode] FAILED in cell" in out and "MissingInputError" in out
    executed = sorted(p.name for p in (cfg.run_dir / "notebooks").iterdir())
    assert executed == ["01_decode.ipynb"]  # kept, and nothing after it ran
