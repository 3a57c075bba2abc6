"""Detection throughput on a twin session: 1 and 2 workers against decode-only, same run.

    python benchmarks/bench_detect.py [--root data/twin/quick] [--session 2012-05-26] [--scans N]

`--scans N` takes N consecutive scans from the middle of the session (0: all of it): on the
paper twin (`spl synth --profile paper`), `--root data/twin/paper --scans 200` measures the
full-size world at a bounded cost. Reports scans per second (every scan of the stretch is read
once as part of its local map), the ratio to reading the same scans with the vectorised
decoder alone, and the share of the single-worker time spent in each step (profiled apart).
"""

from __future__ import annotations

import argparse
import os
import time

import pandas as pd
from _profile import print_shares, step_shares

from spl.compute import parallel
from spl.config import load_config
from spl.datasets.nclt import NCLTSession, read_scan
from spl.geometry.local_maps import local_maps
from spl.stages.detect.stage import LocalMapTask, detect_local_map

#: The steps of one local map, as (label, function name in the profile).
STEPS = [
    ("read + decode scans", "read_scan"),
    ("scans to W (load_local_map less reading)", "load_local_map"),
    ("extract_poles, all of it", "extract_poles"),
    ("  ground height", "ground_height"),
    ("  core labelling (ndimage.label)", "label"),
    ("  free-ring summed-area table", "_summed_area"),
    ("  canopy sectors", "canopy_sectors"),
    ("  centre and radius fit", "fit_centre_radius"),
    ("  ufunc.at scatter (minimum/maximum)", "at"),
]


def middle_stretch(scans: pd.DataFrame, n: int) -> pd.DataFrame:
    """`n` consecutive scans from the middle of a session (all of them if n is 0 or more)."""
    if n <= 0 or n >= len(scans):
        return scans
    start = (len(scans) - n) // 2
    return scans.iloc[start : start + n].reset_index(drop=True)


def detect_shares(tasks: list[LocalMapTask]) -> dict[str, float]:
    """Share of the single-worker detection time in each of STEPS; reading is taken out of
    load_local_map so that its line is the transform to W alone."""
    shares = step_shares(lambda: [detect_local_map(t) for t in tasks], STEPS)
    shares[STEPS[1][0]] -= shares[STEPS[0][0]]
    return shares


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default="data/twin/quick", help="NCLT-layout root (default: the quick twin)")
    parser.add_argument("--session", default="2012-05-26")
    parser.add_argument("--scans", type=int, default=0, help="consecutive scans from the middle (0: all)")
    args = parser.parse_args()
    cfg = load_config("quick", overrides={"data.root": args.root})
    session = NCLTSession(cfg.data_root, args.session)
    scans = middle_stretch(session.poses(), args.scans)
    for path in scans["path"]:
        read_scan(path)  # warm the page cache
    start = time.perf_counter()
    for path in scans["path"]:
        read_scan(path)
    decode_rate = len(scans) / (time.perf_counter() - start)
    maps = local_maps(scans, cfg.detect.window_m, cfg.detect.max_window_scans)
    tasks = [LocalMapTask(scans.iloc[m], cfg.detect, cfg.robot.min_return_range) for m in maps]
    rates = {}
    for workers in (1, 2):
        start = time.perf_counter()
        n = sum(len(found) for found, _ in parallel.imap(detect_local_map, tasks, workers=workers, progress=False))
        rates[workers] = len(scans) / (time.perf_counter() - start)
    shares = detect_shares(tasks)
    print(
        f"session {args.session} of {args.root}: {len(scans)} scans in {len(maps)} local maps "
        f"({len(scans) / len(maps):.1f} scans per map), {n} detections, load average {os.getloadavg()[0]:.1f}"
    )
    print(f"decode only            {decode_rate:8.1f} scans/s")
    for workers, rate in rates.items():
        print(f"detect, {workers} worker(s)     {rate:8.1f} scans/s  ratio to decode-only {rate / decode_rate:.3f}")
    print(f"speed-up 2 workers / 1 : {rates[2] / rates[1]:.2f}x   target: >= 60 scans/s with 2 workers")
    print_shares(shares, "share of the 1-worker time (profiled):")


if __name__ == "__main__":
    main()
