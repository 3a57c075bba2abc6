"""03_track throughput: tracking (detections/s) and observation extraction (scans/s) against
decode-only `read_scan` of the same scans, measured in the same run (page cache warmed first).

Reads the scans and tracks of an existing run (default runs/latest, which must have 01-03):

    python benchmarks/bench_track.py [--run runs/latest] [--scans 200] [--workers 1]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from spl.compute import parallel
from spl.datasets.nclt import read_scan
from spl.poles.observations import cut_scan, scan_tasks, sensor_positions
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.stages.track.stage import session_windows
from spl.stages.track.tracker import track_detections


def best_of(fn, repeats: int) -> float:
    """Shortest wall time of `repeats` calls (s)."""
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", default="runs/latest", help="run folder with 01_decode, 02_detect, 03_track")
    parser.add_argument("--scans", type=int, default=200, help="scans of the training session to time")
    parser.add_argument("--workers", type=int, default=1, help="processes for the pooled timing (1 = in-process only)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    run = Run.open(Path(args.run))
    cfg = run.config
    scans_all = catalog.scans(run)
    detections = catalog.detections(run)
    tracks = catalog.tracks(run)
    date = cfg.train_session

    # Tracking: the whole session, detections per second.
    s_scans = scans_all[scans_all["session"] == date].sort_values("utime").reset_index(drop=True)
    s_det = detections[detections["session"] == date].sort_values(["utime", "det_id"]).reset_index(drop=True)
    windows = session_windows(s_scans, s_det, cfg.detect.window_m, cfg.detect.max_window_scans, "detections")
    t_track = best_of(lambda: track_detections(s_det, windows, cfg.track, cfg.detect.max_range), args.repeats)
    print(
        f"tracking {date}: {len(s_det)} detections in {len(windows)} windows: {t_track * 1e3:.0f} ms "
        f"({len(s_det) / t_track:,.0f} detections/s)"
    )

    # Observations: the same scans decoded only, then decoded and cut, one process.
    scans = s_scans.iloc[: args.scans].reset_index(drop=True)
    s_tracks = tracks[tracks["session"] == date]
    sensors = sensor_positions(scans)
    paths = scans["path"].tolist()
    for p in paths:  # warm the page cache: compare decoding and cutting, not the disk
        Path(p).read_bytes()

    def decode_only():
        for p in paths:
            read_scan(p)

    def observe():
        tasks = scan_tasks(
            scans, sensors, s_tracks, cfg.track.max_range, cfg.track.cut_margin, cfg.robot.min_return_range
        )
        for task in tasks:
            cut_scan(task)

    t_decode = best_of(decode_only, args.repeats)
    t_observe = best_of(observe, args.repeats)
    n = len(paths)
    points = scans["n_points"].mean()
    print(f"scans: {n} of {date}, {points:,.0f} points each, {len(s_tracks)} tracks in the session")
    print(f"decode only (read_scan):       {n / t_decode:8.1f} scans/s")
    print(
        f"observation extraction:        {n / t_observe:8.1f} scans/s  "
        f"(ratio to decode-only: {t_decode / t_observe:.2f})"
    )
    if args.workers > 1:

        def pooled():
            tasks = scan_tasks(
                scans, sensors, s_tracks, cfg.track.max_range, cfg.track.cut_margin, cfg.robot.min_return_range
            )
            for _ in parallel.imap(cut_scan, tasks, workers=args.workers, total=n, chunksize=8, progress=False):
                pass

        t_pool = best_of(pooled, args.repeats)
        print(
            f"observation extraction, {args.workers} workers: {n / t_pool:8.1f} scans/s "
            f"(speed-up {t_observe / t_pool:.2f})"
        )


if __name__ == "__main__":
    main()
