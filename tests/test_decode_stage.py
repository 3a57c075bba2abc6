"""Stage 01_decode on fixture sessions: schema, poses, skips, caching, atomicity, CLI."""

from __future__ import annotations

import json
import os

import numpy as np
import pandas as pd
import pytest

from spl import stages
from spl.app.cli import main
from spl.config import load_config
from spl.errors import InputFormatError
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.pipeline import run_stage
from spl.stages.scans.stage import SCAN_COLUMNS
from tests.conftest import T0


def _config(tmp_path, nclt_root, **extra):
    overrides = {
        "data.source": "nclt",
        "data.root": str(nclt_root),
        "output_root": str(tmp_path / "runs"),
        "workers": 1,
        **extra,
    }
    return load_config("nclt", overrides=overrides)


def test_writes_the_design_schema_for_every_session(tmp_path, nclt_root):
    cfg = _config(tmp_path, nclt_root)
    result = run_stage(stages.DECODE, Run.create(cfg), progress=False, figures=False)
    scans = pd.read_parquet(cfg.run_dir / stages.DECODE.name / "scans.parquet")
    assert list(scans.columns) == SCAN_COLUMNS
    assert scans["utime"].dtype == np.int64
    assert scans.groupby("session").size().to_dict() == {"2012-05-26": 6, "2012-08-04": 4}
    assert (scans["n_points"] == 200).all()
    assert result.counts == {"2012-05-26": 6, "2012-08-04": 4}
    first = scans[scans.session == "2012-05-26"].iloc[2]
    assert first.x == pytest.approx(0.2) and first.yaw == pytest.approx(0.0, abs=1e-9)
    summary = pd.read_csv(cfg.run_dir / stages.DECODE.name / "sessions.csv")
    row = summary.set_index("session").loc["2012-05-26"]
    assert row.scans == 6 and row.duration_s == pytest.approx(0.5) and row.path_length_m == pytest.approx(0.5)
    manifest = json.loads((cfg.run_dir / "manifest.json").read_text())
    assert manifest["stages"][stages.DECODE.name]["counts"]["2012-08-04"] == 4
    assert manifest["seed"] == cfg.seed and "numpy" in manifest["versions"]
    assert (cfg.run_dir / "config.yaml").exists()
    assert os.readlink(cfg.run_dir.parent / "latest") == cfg.run_dir.name


def test_stride_and_max_scans(tmp_path, nclt_root):
    cfg = _config(tmp_path, nclt_root, **{"decode.scan_stride": 2, "decode.max_scans": 2})
    run = Run.create(cfg)
    run_stage(stages.DECODE, run, progress=False, figures=False)
    scans = catalog.scans(run)
    assert scans.groupby("session").size().to_dict() == {"2012-05-26": 2, "2012-08-04": 2}
    np.testing.assert_array_equal(np.diff(scans[scans.session == "2012-05-26"].utime), [200_000])


def test_bad_scans_are_skipped_counted_and_named(tmp_path, nclt_root):
    scan_dir = nclt_root / "2012-05-26" / "velodyne_sync"
    files = sorted(scan_dir.iterdir())
    files[1].write_bytes(files[1].read_bytes()[:-3])  # truncated
    files[2].write_bytes(b"")  # empty
    cfg = _config(tmp_path, nclt_root)
    result = run_stage(stages.DECODE, Run.create(cfg), progress=False, figures=False)
    assert result.counts["2012-05-26"] == 4
    assert result.skipped["counts"]["2012-05-26"] == {"unreadable scan file": 2}
    examples = " ".join(result.skipped["examples"]["2012-05-26"]["unreadable scan file"])
    assert files[1].name in examples and "not a multiple of 8" in examples and "empty" in examples
    strict = _config(tmp_path, nclt_root, **{"decode.on_bad_scan": "raise", "run_id": "strict"})
    with pytest.raises(InputFormatError, match="2 unreadable scan"):
        run_stage(stages.DECODE, Run.create(strict), progress=False, figures=False)
    assert not (strict.run_dir / stages.DECODE.name / "scans.parquet").exists()


def test_unchanged_inputs_reuse_the_stage_and_changes_recompute(tmp_path, nclt_root):
    cfg = _config(tmp_path, nclt_root)
    assert not run_stage(stages.DECODE, Run.create(cfg), progress=False, figures=False).reused
    assert run_stage(stages.DECODE, Run.create(cfg), progress=False, figures=False).reused
    assert not run_stage(stages.DECODE, Run.create(cfg), force=True, progress=False, figures=False).reused
    changed = _config(tmp_path, nclt_root, **{"decode.max_scans": 3})
    assert not run_stage(stages.DECODE, Run.create(changed), progress=False, figures=False).reused
    (nclt_root / "2012-05-26" / "velodyne_sync" / f"{T0 + 100_000}.bin").unlink()
    result = run_stage(stages.DECODE, Run.create(changed), progress=False, figures=False)
    assert not result.reused and result.counts["2012-05-26"] == 3


def test_a_crash_leaves_no_half_written_artifact(tmp_path, nclt_root, monkeypatch):
    cfg = _config(tmp_path, nclt_root)

    def crash(self, *args, **kwargs):
        with open(args[0], "wb") as fh:  # a writer that dies halfway through
            fh.write(b"PAR1 partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(pd.DataFrame, "to_parquet", crash)
    with pytest.raises(KeyboardInterrupt):
        run_stage(stages.DECODE, Run.create(cfg), progress=False, figures=False)
    stage = cfg.run_dir / stages.DECODE.name
    assert list(stage.iterdir()) == []  # neither the artifact nor its temporary file
    monkeypatch.undo()
    assert not run_stage(
        stages.DECODE, Run.create(cfg), progress=False, figures=False
    ).reused  # no stale record to reuse


def test_process_pool_gives_the_same_table(tmp_path, nclt_root):
    one = _config(tmp_path, nclt_root, run_id="one")
    two = _config(tmp_path, nclt_root, run_id="two", workers=2)
    run_one, run_two = Run.create(one), Run.create(two)
    run_stage(stages.DECODE, run_one, progress=False, figures=False)
    run_stage(stages.DECODE, run_two, progress=False, figures=False)
    a, b = catalog.scans(run_one), catalog.scans(run_two)
    pd.testing.assert_frame_equal(a, b)


def test_cli_decode_and_clear_errors(tmp_path, nclt_root, capsys):
    base = [
        "--profile",
        "nclt",
        "--root",
        str(nclt_root),
        "--set",
        f"output_root={tmp_path / 'runs'}",
        "--set",
        "workers=1",
    ]
    assert main(["decode", *base]) == 0
    assert "2012-05-26: 6 rows" in capsys.readouterr().out
    assert main(["decode", *base]) == 0
    assert "reused" in capsys.readouterr().out
    assert main(["decode", *base, "--set", "decode.max_scans=-1"]) == 2
    assert "decode.max_scans must be >= 0" in capsys.readouterr().err
    assert main(["decode", "--profile", "nclt", "--root", str(tmp_path / "nowhere")]) == 2
    assert "velodyne_sync" in capsys.readouterr().err
