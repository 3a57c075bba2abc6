"""Disk space (spl/compute/disk.py): a stage that will not fit is refused before it starts, naming the
stage, the folder, the bytes needed and free; a write that fails for want of space ends in one line
naming the stage, the file and the cause, with nothing partial left; a rerun with space writes the
bytes a run that never failed writes. The full disk is a fake (a free-space reading, a file whose
writes fail), so the test needs no small filesystem."""

from __future__ import annotations

import errno

import numpy as np
import pytest

from spl import stages
from spl.app.cli import main
from spl.compute import disk
from spl.runs.artifacts import Run
from spl.runs.atomic import NpyRowWriter, atomic_path
from spl.runs.pipeline import run_stage
from tests.test_cache import _config, _write_observations


def _prepared(tmp_path, nclt_root) -> Run:
    run = Run.create(_config(tmp_path, nclt_root))
    run_stage(stages.DECODE, run, progress=False)
    _write_observations(run)
    return run


def _leftovers(folder) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if p.is_file() and ".tmp-" in p.name)


def test_a_stage_that_will_not_fit_is_refused_before_it_starts(tmp_path, nclt_root, monkeypatch):
    run = _prepared(tmp_path, nclt_root)
    monkeypatch.setattr(disk, "free_bytes", lambda folder: 10_000)
    with pytest.raises(disk.DiskSpaceError) as caught:
        run_stage(stages.POLE_IMAGE, run, progress=False)
    text = str(caught.value)
    assert text.startswith("04_pole_image needs about ") and "10.0 kB are free" in text
    assert str(run.dir / "04_pole_image") in text
    assert not run.path(stages.POLE_IMAGE, "images.npy").exists() and run.recorded(stages.POLE_IMAGE) is None


def test_04s_estimate_is_its_images(tmp_path, nclt_root):
    run = _prepared(tmp_path, nclt_root)
    result = run_stage(stages.POLE_IMAGE, run, progress=False)
    images = run.path(stages.POLE_IMAGE, "images.npy").stat().st_size
    from spl.runs.pipeline import StageContext
    from spl.stages.pole_image import stage

    estimate = stage.estimate_bytes(StageContext(stages.POLE_IMAGE, run))
    assert images <= estimate * disk.MARGIN and estimate <= images * 1.05, (estimate, images)
    assert result.outputs


class FullDisk:
    """A file whose writes fail as a full disk's do (the OSError names no file)."""

    def __init__(self, real, after: int):
        self.real, self.left = real, after

    def write(self, data):
        if self.left <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.left -= 1
        return self.real.write(data)

    def __getattr__(self, name):
        return getattr(self.real, name)


def test_a_write_that_fails_ends_in_one_line_and_leaves_nothing(tmp_path, nclt_root, monkeypatch, capsys):
    run = _prepared(tmp_path, nclt_root)
    opened = NpyRowWriter.__init__

    def filling(self, path, shape, dtype):
        opened(self, path, shape, dtype)
        self._file = FullDisk(self._file, after=1)

    monkeypatch.setattr(NpyRowWriter, "__init__", filling)
    monkeypatch.setenv("SPL_PROGRESS", "0")  # the error is the one line of the command's own
    argv = ["image", "--profile", "nclt", "--run-id", run.dir.name]
    argv += ["--set", f"data.root={nclt_root}", "--set", f"output_root={tmp_path / 'runs'}", "--set", "workers=1"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("spl image: error: 04_pole_image: writing ")
    assert f"{run.dir / '04_pole_image' / 'images.npy'} failed: No space left on device" in err
    assert "nothing partial was kept" in err
    assert not run.path(stages.POLE_IMAGE, "images.npy").exists() and not _leftovers(run.dir)
    assert run.recorded(stages.POLE_IMAGE) is None

    monkeypatch.setattr(NpyRowWriter, "__init__", opened)  # space again: the bytes of a clean run
    run_stage(stages.POLE_IMAGE, run, progress=False)
    clean = Run.create(_config(tmp_path / "clean", nclt_root))
    run_stage(stages.DECODE, clean, progress=False)
    _write_observations(clean)
    run_stage(stages.POLE_IMAGE, clean, progress=False)
    retried, never_failed = (r.path(stages.POLE_IMAGE, "images.npy").read_bytes() for r in (run, clean))
    assert retried == never_failed


def test_a_table_written_atomically_names_its_file_when_the_disk_is_full(tmp_path, monkeypatch):
    target = tmp_path / "out" / "table.csv"

    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(disk.DiskSpaceError) as caught, disk.writing("06_range_analysis", tmp_path):
        with atomic_path(target) as tmp:
            tmp.write_text("partial")
            full(None)
    assert f"writing {target} failed" in str(caught.value)
    assert not target.exists() and not _leftovers(tmp_path)


def test_other_errors_pass_through_and_the_names_are_read_back():
    with pytest.raises(PermissionError), disk.writing("01_decode", "/"):
        raise PermissionError(errno.EACCES, "Permission denied", "/x")
    assert disk.final_name("/a/b/.images.npy.tmp-123") == "/a/b/images.npy"
    assert disk.final_name("/a/b/images.npy") == "/a/b/images.npy"
    assert disk.is_no_space(OSError("IOError: No space left on device"))  # pyarrow keeps no errno
    assert [disk.size_text(n) for n in (512, 2_500, 3_400_000, 2.8e9)] == ["512 B", "2.5 kB", "3.4 MB", "2.8 GB"]


def test_a_row_writers_error_names_its_file(tmp_path):
    path = tmp_path / "rows.npy"
    with NpyRowWriter(path, (4, 3), np.uint8) as writer:
        writer._file = FullDisk(writer._file, after=0)
        with pytest.raises(OSError) as caught:
            writer.write(np.arange(2), np.zeros((2, 3), np.uint8))
        writer._file = writer._file.real
    assert caught.value.errno == errno.ENOSPC and caught.value.filename == str(path)


def test_the_twin_is_refused_before_a_scan_is_cast(tmp_path, monkeypatch):
    from spl.twin.writer import BYTES_PER_SCAN, synth
    from tests.test_twin import SEED, SESSIONS, tiny

    seen = []
    monkeypatch.setattr(disk, "free_bytes", lambda folder: seen.append(folder) or 3 * BYTES_PER_SCAN)
    out = tmp_path / "twin"
    with pytest.raises(disk.DiskSpaceError, match=r"^the twin \(spl synth\) needs about .* in .*twin and 1.5 MB"):
        synth(tiny(), out, SESSIONS, SEED, progress=False)
    assert not list(out.glob("*/velodyne_sync/*.bin")) and seen == [out]
