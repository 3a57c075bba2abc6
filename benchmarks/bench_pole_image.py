"""Pole-Image throughput: images per second of the 04_pole_image stage vs decoding the same scans.

Copies of the real NCLT scan get random poses and `--per-scan` observations each (pole centres
uniform over the 3-30 m disc about the sensor, as poles on a campus are); the stage then runs
on the process pool exactly as in a study (parquet in, memmap out). The decode-only rate is
the same scans read on the same pool, expressed in images per second (scans/s x per-scan).
The page cache is warmed first so the comparison is of computing, not of the disk. On a
shared machine the wall rates fall with the load average (printed); the in-process CPU rate
(workers=1, CPU seconds of this process) does not, and x workers is what free cores give.

    python benchmarks/bench_pole_image.py [--scans 400] [--per-scan 24] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from spl import stages
from spl.compute import parallel
from spl.config import load_config
from spl.datasets.nclt import read_scan
from spl.runs.artifacts import Run
from spl.runs.pipeline import StageContext, run_stage
from spl.stages.pole_image import stage

REAL_SCAN = (
    Path(__file__).resolve().parent.parent / "spl/data/nclt_sample/2012-01-15/velodyne_sync/1326652795280148.bin"
)
SESSIONS = ["2012-05-26", "2012-08-04"]


def _n_points(path: str) -> int:
    return len(read_scan(path))


def make_inputs(root: Path, n_scans: int, per_scan: int, seed: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    """scans.parquet and observations.parquet rows for `n_scans` copies of the real scan."""
    rng = np.random.default_rng(seed)
    scan_dir = root / "scans"
    scan_dir.mkdir(parents=True)
    utime = 1_326_652_795_280_148 + np.arange(n_scans, dtype=np.int64) * 100_000
    paths = []
    for u in utime:
        paths.append(str(scan_dir / f"{u}.bin"))
        shutil.copyfile(REAL_SCAN, paths[-1])
    scans = pd.DataFrame(
        {
            "session": np.where(np.arange(n_scans) < n_scans // 2, *SESSIONS),
            "utime": utime,
            "path": paths,
            "n_points": 23_546,
            "x": rng.uniform(-300, 300, n_scans),
            "y": rng.uniform(-300, 300, n_scans),
            "z": rng.uniform(-5, 5, n_scans),
            "roll": 0.0,
            "pitch": 0.0,
            "yaw": rng.uniform(-np.pi, np.pi, n_scans),
        }
    )
    rep = np.repeat(np.arange(n_scans), per_scan)
    rng_m = np.sqrt(rng.uniform(3**2, 30**2, len(rep)))
    bearing = rng.uniform(-np.pi, np.pi, len(rep))
    obs = pd.DataFrame(
        {
            "obs_id": np.arange(len(rep), dtype=np.int64),
            "session": scans.session.to_numpy()[rep],
            "utime": utime[rep],
            "track_id": rng.integers(0, 50 * per_scan, len(rep)),
            "landmark_id": -1,
            "x": scans.x.to_numpy()[rep] + rng_m * np.cos(bearing),
            "y": scans.y.to_numpy()[rep] + rng_m * np.sin(bearing),
            "range": rng_m,
            "bearing": bearing,
            "n_points": 0,
            "is_spl": False,
        }
    )
    return scans, obs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=400)
    parser.add_argument("--per-scan", type=int, default=24, help="observations per scan (the twin's median: 24)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=2, help="best of this many runs per variant")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        scans, obs = make_inputs(root, args.scans, args.per_scan)
        base = {
            "output_root": str(root / "runs"),
            "run_id": "bench",
            "workers": args.workers,
            "data.sessions": SESSIONS,
        }
        run = Run.create(load_config("quick", overrides=base))
        run.stage_dir(stages.DECODE)
        run.stage_dir(stages.TRACK)
        scans.to_parquet(run.path(stages.DECODE, "scans.parquet"), index=False)
        obs.to_parquet(run.path(stages.TRACK, "observations.parquet"), index=False)
        for p in scans.path:
            Path(p).read_bytes()  # warm the page cache

        n_images = len(obs)
        best = np.inf
        for _ in range(args.repeats):
            start = time.perf_counter()
            sum(parallel.imap(_n_points, scans.path.tolist(), workers=args.workers, chunksize=4, progress=False))
            best = min(best, time.perf_counter() - start)
        decode_rate = n_images / best

        rates = {}
        variants = [
            ("max_height, ground=track (default: 2 passes)", {}),
            ("max_height, ground=sensor (1 pass)", {"image.ground": "sensor"}),
            ("iris,       ground=track", {"image.encoding": "iris"}),
            ("count,      ground=track", {"image.encoding": "count"}),
        ]
        for name, extra in variants:
            cfg = load_config("quick", overrides={**base, **extra})
            seconds = min(
                run_stage(stages.POLE_IMAGE, Run.create(cfg), force=True, progress=False).seconds
                for _ in range(args.repeats)
            )
            rates[name] = n_images / seconds
        images_mb = n_images * cfg.image.rows * cfg.image.cols / 1e6
        cfg = load_config("quick", overrides={**base, "workers": 1})
        cpu = np.inf
        for _ in range(args.repeats):
            ctx = StageContext(stages.POLE_IMAGE, Run.create(cfg), force=True, progress=False)
            start = time.process_time()
            stage.compute(ctx)  # the stage's computation alone (run_stage would also draw its figures)
            cpu = min(cpu, time.process_time() - start)

    print(
        f"{args.scans} copies of the real NCLT scan (23,546 points), {args.per_scan} observations each "
        f"= {n_images} images ({images_mb:.0f} MB), workers={args.workers}, best of {args.repeats}, "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    print(f"decode only (same scans, same pool)      {decode_rate:10.0f} images/s")
    for name, rate in rates.items():
        print(f"{name:<41}{rate:10.0f} images/s   ratio to decode-only {rate / decode_rate:6.3f}")
    print(f"in-process CPU rate (default, workers=1)   {n_images / cpu:10.0f} images per CPU-second")
    default = next(iter(rates.values()))
    print(f"target >= 2000 images/s on 2 cores: {'met' if default >= 2000 else 'NOT met'} ({default:.0f} images/s)")


if __name__ == "__main__":
    main()
