"""The cache on content (spl/runs/pipeline.py, spl/runs/artifacts.py): a stage's key takes the digests of the
upstream outputs it reads (not their keys) and its code from its imports; recorded outputs are
checked before they are reused or read; records of the earlier format still load.

The runs are 01_decode on the two fixture sessions and 04_pole_image on observations written by
hand into 03_track (a folder without a record), with the code fingerprints taken from a copy of
spl/ that a test edits (`code.SPL_ROOT` pointed at it): the checkout itself is never touched.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from spl import stages
from spl.app.cli import main
from spl.config import load_config
from spl.datasets.nclt import read_scan
from spl.errors import ChangedInputError, UndeclaredInputError
from spl.geometry.frames import body_to_world
from spl.runs import code, fingerprints
from spl.runs.artifacts import STAGE_RECORD, ChangedOutputWarning, Run, computing
from spl.runs.code import code_fingerprint, module_sources
from spl.runs.fingerprints import file_sha256
from spl.runs.pipeline import run_stage, stage_code, stage_sources
from tests.conftest import write_fixture_session

SPL = code.SPL_ROOT


def _spl_copy(tmp_path: Path, name: str = "clone") -> Path:
    """The package's sources at another path (a fresh clone's layout: no caches, no data)."""
    root = tmp_path / name / "spl"
    shutil.copytree(SPL, root, ignore=shutil.ignore_patterns("__pycache__", "data", "*.pyc"))
    return root


def _append_comment(root: Path, source: str) -> None:
    with open(root / source, "a") as fh:
        fh.write("\n# a comment: the code does what it did\n")


# --------------------------------------------------------------------------- code from imports


def test_each_stage_code_is_the_modules_it_imports():
    code = {stage.name: set(stage_sources(stage)) for stage in stages.STAGES}
    shared = {
        "__init__.py",
        "runs/pipeline.py",
        "runs/artifacts.py",
        "compute/machine.py",
        "config/__init__.py",
        "config/sections.py",
    }
    for stage in stages.STAGES:
        mine = code[stage.name]
        assert shared | {stage.module.removeprefix("spl.").replace(".", "/") + ".py"} <= mine, stage.name
        assert not [s for s in mine if s.endswith("figures.py")], stage.name  # redrawing never recomputes
        assert "stages/__init__.py" not in mine  # the registry is declarations
    assert {
        "stages/scans/stage.py",
        "datasets/nclt.py",
        "geometry/frames.py",
        "geometry/sensor.py",
        "compute/parallel.py",
    } <= code[stages.DECODE.name]
    assert {"geometry/frames.py", "geometry/sensor.py", "datasets/nclt.py", "geometry/local_maps.py"} <= code[
        stages.DETECT.name
    ]
    four = {
        "geometry/frames.py",
        "poles/imaging.py",
        "poles/scan_images.py",
        "stages/pole_image/stage.py",
        "datasets/nclt.py",
        "runs/catalog.py",
    }
    assert four <= code[stages.POLE_IMAGE.name]
    assert {"encoders/model.py", "stages/train/stage.py", "descriptors/raw.py"} <= code[stages.TRAIN.name]
    assert {"retrieval/protocol.py", "descriptors/fpfh.py", "poles/scan_images.py"} <= code[stages.EVALUATE.name]
    # 07 imports the twin's writer inside a function, and the modules the hand list used to name
    assert {"twin/writer.py", "twin/sensor_model.py", "extractors/extractor.py", "descriptors/methods.py"} <= code[
        stages.RANGE_SWEEP.name
    ]
    assert not {
        s
        for s in code[stages.DECODE.name]
        if s.startswith(("stages/detect/", "stages/pole_image/", "stages/train/", "twin/"))
    }
    assert not {
        s for s in code[stages.DETECT.name] if s.startswith(("stages/track/", "stages/pole_image/", "stages/train/"))
    }


def test_imports_are_followed_relative_inside_functions_and_not_into_figures(tmp_path):
    root = tmp_path / "spl"
    files = {
        "__init__.py": "",
        "stages/__init__.py": "",
        "shared.py": "import numpy\n",
        "lazy.py": "",
        "figures.py": "from spl import plotted\n",
        "plotted.py": "",
        "a/__init__.py": "",
        "a/helper.py": "",
        "a/sub/__init__.py": "from .deep import thing\n",
        "a/sub/deep.py": "thing = 1\n",
        "a/stage.py": (
            "from . import helper\nfrom .sub import thing\nfrom ..shared import x\nfrom spl import stages, figures\n"
            "from spl.a.figures import plot\n\n\ndef compute():\n    import spl.lazy\n"
        ),
        "a/figures.py": "from spl import plotted\n",
        "unused.py": "",
    }
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    assert module_sources("spl.a.stage", root=root) == (
        "__init__.py",
        "a/__init__.py",
        "a/helper.py",
        "a/stage.py",
        "a/sub/__init__.py",
        "a/sub/deep.py",
        "lazy.py",
        "shared.py",
    )
    assert set(module_sources("spl.a.figures", figures=True, root=root)) == {
        "__init__.py",
        "a/__init__.py",
        "a/figures.py",
        "plotted.py",
    }


def test_the_code_fingerprint_is_the_same_in_a_fresh_clone(tmp_path):
    """Neither the checkout's path nor the order of files on disk enters it."""
    one, two = _spl_copy(tmp_path, "one"), _spl_copy(tmp_path, "two")
    for stage in stages.STAGES:
        sources = stage_sources(stage)
        assert module_sources(stage.module, root=one) == sources
        assert code_fingerprint(sources, root=one) == code_fingerprint(sources, root=two) == stage_code(stage)
        assert code_fingerprint(reversed(sources)) == stage_code(stage)


@pytest.mark.parametrize("shared", ["geometry/frames.py", "poles/imaging.py", "config/sections.py"])
def test_a_shared_module_changes_the_code_of_exactly_the_stages_that_import_it(tmp_path, shared, monkeypatch):
    before = {stage.name: stage_code(stage) for stage in stages.STAGES}
    importers = {stage.name for stage in stages.STAGES if shared in stage_sources(stage)}
    monkeypatch.setattr(code, "SPL_ROOT", _spl_copy(tmp_path))
    assert {stage.name: stage_code(stage) for stage in stages.STAGES} == before
    _append_comment(code.SPL_ROOT, shared)
    changed = {stage.name for stage in stages.STAGES if stage_code(stage) != before[stage.name]}
    assert changed == importers
    if shared == "geometry/frames.py":  # the hand list had frames.py in 01's code only
        assert {stages.DECODE.name, stages.DETECT.name, stages.POLE_IMAGE.name} <= changed
    if shared == "poles/imaging.py":  # 06, 07 and 08 describe fpfh's cut with it
        assert changed == {stages.POLE_IMAGE.name, stages.EVALUATE.name, stages.RANGE_SWEEP.name, stages.LOCALIZE.name}


# --------------------------------------------------------------------------- runs: 01 and 04


def _config(tmp_path: Path, nclt_root: Path, **extra):
    overrides = {
        "data.source": "nclt",
        "data.root": str(nclt_root),
        "output_root": str(tmp_path / "runs"),
        "workers": 1,
        **extra,
    }
    return load_config("nclt", overrides=overrides)


def _write_observations(run: Run) -> None:
    """03_track/observations.parquet by hand (no record): two observations per scan near its points."""
    scans = pd.read_parquet(run.input(stages.DECODE, "scans.parquet"))
    rng = np.random.default_rng(0)
    rows = []
    for s in scans.itertuples():
        world = body_to_world(read_scan(s.path).xyz, np.array([s.x, s.y, s.z]), np.array([s.roll, s.pitch, s.yaw]))
        for i, (x, y) in enumerate(world[rng.choice(len(world), 2, replace=False), :2] + [0.031, 0.047]):
            rows.append(
                dict(session=s.session, utime=s.utime, track_id=i, landmark_id=-1, x=x, y=y, n_points=5, is_spl=True)
                | {"range": float(np.hypot(x - s.x, y - s.y)), "bearing": float(np.arctan2(y - s.y, x - s.x))}
            )
    obs = pd.DataFrame(rows)
    obs.insert(0, "obs_id", np.arange(len(obs), dtype=np.int64))
    run.stage_dir(stages.TRACK)
    obs.to_parquet(run.path(stages.TRACK, "observations.parquet"), index=False)


def _run_01_and_04(tmp_path, nclt_root, **extra) -> tuple[Run, dict[str, bool]]:
    run = Run.create(_config(tmp_path, nclt_root, **extra))
    reused = {stages.DECODE.name: run_stage(stages.DECODE, run, progress=False).reused}
    if not run.path(stages.TRACK, "observations.parquet").exists():
        _write_observations(run)
    reused[stages.POLE_IMAGE.name] = run_stage(stages.POLE_IMAGE, run, progress=False).reused
    return run, reused


@pytest.fixture
def studied(tmp_path, nclt_root, monkeypatch):
    """01 and 04 computed with their code taken from a copy of spl/ (`code.SPL_ROOT`)."""
    monkeypatch.setattr(code, "SPL_ROOT", _spl_copy(tmp_path))
    run, reused = _run_01_and_04(tmp_path, nclt_root)
    assert not any(reused.values())
    return run


def test_outputs_are_digested_once_when_written(studied):
    run = studied
    for stage in (stages.DECODE, stages.POLE_IMAGE):
        record = run.recorded(stage)
        assert set(record["output_digests"]) == set(record["outputs"]) and record["outputs"]
        for name, digest in record["output_digests"].items():
            path = run.dir / stage.name / name
            assert digest["size"] == path.stat().st_size and digest["sha256"] == file_sha256(path)
        assert run.manifest()["stages"][stage.name]["output_digests"] == record["output_digests"]
        assert isinstance(record["input_fingerprint"], str) and record["digest_seconds"] >= 0


def test_a_code_change_that_keeps_the_outputs_recomputes_that_stage_only(studied, tmp_path, nclt_root):
    """01's code changes, its outputs do not: 01 is computed again, 04 reused (under keys chained
    on keys it was computed again); a change of 01's outputs does recompute 04."""
    _append_comment(code.SPL_ROOT, "stages/scans/stage.py")
    decoded = studied.recorded(stages.DECODE)
    run, reused = _run_01_and_04(tmp_path, nclt_root)
    assert reused == {stages.DECODE.name: False, stages.POLE_IMAGE.name: True}
    assert run.recorded(stages.DECODE)["cache_key"] != decoded["cache_key"]  # a new key, the same bytes
    sha256 = {n: d["sha256"] for n, d in run.recorded(stages.DECODE)["output_digests"].items()}
    assert sha256 == {n: d["sha256"] for n, d in decoded["output_digests"].items()}
    assert _run_01_and_04(tmp_path, nclt_root)[1] == {stages.DECODE.name: True, stages.POLE_IMAGE.name: True}
    strict = _run_01_and_04(tmp_path, nclt_root, **{"decode.on_bad_scan": "raise"})[1]  # no bad scan: same bytes
    assert strict == {stages.DECODE.name: False, stages.POLE_IMAGE.name: True}
    write_fixture_session(nclt_root, "2012-05-26", n_scans=6, seed=1, speed=2.0)  # other poses: other bytes
    assert _run_01_and_04(tmp_path, nclt_root)[1] == {stages.DECODE.name: False, stages.POLE_IMAGE.name: False}


def test_a_shared_module_recomputes_the_stages_that_import_it(studied, tmp_path, nclt_root):
    _append_comment(code.SPL_ROOT, "poles/imaging.py")  # 04's, not 01's
    assert _run_01_and_04(tmp_path, nclt_root)[1] == {stages.DECODE.name: True, stages.POLE_IMAGE.name: False}
    _append_comment(code.SPL_ROOT, "geometry/frames.py")  # both import it
    assert _run_01_and_04(tmp_path, nclt_root)[1] == {stages.DECODE.name: False, stages.POLE_IMAGE.name: False}


def test_an_edited_figures_module_redraws_without_recomputing(studied, tmp_path, nclt_root):
    figures = studied.dir / stages.POLE_IMAGE.name / "figures" / "_figures.json"
    before = json.loads(figures.read_text())["key"]
    _append_comment(code.SPL_ROOT, "stages/pole_image/figures.py")
    assert _run_01_and_04(tmp_path, nclt_root)[1] == {stages.DECODE.name: True, stages.POLE_IMAGE.name: True}
    assert json.loads(figures.read_text())["key"] != before


def test_a_stage_run_without_figures_draws_them_when_next_asked(tmp_path, nclt_root):
    run = Run.create(_config(tmp_path, nclt_root))
    bare = run_stage(stages.DECODE, run, progress=False, figures=False)
    folder = run.dir / stages.DECODE.name / "figures"
    assert not folder.exists() and bare.figures == []
    drawn = run_stage(stages.DECODE, run, progress=False)
    assert drawn.reused and drawn.figures and all((run.dir / stages.DECODE.name / f).exists() for f in drawn.figures)
    assert json.loads((run.dir / "manifest.json").read_text())["stages"][stages.DECODE.name]["figures"] == drawn.figures


# --------------------------------------------------------------------------- outputs checked


def _truncate(path: Path) -> None:
    with open(path, "r+b") as fh:
        fh.truncate(path.stat().st_size // 2)


def test_a_truncated_output_is_computed_again_by_its_stage(studied, tmp_path, nclt_root):
    images = studied.dir / stages.POLE_IMAGE.name / "images.npy"
    good = images.read_bytes()
    _truncate(images)
    with pytest.warns(
        ChangedOutputWarning, match=r"images\.npy: recorded [\d,]+ bytes, sha256 \w+, found [\d,]+ bytes"
    ):
        reused = _run_01_and_04(tmp_path, nclt_root)[1]
    assert reused == {stages.DECODE.name: True, stages.POLE_IMAGE.name: False}
    assert images.read_bytes() == good


def test_a_downstream_stage_refuses_a_changed_input_before_reading_it(studied, capsys):
    """The report of the bug: a half-truncated images.npy was `reused` by `spl image`, and `spl train
    --force` then died in numpy ("mmap length is greater than file size")."""
    images = studied.dir / stages.POLE_IMAGE.name / "images.npy"
    recorded = studied.recorded(stages.POLE_IMAGE)["output_digests"]["images.npy"]
    _truncate(images)
    cfg = studied.config
    flags = ["--profile", "nclt", "--set", "data.source=nclt", "--set", f"data.root={cfg.data.root}"]
    flags += ["--set", f"output_root={cfg.output_root}", "--set", "workers=1"]
    assert main(["train", "--force", *flags]) == 2
    err = capsys.readouterr().err
    assert f"{images}: recorded {recorded['size']:,} bytes, sha256 {recorded['sha256'][:12]}" in err
    assert (
        f"found {images.stat().st_size:,} bytes" in err and f"Run `spl image` (stage {stages.POLE_IMAGE.name})" in err
    )
    assert not (studied.dir / stages.TRAIN.name / "split.parquet").exists()  # nothing computed
    with pytest.raises(ChangedInputError, match="images.npy"):  # reused or not: it is not read
        run_stage(stages.TRAIN, studied, progress=False)
    with pytest.warns(ChangedOutputWarning):
        assert main(["image", *flags]) == 0
    assert f"{stages.POLE_IMAGE.name}: done" in capsys.readouterr().out  # rewritten, not `reused`
    assert studied.changed(stages.POLE_IMAGE) == []


def test_a_stage_that_fails_midway_keeps_a_record_its_outputs_no_longer_match(studied):
    import spl.stages.pole_image.stage as pole_image

    def dies_halfway(ctx):
        ctx.output("images.npy").write_bytes(b"\x93NUMPY half")
        raise RuntimeError("killed")

    with pytest.MonkeyPatch.context() as patch, pytest.raises(RuntimeError, match="killed"):
        patch.setattr(pole_image, "compute", dies_halfway)
        run_stage(stages.POLE_IMAGE, studied, force=True, progress=False)
    with pytest.raises(ChangedInputError, match=r"images\.npy: recorded [\d,]+ bytes, sha256 \w+, found 11 bytes"):
        studied.check_inputs(stages.TRAIN)
    with pytest.warns(ChangedOutputWarning, match="images.npy"):
        assert not run_stage(stages.POLE_IMAGE, studied, progress=False).reused
    studied.check_inputs(stages.TRAIN)


def test_an_edit_of_the_same_size_is_found_by_its_sha256(studied):
    stats = studied.dir / stages.POLE_IMAGE.name / "image_stats.parquet"
    data = bytearray(stats.read_bytes())
    data[len(data) // 2] ^= 0xFF
    stats.write_bytes(bytes(data))
    found = file_sha256(stats)[:12]
    recorded = studied.recorded(stages.POLE_IMAGE)["output_digests"]["image_stats.parquet"]["sha256"][:12]
    assert studied.changed(stages.POLE_IMAGE) == [
        f"{stats}: recorded {len(data):,} bytes, sha256 {recorded}, found {len(data):,} bytes, sha256 {found}"
    ]
    with pytest.raises(ChangedInputError, match="image_stats.parquet"):
        studied.check_inputs(stages.TRAIN)
    stats.unlink()
    assert studied.changed(stages.POLE_IMAGE) == [
        f"{stats}: recorded {len(data):,} bytes, sha256 {recorded}, found no file"
    ]


def test_a_large_output_is_hashed_again_only_where_its_time_moved(studied, monkeypatch):
    """Above `VERIFY_SHA256_BYTES` a reused output is checked by size, and by sha256 where its
    modification time is not the recorded one; an edit that restores the time is not seen."""
    monkeypatch.setattr(fingerprints, "VERIFY_SHA256_BYTES", 0)
    images = studied.dir / stages.POLE_IMAGE.name / "images.npy"
    st = images.stat()
    data = bytearray(images.read_bytes())
    data[-1] ^= 0xFF
    images.write_bytes(bytes(data))
    assert len(studied.changed(stages.POLE_IMAGE)) == 1  # a new time: hashed, found
    os.utime(images, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert studied.changed(stages.POLE_IMAGE) == []  # the cost of not hashing 2.8 GB at every reuse


# --------------------------------------------------------------------------- records and reads


def test_a_diagnostic_output_is_not_in_the_digests_later_stages_key_on(studied):
    """01's fidelity scorecard is read by reports only: a change of it recomputes nothing after 01,
    a change of any other output does."""
    assert set(stages.DECODE.diagnostics) == {"fidelity.csv", "fidelity_per_laser.csv"}
    path = studied.dir / stages.DECODE.name / STAGE_RECORD
    record = json.loads(path.read_text())
    before = studied.upstream_fingerprint(stages.DECODE)
    digests = record["output_digests"]
    digests["fidelity.csv"] = {**digests["sessions.csv"], "sha256": "1" * 64}
    path.write_text(json.dumps(record))
    assert studied.upstream_fingerprint(stages.DECODE) == before
    digests["fidelity.csv"]["sha256"] = "2" * 64  # the scorecard changed again
    path.write_text(json.dumps(record))
    assert studied.upstream_fingerprint(stages.DECODE) == before
    digests["sessions.csv"] = {**digests["sessions.csv"], "sha256": "3" * 64}
    path.write_text(json.dumps(record))
    assert studied.upstream_fingerprint(stages.DECODE) != before


def test_a_record_of_the_earlier_format_loads_and_is_computed_again(studied, tmp_path, nclt_root):
    """Written before digests: it loads, nothing crashes, it is not reused (even under its own key),
    a later stage takes its folder's names, sizes and times, and nothing is checked against it."""
    path = studied.dir / stages.DECODE.name / STAGE_RECORD
    record = json.loads(path.read_text())
    for field in ("output_digests", "input_fingerprint", "digest_seconds"):
        del record[field]
    path.write_text(json.dumps(record))
    assert studied.recorded(stages.DECODE)["cache_key"] == record["cache_key"]
    assert studied.changed(stages.DECODE) is None and studied.cached(stages.DECODE, record["cache_key"]) is None
    assert set(studied.upstream_fingerprint(stages.DECODE)) == {"n_files", "sha256"}
    studied.check_inputs(stages.POLE_IMAGE)
    assert _run_01_and_04(tmp_path, nclt_root)[1] == {stages.DECODE.name: False, stages.POLE_IMAGE.name: True}
    assert "output_digests" in studied.recorded(stages.DECODE)


def test_a_stage_reads_only_the_stages_it_declares(studied):
    with computing(stages.TRAIN):
        assert studied.input(stages.POLE_IMAGE, "images.npy").exists()  # declared
        studied.path(stages.TRAIN, "split.parquet")  # its own
        with pytest.raises(UndeclaredInputError, match=f"{stages.TRAIN.name} reads {stages.DECODE.name}/scans"):
            studied.input(stages.DECODE, "scans.parquet")
    assert studied.input(stages.DECODE, "scans.parquet").exists()  # outside a computation: anyone


def test_the_registry_is_not_a_stage_code(tmp_path, monkeypatch):
    """A caption, a figure or a new stage in spl/stages/__init__.py recomputes nothing."""
    before = {stage.name: stage_code(stage) for stage in stages.STAGES}
    monkeypatch.setattr(code, "SPL_ROOT", _spl_copy(tmp_path))
    _append_comment(code.SPL_ROOT, "stages/__init__.py")
    assert {stage.name: stage_code(stage) for stage in stages.STAGES} == before
