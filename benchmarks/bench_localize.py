"""RANSAC of 08_localize: places per second, vectorised against one hypothesis at a time.

    python benchmarks/bench_localize.py [--places 200] [--poles 18] [--k 5]
    python benchmarks/bench_localize.py --run runs/paper [--workers 2]

Synthetic places like the paper profile's (18 poles in view, 5 candidates each, a third of the
poles' true landmark among them, the rest wrong): `spl.stages.localize.pose.ransac` (every pair
hypothesis's consensus in blocks of arrays) against the same search written per hypothesis, in
this process, on the same places. Prints places per second of each and their ratio, and checks
that both give the same inlier counts.

`--run`: the whole 08 stage on a run's 01–06, once in this process and once with its tasks
(method, training seed, draw) on `workers` forked workers, into scratch folders; checks that
both wrote the same places and tables and prints the seconds of each and their ratio. The
in-process run reads fpfh's scans in-process too (the stage's map follows `workers`), and runs
first, on a colder file cache: the ratio is the stage's, not the task pool's alone.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from spl.stages.localize.pose import hypothesis_poses, pair_hypotheses, ransac, rotation


def place(rng: np.random.Generator, poles: int, k: int):
    x, y, yaw = rng.uniform(-200, 200), rng.uniform(-200, 200), rng.uniform(-np.pi, np.pi)
    landmarks = rng.uniform(-30, 30, (poles, 2)) + [x, y]
    observed = (landmarks - [x, y]) @ rotation(yaw) + rng.normal(0, 0.1, (poles, 2))
    candidates = rng.uniform(-400, 400, (poles, k, 2))
    right = rng.random(poles) < 1 / 3
    candidates[np.flatnonzero(right), rng.integers(0, k, right.sum())] = landmarks[right]
    return observed, candidates


def ransac_one_at_a_time(observed, candidates, inlier_m):
    """The consensus of every pair hypothesis, one hypothesis per Python iteration."""
    pairs = pair_hypotheses(observed, candidates, inlier_m)
    best = 0
    for pair in pairs:
        yaw, t = hypothesis_poses(observed, candidates, pair[None, :])
        c, s = np.cos(yaw[0]), np.sin(yaw[0])
        placed = observed @ np.array([[c, -s], [s, c]]).T + t[0]
        dist = np.linalg.norm(placed[:, None, :] - candidates, axis=-1)
        best = max(best, int((np.nanmin(dist, axis=1) <= inlier_m).sum()))
    return best


def stage_seconds(run_dir: str, workers: int, folder: Path) -> float:
    """Seconds of 08's compute on the run with `workers`, its outputs written to `folder`."""
    from spl import stages
    from spl.runs.artifacts import Run
    from spl.runs.pipeline import StageContext, compute

    class Scratch(StageContext):
        def output(self, name: str) -> Path:
            return folder / name

    run = Run.open(run_dir)
    run = Run(dataclasses.replace(run.config, workers=workers), run.dir)
    start = time.perf_counter()
    compute(Scratch(stages.LOCALIZE, run, progress=False))
    return time.perf_counter() - start


def stage_ratio(run_dir: str, workers: int) -> None:
    with tempfile.TemporaryDirectory() as one, tempfile.TemporaryDirectory() as pooled:
        alone = stage_seconds(run_dir, 1, Path(one))
        shared = stage_seconds(run_dir, workers, Path(pooled))
        for name in ("places.parquet", "localize_breakdown.csv", "localize_paired.csv"):
            assert (Path(one) / name).read_bytes() == (Path(pooled) / name).read_bytes(), f"{name} differs"
    print(f"08_localize on {run_dir}: the same places and tables")
    print(f"  in this process: {alone:7.1f} s")
    print(f"  {workers} workers:       {shared:7.1f} s")
    print(f"  ratio: {alone / shared:.2f} x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--places", type=int, default=200)
    parser.add_argument("--poles", type=int, default=18)
    parser.add_argument("--k", type=int, default=5)
    parser.add_argument("--run", help="time the whole 08 stage on this run instead")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    if args.run:
        stage_ratio(args.run, args.workers)
        return
    rng = np.random.default_rng(0)
    places = [place(rng, args.poles, args.k) for _ in range(args.places)]
    start = time.perf_counter()
    fixes = [ransac(o, c, 1.0, 3, 20000, np.random.default_rng(i)) for i, (o, c) in enumerate(places)]
    vectorised = time.perf_counter() - start
    start = time.perf_counter()
    loops = [ransac_one_at_a_time(o, c, 1.0) for o, c in places]
    looped = time.perf_counter() - start
    assert [f.inliers for f in fixes] == loops, "the two searches disagree"
    found = np.mean([f.found for f in fixes]) * 100
    print(f"{args.places} places, {args.poles} poles in view, {args.k} candidates each ({found:.0f} % fixed)")
    print(f"  vectorised ransac:      {args.places / vectorised:8.1f} places/s")
    print(f"  one hypothesis at once: {args.places / looped:8.1f} places/s")
    print(f"  ratio: {looped / vectorised:.1f} x")


if __name__ == "__main__":
    main()
