"""What the stage's memory sampler costs (spl/compute/memory.py): its CPU time beside two busy workers.

    python benchmarks/bench_memory.py [--seconds 20] [--workers 2] [--megabytes 600]

Each worker imports torch (as 05's training workers do: the libraries' mappings are part of what
the kernel walks), holds `--megabytes` resident and makes and frees 8 MB arrays in a loop, as a
training step makes its activations. The stage's process watches the tree with `PeakMemory` as
the pipeline does (PSS read when a process came or went or grew by `MARGIN`, or every `REFRESH` seconds) against the
baseline measured in the same run: PSS read at every tick (`refresh=0`, the sampler before it read
only when the process tree changed). Printed: the sampler's CPU seconds (this process: its thread is the only thing
that runs here while the workers work), the PSS reads per tick, the peak each saw, and the ratio.
"""

from __future__ import annotations

import argparse
import multiprocessing
import resource
import time

import numpy as np

from spl.compute.memory import PeakMemory


def busy_worker(args: tuple[float, int]) -> int:
    seconds, megabytes = args
    import torch  # noqa: F401  (its mappings, as a training worker has them)

    held = np.ones(megabytes * 2**20 // 8)
    end, made = time.monotonic() + seconds, 0
    while time.monotonic() < end:
        block = np.ones(2**20)  # 8 MB, touched
        made += int(block[::4096].sum() > 0)
    return made + int(held[0])


def sampled(seconds: float, workers: int, megabytes: int, refresh: float | None) -> tuple[float, PeakMemory]:
    """CPU seconds of this process while `workers` busy workers run under the sampler."""
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(workers) as pool:
        pool.map(abs, range(workers))  # started and imported before the clock runs
        before = resource.getrusage(resource.RUSAGE_SELF)
        kwargs = {} if refresh is None else {"refresh": refresh}
        with PeakMemory(**kwargs) as peak:
            pool.map(busy_worker, [(seconds, megabytes)] * workers, chunksize=1)
        after = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--megabytes", type=int, default=600)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    results: dict[str, list[tuple[float, PeakMemory]]] = {"every tick": [], "when it can grow": []}
    for _ in range(args.repeats):  # alternated: the machine's speed drifts
        results["every tick"].append(sampled(args.seconds, args.workers, args.megabytes, refresh=0.0))
        results["when it can grow"].append(sampled(args.seconds, args.workers, args.megabytes, refresh=None))
    for name, runs in results.items():
        cpu = np.median([c for c, _ in runs])
        reads = sum(p.reads for _, p in runs) / max(sum(p.ticks for _, p in runs), 1)
        peak = np.median([p.bytes for _, p in runs]) / 2**20
        print(
            f"PSS read {name:17s}: sampler {cpu:6.2f} CPU s per {args.seconds:.0f} s "
            f"({100 * cpu / args.seconds:4.1f} % of a core), {reads:4.2f} reads per tick, peak {peak:,.0f} MB"
        )
    base = np.median([c for c, _ in results["every tick"]])
    new = np.median([c for c, _ in results["when it can grow"]])
    print(f"ratio (every tick / when it can grow): {base / max(new, 1e-9):.1f}")


if __name__ == "__main__":
    main()
