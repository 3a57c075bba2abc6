"""glibc's default heap against the one 05's training and 07's ranking workers set (spl/compute/heap.py):
seconds and kernel seconds on a finished paper run, each piece in a fresh process, alternated.

    python benchmarks/bench_heap.py [--run runs/paper] [--queries 8192] [--epochs 6] [--repeats 2]

07 ranking: the first `queries` sweep observations on the run's `workers` (every method and seed,
the stage's own function). 05 training: an SL and a CL encoder at once on two spawned workers set up as
05's are, `epochs` epochs of the run's training set through 05's loop (validated every
`train.validate_every`). Each once with `SPL_MALLOC=default` (glibc's thresholds) and once with the
workers' own, both giving the same bytes (a digest of the ranks, of the weights); the ratio is the
default's seconds over the workers' (medians of `repeats`). The kernel seconds are the process's
and its workers'.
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

    from spl.runs.artifacts import Run
    from spl.stages.sweep import retrieval

    run = Run.open(run_dir)
    observations = pd.read_parquet(run.dir / "07_range_sweep/observations.parquet").iloc[:n]
    ranks = retrieval.sweep_ranks(run, run.config, observations, run.dir / "07_range_sweep/images.npy")
    return hashlib.sha256(pd.util.hash_pandas_object(ranks).to_numpy().tobytes()).hexdigest()


def _train(run_dir: str, epochs: int) -> str:
    from spl.compute import parallel
    from spl.runs.artifacts import Run

    threads = Run.open(run_dir).config.train.threads
    digests = parallel.imap_spawned(
        _train_one,
        [(run_dir, method, epochs) for method in ("sl", "cl")],
        workers=2,
        initializer=parallel.fixed_worker_threads,
        initargs=(threads,),
        env=parallel.PASSIVE_OPENMP,
        keep_freed_memory=True,  # as 05 runs them
    )
    return hashlib.sha256("".join(digests).encode()).hexdigest()


def _train_one(args: tuple[str, str, int]) -> str:
    """`epochs` epochs of one method as 05 trains it; a digest of the weights."""
    import torch

    from spl.runs import catalog
    from spl.runs.artifacts import Run
    from spl.runs.npy_rows import NpyRows
    from spl.stages import POLE_IMAGE
    from spl.stages.train.loop import _epoch, build, validate
    from spl.stages.train.stage import training_inputs

    run_dir, method, epochs = args
    run = Run.open(run_dir)
    config, cfg = run.config, run.config.train
    images = NpyRows(run.input(POLE_IMAGE, "images.npy"))
    _, ts, validation = training_inputs(catalog.observations(run), config)
    encoder, objective = build(method, cfg, ts.n_classes, config.seed)
    optimizer = torch.optim.Adam(list(encoder.parameters()) + list(objective.parameters()), lr=cfg.lr)
    for epoch in range(1, epochs + 1):
        _epoch(encoder, objective, optimizer, images, ts, cfg, config.seed, epoch, torch.device("cpu"))
        if validation is not None and epoch % cfg.validate_every == 0:
            validate(encoder, images, validation, cfg.eval_batch)
    return hashlib.sha256(b"".join(v.numpy().tobytes() for v in encoder.state_dict().values())).hexdigest()


PIECES = {"05 training": _train, "07 ranking": _rank}


def child(piece: str, run_dir: str, n: int) -> None:
    start = time.perf_counter()
    digest = PIECES[piece](run_dir, n)
    seconds = time.perf_counter() - start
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
    parser.add_argument("--epochs", type=int, default=6)
    parser.add_argument("--pieces", nargs="+", choices=list(PIECES), default=list(PIECES))
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--child", choices=list(PIECES), help=argparse.SUPPRESS)
    parser.add_argument("--n", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child, args.run, args.n)
        return
    sizes = {"05 training": args.epochs, "07 ranking": args.queries}
    print(f"{args.run}: each piece in a fresh process, glibc's heap (SPL_MALLOC=default) against spl's")
    for piece in args.pieces:
        n = sizes[piece]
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
