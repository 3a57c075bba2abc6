"""Detection throughput on a twin session: 1 and 2 workers against decode-only, same run.

    python benchmarks/bench_detect.py [--root data/twin/quick] [--session 2012-05-26]

Reports scans per second (every scan of the session is read once as part of its local map)
and the ratio to reading the same scans with the vectorised decoder alone.
"""

from __future__ import annotations

import argparse
import time

from spl import parallel
from spl.config import load_config
from spl.datasets.nclt import NCLTSession, read_scan
from spl.detect.maps import local_maps
from spl.detect.stage import LocalMapTask, detect_local_map


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default="data/twin/quick", help="NCLT-layout root (default: the quick twin)")
    parser.add_argument("--session", default="2012-05-26")
    args = parser.parse_args()
    cfg = load_config("quick", overrides={"data.root": args.root})
    session = NCLTSession(cfg.data_root, args.session)
    scans = session.poses()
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
    print(f"session {args.session} of {args.root}: {len(scans)} scans in {len(maps)} local maps, {n} detections")
    print(f"decode only            {decode_rate:8.1f} scans/s")
    for workers, rate in rates.items():
        print(f"detect, {workers} worker(s)     {rate:8.1f} scans/s  ratio to decode-only {rate / decode_rate:.3f}")
    print(f"speed-up 2 workers / 1 : {rates[2] / rates[1]:.2f}x   target: >= 20 scans/s with 2 workers")


if __name__ == "__main__":
    main()
