"""07_range_sweep's scans: positions/s cast and observed in-process against a pool of spawned workers.

    python benchmarks/bench_sweep.py [--run runs/paper] [--landmarks 40] [--workers 2] [--rank]

Uses the run's stages 01–04 (the sweep's targets and the twin it was cast from); places the
sensors for a seeded subset of landmarks, then casts and observes them once in this process
(the stage's caster, all cores for the ray casts) and once on `workers` spawned workers (one
thread each, the scene loaded once per worker, its start included), checks both wrote the same
bytes, and prints the ratio with each step's share of the in-process time. `--rank`: then every
method's ranking of those observations against 06's draws (one task per method and training seed,
in this process at `train.threads`), with its share of the ranking time and the seconds it would
take for the run's whole sweep (scaled by the landmarks swept; the database work of each task is
a fixed cost, so a few landmarks overstate it).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

from _profile import print_shares, step_shares

from spl import stages
from spl.runs.artifacts import Run
from spl.runs.pipeline import StageContext
from spl.stages.sweep import casting
from spl.stages.sweep import stage as sweep


class _Scratch(StageContext):
    folder: Path = Path(".")

    def output(self, name: str) -> Path:
        return self.folder / name


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", default="runs/paper")
    parser.add_argument("--landmarks", type=int, default=40)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rank", action="store_true", help="also time each method's ranking")
    args = parser.parse_args()
    run = Run.open(args.run)
    full = run.config
    config = dataclasses.replace(full, sweep=dataclasses.replace(full.sweep, max_landmarks=args.landmarks))
    from spl.twin.sensor_model import Caster

    start = time.perf_counter()
    world, routes, scene = sweep._test_world(config)
    caster = Caster(scene, config.twin)
    built = time.perf_counter() - start
    run = Run(config, run.dir)
    ctx = _Scratch(stages.RANGE_SWEEP, run, progress=False)
    targets, eligible = sweep.sweep_targets(ctx, world.poles)
    env = sweep._surroundings(config, world, routes[sweep._session_index(config)], caster)
    start = time.perf_counter()
    positions, _ = sweep.place_sensors(env, targets, config.sweep, config.seed)
    placed = time.perf_counter() - start
    print(f"{args.run}: world {built:.1f} s, placement {placed:.1f} s, {len(positions)} positions")
    rates, written = {}, {}
    for workers in (1, args.workers):
        ctx.folder = Path(tempfile.mkdtemp())
        ctx.run = Run(dataclasses.replace(config, workers=workers), run.dir)
        casting.POOL_MIN_POSITIONS = 1 if workers > 1 else len(positions) + 1
        start = time.perf_counter()
        sweep._observe_all(ctx, caster, scene, positions, targets)
        rates[workers] = len(positions) / (time.perf_counter() - start)
        written[workers] = (ctx.folder / "images.npy").read_bytes()
    assert written[1] == written[args.workers], "pooled and in-process images differ"
    print(f"in-process   {rates[1]:7.1f} positions/s")
    pooled = rates[args.workers]
    print(f"{args.workers} workers    {pooled:7.1f} positions/s   ratio {pooled / rates[1]:.2f}")
    ctx.folder = Path(tempfile.mkdtemp())
    ctx.run = Run(dataclasses.replace(config, workers=1), run.dir)
    casting.POOL_MIN_POSITIONS = len(positions) + 1
    observed = {}
    shares = step_shares(
        lambda: observed.update(frame=sweep._observe_all(ctx, caster, scene, positions, targets)),
        [
            ("cast (rays, foliage, NCLT grid)", "cast"),
            ("  Open3D ray casts", "_cast"),
            ("  the sector's rays", "sector_rays"),
            ("observe (both variants)", "observe"),
            ("  detection in the one scan", "detect_centre"),
            ("  cuts and Pole-Images", "image_cloud"),
        ],
    )
    print_shares(shares, "in-process, share of time per step:")
    if args.rank:
        swept = full.sweep.max_landmarks or eligible  # landmarks the run's own sweep observes
        rank_shares(ctx.run, observed["frame"], ctx.folder / "images.npy", min(swept, eligible) / len(targets))


def rank_shares(run: Run, observations, images: Path, scale: float) -> None:
    """Each method's ranking of the cast observations against 06's draws."""
    import torch

    from spl.descriptors.methods import available_methods, training_seeds
    from spl.retrieval import protocol
    from spl.runs import catalog
    from spl.stages.sweep import retrieval

    torch.set_num_threads(run.config.train.threads or 1)
    config = run.config
    database = catalog.draws(run)[0]
    database = database[database["database"] == config.evaluate.database_size]
    groups = protocol.landmark_groups(catalog.landmarks(run), catalog.split(run), config.unseen_session)
    shared = retrieval.RankInputs(
        run, observations.assign(landmarks=observations["landmark_id"].map(groups)), database, images
    )
    seconds = {}
    for method in available_methods(config, run, images_only=True):
        seeds = training_seeds(config, method)
        start = time.perf_counter()
        retrieval.rank_task(retrieval.RankTask(shared, method, *seeds[0], 0, len(observations)))
        seconds[method] = (time.perf_counter() - start) * len(seeds)  # every seed costs the same
    total = sum(seconds.values())
    print(f"ranking {len(observations)} observations, every method and seed: {total:.1f} s")
    for method, spent in seconds.items():
        print(f"  {method:<10}{100 * spent / total:5.1f} %   {spent * scale:7.0f} s for the whole sweep (one thread)")


if __name__ == "__main__":
    main()
