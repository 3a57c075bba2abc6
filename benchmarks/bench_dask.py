"""Dask's overhead: a profile's stages on the local pool against Dask, same run.

    python benchmarks/bench_dask.py [--profile quick] [--root data/twin/<profile>] [--workers 2] [--repeat 2]
                                    [--stages detect,image,train,sweep,localize]

    python benchmarks/bench_dask.py --profile fullrate --stages detect,image --repeat 1   # 10 Hz, ~10 min

Runs the study once per backend in fresh run folders under a temporary directory, first with
`parallel.backend: local` (`workers` processes), then with `dask` (a LocalCluster of `workers`
processes, started before timing: a run starts it once), then times each asked stage's compute
again (figures left out) and prints its seconds for each backend and the ratio of Dask's time to
the local pool's (scans or images per second for 02 and 04). The best of `--repeat` runs counts
(the machine's other load only adds time).
"""

from __future__ import annotations

import argparse
import shutil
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
    if stage is stages.TRAIN:  # its jobs resume from a finished encoder's checkpoint: train them again
        for folder in (run.dir / stage.name).glob("*/seed*"):
            shutil.rmtree(folder)
    start = time.perf_counter()
    module.compute(StageContext(stage, run, force=True, progress=False))
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="quick", help="the study's profile (default: quick)")
    parser.add_argument("--root", default=None, help="NCLT-layout root (default: the profile's twin)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--stages", default="detect,image,train,sweep,localize", help="verbs of the timed stages")
    args = parser.parse_args()
    timed = [stages.BY_VERB[verb] for verb in args.stages.split(",")]
    last = max(stages.STAGES.index(s) for s in timed)
    with tempfile.TemporaryDirectory() as tmp:
        seconds: dict[str, dict[str, float]] = {}
        work: dict[str, int] = {}
        for backend in ("local", "dask"):
            cfg = load_config(
                args.profile,
                overrides={
                    "data.root": str(Path(args.root or f"data/twin/{args.profile}").resolve()),
                    "output_root": tmp,
                    "run_id": backend,
                    "workers": args.workers,
                    "parallel.backend": backend,
                },
            )
            run = Run.create(cfg)
            for stage in stages.STAGES[: last + 1]:  # inputs of the timed stages (and the cluster's start)
                run_stage(stage, run, progress=False, figures=False)
            seconds[backend] = {stage.name: min(_time_stage(stage, run) for _ in range(args.repeat)) for stage in timed}
            work[stages.DETECT.name] = len(catalog.scans(run))  # every scan is read once, in its local map
            work[stages.POLE_IMAGE.name] = int(sum(c.get("images", 0) for c in _counts(run, stages.POLE_IMAGE)))
    print(f"{args.profile} profile, {args.workers} workers, best of {args.repeat}")
    for name in (stage.name for stage in timed):
        local, dask = seconds["local"][name], seconds["dask"][name]
        unit = {stages.DETECT.name: "scans", stages.POLE_IMAGE.name: "images"}.get(name)
        rates = (
            (f" ({work[name] / local:7.0f} {unit}/s)", f" ({work[name] / dask:7.0f} {unit}/s)") if unit else ("", "")
        )
        ratio = f"dask / local = {dask / local:.2f}x"
        print(f"{name:18s} local {local:7.2f} s{rates[0]}   dask {dask:7.2f} s{rates[1]}   {ratio}")


def _counts(run: Run, stage) -> list[dict]:
    run_stage(stage, run, progress=False)  # recorded counts of the last compute
    counts = (run.recorded(stage) or {}).get("counts", {})
    return [v for v in counts.values() if isinstance(v, dict)]


if __name__ == "__main__":
    main()
