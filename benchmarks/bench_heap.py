"""glibc's default heap against the one `import spl` sets (spl/heap.py): seconds and kernel seconds
of a stage's pieces on a finished paper run, each in a fresh process, alternated.

    python benchmarks/bench_heap.py [--run runs/paper] [--queries 8192] [--positions 640] [--repeats 2]

The pieces: 07's ranking of the first `queries` sweep observations on the run's `workers`
(every method and seed, the stage's own function), 07's casting and observing of `positions`
sweep positions in one process, and one SL training epoch of 05 (the stage's loop pieces). Each
runs once with `SPL_MALLOC=default` (glibc's thresholds) and once with spl's, and both must give
the same bytes (a digest of the ranks, the images and rows, the trained weights); the ratio is
the default's seconds over spl's (medians of `repeats`).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import statistics
import subprocess
import sys
import time


def _rank(run_dir: str, n: int) -> str:
    import pandas as pd

    from spl.artifacts import Run
    from spl.sweep import retrieval

    run = Run.open(run_dir)
    observations = pd.read_parquet(run.dir / "07_range_sweep/observations.parquet").iloc[:n]
    ranks = retrieval.sweep_ranks(run, run.config, observations, run.dir / "07_range_sweep/images.npy")
    return hashlib.sha256(pd.util.hash_pandas_object(ranks).to_numpy().tobytes()).hexdigest()


def _cast(run_dir: str, n: int) -> str:
    import dataclasses

    import numpy as np

    from spl import stages
    from spl.artifacts import Run
    from spl.pipeline import StageContext
    from spl.sweep import casting
    from spl.sweep import stage as sweep
    from spl.twin.sensor_model import Caster

    run = Run.open(run_dir)
    config = dataclasses.replace(run.config, sweep=dataclasses.replace(run.config.sweep, max_landmarks=max(n // 32, 1)))
    run = Run(config, run.dir)
    world, routes, scene = sweep._test_world(config)
    caster = Caster(scene, config.twin, nthreads=1)
    targets, _ = sweep.sweep_targets(StageContext(stages.RANGE_SWEEP, run, progress=False), world.poles)
    env = sweep._surroundings(config, world, routes[sweep._session_index(config)], caster)
    positions, _ = sweep.place_sensors(env, targets, config.sweep, config.seed)
    casting.use_caster(caster, config)
    digest = hashlib.sha256()
    start = time.perf_counter()
    for chunk in casting.chunks(positions.iloc[:n], targets):
        _, images, rows = casting.observe_chunk(chunk)
        digest.update(np.ascontiguousarray(images).tobytes())
        digest.update(repr(rows).encode())
    _TIMED["seconds"] = time.perf_counter() - start  # the world's build is not the casting's
    return digest.hexdigest()


def _epoch(run_dir: str, _: int) -> str:
    import torch

    from spl import catalog
    from spl.artifacts import Run
    from spl.npy_rows import NpyRows
    from spl.stages import POLE_IMAGE
    from spl.train.loop import _epoch, build, set_threads
    from spl.train.stage import training_inputs

    run = Run.open(run_dir)
    config, cfg = run.config, run.config.train
    set_threads(cfg.threads)
    _, ts, _ = training_inputs(catalog.observations(run), config)
    encoder, objective = build("sl", cfg, ts.n_classes, config.seed)
    optimizer = torch.optim.Adam(list(encoder.parameters()) + list(objective.parameters()), lr=cfg.lr)
    images = NpyRows(run.input(POLE_IMAGE, "images.npy"))
    _epoch(encoder, objective, optimizer, images, ts, cfg, config.seed, 1, torch.device("cpu"))
    weights = b"".join(p.detach().numpy().tobytes() for p in encoder.parameters())
    return hashlib.sha256(weights).hexdigest()


PIECES = {"07 ranking": _rank, "07 casting": _cast, "05 SL epoch": _epoch}
_TIMED: dict = {}


def child(piece: str, run_dir: str, n: int) -> None:
    start = time.perf_counter()
    digest = PIECES[piece](run_dir, n)
    seconds = _TIMED.get("seconds", time.perf_counter() - start)
    usage = [resource.getrusage(who) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
    print(json.dumps({"seconds": seconds, "kernel": sum(u.ru_stime for u in usage), "digest": digest}))


def measure(piece: str, run_dir: str, n: int, default: bool) -> dict:
    env = dict(os.environ, SPL_PROGRESS="0")
    if default:
        env["SPL_MALLOC"] = "default"
    else:
        env.pop("SPL_MALLOC", None)
    out = subprocess.run(
        [sys.executable, __file__, "--child", piece, "--run", run_dir, "--n", str(n)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", default="runs/paper")
    parser.add_argument("--queries", type=int, default=8192)
    parser.add_argument("--positions", type=int, default=640)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--child", choices=list(PIECES), help=argparse.SUPPRESS)
    parser.add_argument("--n", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child, args.run, args.n)
        return
    sizes = {"07 ranking": args.queries, "07 casting": args.positions, "05 SL epoch": 0}
    print(f"{args.run}: each piece in a fresh process, glibc's heap (SPL_MALLOC=default) against spl's")
    for piece, n in sizes.items():
        runs = {True: [], False: []}
        for _ in range(args.repeats):
            for default in (True, False):
                runs[default].append(measure(piece, args.run, n, default))
        digests = {r["digest"] for rs in runs.values() for r in rs}
        assert len(digests) == 1, f"{piece}: the two heaps gave other bytes"
        old, new = (statistics.median(r["seconds"] for r in runs[d]) for d in (True, False))
        old_k, new_k = (statistics.median(r["kernel"] for r in runs[d]) for d in (True, False))
        print(
            f"  {piece:<12} default {old:7.1f} s ({old_k:5.1f} s in the kernel)   spl {new:7.1f} s "
            f"({new_k:5.1f} s)   ratio {old / new:.2f}"
        )


if __name__ == "__main__":
    main()
