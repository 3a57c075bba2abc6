"""The Dask backend of spl.compute.parallel: the same outputs as the local pool, a killed worker survived,
clear errors for an unreachable scheduler or data a worker cannot see, no Dask for `local`."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from spl import stages
from spl.config import ParallelConfig, load_config
from spl.runs.artifacts import Run
from spl.runs.digests import digest
from spl.runs.pipeline import run_stage

pytest.importorskip("distributed")

PER_SCAN = (stages.DECODE, stages.DETECT, stages.TRACK, stages.POLE_IMAGE)
OUTPUTS = (
    ("01_decode", "scans.parquet"),
    ("02_detect", "detections.parquet"),
    ("03_track", "observations.parquet"),
    ("04_pole_image", "images.npy"),
    ("04_pole_image", "image_stats.parquet"),
)


def _config(root: Path, tmp: Path, name: str, **parallel):
    """The quick profile on the small twin, 2 workers, run `name`, with these `parallel.*` settings."""
    overrides = {f"parallel.{k}": v for k, v in parallel.items()}
    return load_config(
        "quick",
        overrides={
            "twin.max_scans": 80,
            "data.root": str(root),
            "output_root": str(tmp / "runs"),
            "run_id": name,
            "workers": 2,
            **overrides,
        },
    )


def _run(root: Path, tmp: Path, name: str, through=PER_SCAN, **parallel) -> Path:
    run = Run.create(_config(root, tmp, name, **parallel))
    for stage in through:
        run_stage(stage, run, progress=False, figures=False)
    return run.dir


def _kill_a_busy_worker(client, task: str, wait_s: float, after_s: float = 0.0):
    """(an Event set once done, the thread): SIGKILL the first worker seen processing a task whose
    key holds `task` ("" any), `after_s` after seeing it, within `wait_s`."""
    killed = threading.Event()

    def kill() -> None:
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            busy = [a for a, keys in client.processing().items() if any(task in k for k in keys)]
            if busy:
                time.sleep(after_s)
                pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                os.kill(pid, signal.SIGKILL)
                killed.set()
                return
            time.sleep(0.01)

    killer = threading.Thread(target=kill, daemon=True)
    killer.start()
    return killed, killer


#: 05-08 on the cluster: one task per training job, sweep chunk and localization task.
WHOLE = (*PER_SCAN, stages.TRAIN, stages.EVALUATE, stages.RANGE_SWEEP, stages.LOCALIZE)
LATER_OUTPUTS = (
    ("05_train", "sl/seed0/embeddings.npy"),
    ("05_train", "cl/seed0/embeddings.npy"),
    ("05_train", "random/seed0/embeddings.npy"),
    ("06_range_analysis", "recall_by_range.csv"),
    ("07_range_sweep", "images.npy"),
    ("07_range_sweep", "occluded_images.npy"),
    ("07_range_sweep", "ranks.parquet"),
    ("07_range_sweep", "occluded_ranks.parquet"),
    ("08_localize", "places.parquet"),
    ("08_localize", "localize_paired.csv"),
)


@pytest.fixture(scope="module")
def whole_local(small_twin, tmp_path_factory) -> Path:
    """The quick study 01-08 on the small twin, on the local pool of 2 workers."""
    return _run(small_twin, tmp_path_factory.mktemp("whole"), "local", through=WHOLE)


def test_training_the_sweep_and_localization_on_dask_write_what_the_local_pool_writes(
    small_twin, whole_local, tmp_path
):
    dask = _run(small_twin, tmp_path, "dask", through=WHOLE, backend="dask")
    for stage, name in LATER_OUTPUTS:
        assert (whole_local / stage / name).exists(), f"{stage}/{name}: the test compares nothing"
        assert digest(dask / stage / name) == digest(whole_local / stage / name), f"{stage}/{name}"


def test_a_worker_killed_during_training_changes_nothing(small_twin, whole_local, tmp_path):
    from spl.compute import dask_backend

    cfg = _config(small_twin, tmp_path, "killed_in_05", backend="dask")
    run = Run.create(cfg)
    for stage in PER_SCAN:
        run_stage(stage, run, progress=False, figures=False)
    client = dask_backend.client(cfg.parallel, cfg.workers)
    killed, killer = _kill_a_busy_worker(client, task="set_up_and_run", wait_s=120, after_s=1.0)  # into its epochs
    run_stage(stages.TRAIN, run, progress=False, figures=False)
    killer.join(timeout=5)
    assert killed.is_set(), "no training worker was busy to kill: the test did not test anything"
    for name in ("sl/seed0/embeddings.npy", "cl/seed0/embeddings.npy"):
        assert digest(run.dir / "05_train" / name) == digest(whole_local / "05_train" / name), name


def test_a_worker_runs_a_maps_set_up_once_before_its_tasks(monkeypatch):
    from spl.compute import dask_backend

    calls = []
    monkeypatch.setattr(dask_backend, "_SET_UP", set())
    out = [dask_backend._set_up_and_run(abs, item, "map-1", calls.append, ("scene",)) for item in (-1, -2)]
    out += [dask_backend._set_up_and_run(abs, -3, "map-2", calls.append, ("other",))]
    assert out == [1, 2, 3] and calls == ["scene", "other"]


def test_dask_writes_what_the_local_pool_writes(small_twin, tmp_path):
    local = _run(small_twin, tmp_path, "local")
    dask = _run(small_twin, tmp_path, "dask", backend="dask")
    for stage, name in OUTPUTS:
        assert digest(dask / stage / name) == digest(local / stage / name), f"{stage}/{name}"


def test_a_worker_killed_during_detection_changes_nothing(small_twin, tmp_path):
    from spl.compute import dask_backend

    local = _run(small_twin, tmp_path, "undisturbed")
    cfg = _config(small_twin, tmp_path, "killed", backend="dask", max_in_flight=2)
    run = Run.create(cfg)
    run_stage(stages.DECODE, run, progress=False, figures=False)
    client = dask_backend.client(cfg.parallel, cfg.workers)
    killed, killer = _kill_a_busy_worker(client, task="", wait_s=60)
    run_stage(stages.DETECT, run, progress=False, force=True)
    killer.join(timeout=5)
    assert killed.is_set(), "no worker was busy to kill: the test did not test anything"
    assert digest(run.dir / "02_detect" / "detections.parquet") == digest(local / "02_detect" / "detections.parquet")


def test_an_unreachable_scheduler_is_a_clear_error_within_seconds():
    from spl.compute.dask_backend import DaskBackendError, client

    backend = ParallelConfig(backend="dask", scheduler="tcp://127.0.0.1:9", connect_timeout_s=2.0)
    start = time.monotonic()
    with pytest.raises(DaskBackendError, match=r"tcp://127\.0\.0\.1:9"):
        client(backend, 1)
    assert time.monotonic() - start < 15


def test_a_worker_that_cannot_see_the_sessions_fails_at_the_start(tmp_path):
    from spl.compute import parallel
    from spl.compute.dask_backend import DaskBackendError

    backend = ParallelConfig(backend="dask")
    with pytest.raises(DaskBackendError, match=r"cannot read .*nowhere.*same path"):
        parallel.check_reachable(backend, 2, [tmp_path / "nowhere"])
    parallel.check_reachable(backend, 2, [tmp_path])  # a folder every local worker sees


def test_bad_parallel_settings_name_the_key():
    from spl.errors import ConfigError

    with pytest.raises(ConfigError, match="parallel.backend must be one of local, dask"):
        load_config("quick", overrides={"parallel.backend": "ray"}).validate()
    with pytest.raises(ConfigError, match="parallel.scheduler must be a scheduler address"):
        load_config("quick", overrides={"parallel.scheduler": "localhost"}).validate()
    for bad in ("GPU", "GPU=none", "=1", "GPU=0"):
        with pytest.raises(ConfigError, match="parallel.train_resources must be NAME=AMOUNT"):
            load_config("quick", overrides={"parallel.train_resources": bad}).validate()
    ok = load_config("quick", overrides={"parallel.train_resources": "GPU=1, MEMORY=2e9"}).parallel
    assert ok.resources_of_training() == {"GPU": 1.0, "MEMORY": 2e9}
    assert load_config("quick").parallel.resources_of_training() == {}


def test_the_local_backend_never_imports_dask(tmp_path):
    code = (
        "import sys\n"
        "from spl.app import cli, reproduce\n"
        "from spl.compute import parallel\n"
        "from spl.runs import pipeline\n"
        "from spl.config import load_config\n"
        "cfg = load_config('quick')\n"
        "assert list(parallel.imap(abs, [-1, -2], workers=2, backend=cfg.parallel, progress=False)) == [1, 2]\n"
        "parallel.check_reachable(cfg.parallel, 2, ['/'])\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tmp_path)
    assert out.stdout.strip() == "[]"


def test_the_twin_cast_on_dask_has_the_same_bytes(small_twin, tmp_path):
    from spl.twin import synth

    cfg = load_config("quick", overrides={"twin.max_scans": 80, "parallel.backend": "dask"})
    synth(cfg.twin, tmp_path, cfg.data.sessions, seed=cfg.seed, workers=2, progress=False, parallel=cfg.parallel)
    for date in cfg.data.sessions:
        for sub in ("velodyne_sync", "labels"):
            ours = sorted((tmp_path / date / sub).iterdir())
            theirs = sorted((small_twin / date / sub).iterdir())
            assert [p.name for p in ours] == [p.name for p in theirs] and ours
            assert all(a.read_bytes() == b.read_bytes() for a, b in zip(ours, theirs)), f"{date}/{sub}"


def test_a_scan_that_fails_in_its_task_is_counted_like_on_the_local_pool(small_twin, tmp_path):
    """A scan that cannot be read inside a worker's task is skipped and counted in the manifest,
    as the local pool counts it (the run goes on)."""
    import shutil

    root = tmp_path / "twin"
    shutil.copytree(small_twin, root)
    skipped = {}
    for backend in ("local", "dask"):
        cfg = _config(root, tmp_path, backend, backend=backend)
        run = Run.create(cfg)
        run_stage(stages.DECODE, run, progress=False, figures=False)
        victim = sorted((root / cfg.data.sessions[0] / "velodyne_sync").iterdir())[40]
        kept = victim.read_bytes()
        victim.write_bytes(kept[:13])  # truncated after 01_decode read it
        try:
            run_stage(stages.DETECT, run, progress=False, figures=False)
        finally:
            victim.write_bytes(kept)
        skipped[backend] = run.recorded(stages.DETECT)["skipped"]
    assert skipped["dask"] == skipped["local"] and any(skipped["local"]["counts"].values())
