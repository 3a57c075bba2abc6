"""Dask's overhead: 02_detect and 04_pole_image on the quick profile, local pool against Dask, same run.

    python benchmarks/bench_dask.py [--root data/twin/quick] [--workers 2] [--repeat 2]

Runs the two stages end to end (`run_stage`, figures left out) in fresh run folders under a
temporary directory, first with `parallel.backend: local` (`workers` processes), then with
`dask` (a LocalCluster of `workers` processes, started before timing: a run starts it once),
and prints scans (local maps / images) per second for each and the ratio of Dask's time to the
local pool's. The best of `--repeat` runs counts (the machine's other load only adds time).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from spl import stages
from spl.config import load_config
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.pipeline import StageContext, run_stage


def _time_stage(stage, run: Run) -> float:
    module = __import__(stage.module, fromlist=["compute"])
    start = time.perf_counter()
    module.compute(StageContext(stage, run, force=True, progress=False))
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default="data/twin/quick", help="NCLT-layout root (default: the quick twin)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        seconds: dict[str, dict[str, float]] = {}
        work: dict[str, int] = {}
        for backend in ("local", "dask"):
            cfg = load_config(
                "quick",
                overrides={
                    "data.root": str(Path(args.root).resolve()),
                    "output_root": tmp,
                    "run_id": backend,
                    "workers": args.workers,
                    "parallel.backend": backend,
                },
            )
            run = Run.create(cfg)
            for stage in (stages.DECODE, stages.DETECT, stages.TRACK):
                run_stage(stage, run, progress=False)  # inputs of the timed stages (and the cluster's start)
            seconds[backend] = {
                stage.name: min(_time_stage(stage, run) for _ in range(args.repeat))
                for stage in (stages.DETECT, stages.POLE_IMAGE)
            }
            work[stages.DETECT.name] = len(catalog.scans(run))  # every scan is read once, in its local map
            work[stages.POLE_IMAGE.name] = int(sum(c.get("images", 0) for c in _counts(run, stages.POLE_IMAGE)))
    print(f"quick profile, {args.workers} workers, best of {args.repeat}")
    for name in (stages.DETECT.name, stages.POLE_IMAGE.name):
        local, dask = seconds["local"][name], seconds["dask"][name]
        unit = "scans" if name == stages.DETECT.name else "images"
        print(
            f"{name:14s} local {local:6.2f} s ({work[name] / local:7.0f} {unit}/s)   "
            f"dask {dask:6.2f} s ({work[name] / dask:7.0f} {unit}/s)   dask / local = {dask / local:.2f}x"
        )


def _counts(run: Run, stage) -> list[dict]:
    run_stage(stage, run, progress=False)  # recorded counts of the last compute
    counts = (run.recorded(stage) or {}).get("counts", {})
    return [v for v in counts.values() if isinstance(v, dict)]


if __name__ == "__main__":
    main()
