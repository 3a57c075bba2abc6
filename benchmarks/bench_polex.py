"""Polex beside the spl extractor on the same local maps: seconds per map and detection scores.

    python benchmarks/bench_polex.py [--root data/twin/quick] [--session 2012-05-26] [--maps 60]

Takes `--maps` consecutive local maps from the middle of a twin session and detects with three
settings in one process, one after the other, on the same maps: the spl extractor in its disc
(today's default), the spl extractor in Polex's 30 x 30 m square, and Polex in that square.
Each is scored against the twin's truth (`poles_gt.csv`) with one matcher (1:1 within 1 m,
`spl.stages.detect.scoring.score_local_maps`) inside its own extent, and the square settings also
inside the same square, so that their rows compare like with like. Prints seconds per local map,
the ratio to the spl extractor's, precision and recall, and Polex's time by step (profiled apart).
The original Polex code took 1.29 s per local map on one core of this kind of machine.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace
from pathlib import Path

import pandas as pd
from _profile import print_shares, step_shares

from spl.config import load_config
from spl.datasets.nclt import NCLTSession
from spl.geometry.extent import Extent
from spl.geometry.local_maps import local_maps, reference_scan
from spl.poles.pole_map import load_pole_map
from spl.stages.detect import scoring
from spl.stages.detect.stage import LocalMapTask, detect_local_map

POLEX_STEPS = [
    ("read scans, to W (load_local_map)", "load_local_map"),
    ("polex, all of it (extract_poles)", "extract_poles"),
    ("  ray traversal (trace_rays)", "trace_rays"),
    ("  beta occupancy (occupancy)", "occupancy"),
    ("  poleness per layer (layer_scores)", "layer_scores"),
    ("  runs, peaks, mean shift (detect less layer_scores)", "detect"),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default="data/twin/quick", help="NCLT-layout twin root (default: the quick twin)")
    parser.add_argument("--session", default="2012-05-26")
    parser.add_argument("--maps", type=int, default=60, help="consecutive local maps from the middle (0: all)")
    args = parser.parse_args()
    cfg = load_config("quick", overrides={"data.root": args.root})
    scans = NCLTSession(cfg.data_root, args.session).poses()
    maps = local_maps(scans, cfg.detect.window_m, cfg.detect.max_window_scans)
    if 0 < args.maps < len(maps):
        start = (len(maps) - args.maps) // 2
        maps = maps[start : start + args.maps]
    poles = load_pole_map(Path(args.root) / "poles_gt.csv", args.session)
    refs = pd.DataFrame([reference_scan(scans.iloc[m]) for m in maps])
    settings = {
        "spl, disc 30 m": cfg.detect,
        "spl, square 30 m": replace(cfg.detect, extent="square", square_m=30.0),
        "polex, square 30 m": replace(cfg.detect, method="polex", extent="square", square_m=30.0),
    }
    square = Extent("square", 30.0)
    rows = []
    for name, params in settings.items():
        tasks = [LocalMapTask(scans.iloc[m], params, cfg.robot.min_return_range) for m in maps]
        detect_local_map(tasks[0])  # imports and first-call costs out of the timing
        start = time.perf_counter()
        found = pd.concat([detect_local_map(t)[0] for t in tasks], ignore_index=True)
        seconds = (time.perf_counter() - start) / len(tasks)
        for scope, extent in (("own extent", Extent.of(params)), ("30 m square", square)):
            if scope == "30 m square" and params.extent == "disc":
                found_scope = found[square.contains(*_offsets(found, refs), _headings(found, refs))]
            else:
                found_scope = found
            table = scoring.score_local_maps(found_scope, poles, refs, extent)
            tp, n_det, n_ref = (table[c].sum() for c in ("tp", "n_det", "n_ref"))
            rows.append((name, scope, seconds, len(found_scope) / len(tasks), tp / max(n_det, 1), tp / max(n_ref, 1)))
    print(
        f"{len(maps)} local maps of {args.session} in {args.root} "
        f"({len(scans)} scans in the session), load average {os.getloadavg()[0]:.1f}"
    )
    base = rows[0][2]
    print(f"{'setting':<20}{'scored in':<14}{'s/map':>8}{'ratio':>8}{'poles/map':>11}{'precision':>11}{'recall':>8}")
    for name, scope, seconds, per_map, precision, recall in rows:
        print(f"{name:<20}{scope:<14}{seconds:8.3f}{seconds / base:8.2f}{per_map:11.2f}{precision:11.3f}{recall:8.3f}")
    polex_tasks = [
        LocalMapTask(scans.iloc[m], settings["polex, square 30 m"], cfg.robot.min_return_range) for m in maps
    ]
    shares = step_shares(lambda: [detect_local_map(t) for t in polex_tasks], POLEX_STEPS)
    shares[POLEX_STEPS[-1][0]] -= shares[POLEX_STEPS[-2][0]]
    print_shares(shares, "polex, share of its time (profiled):")
    print("target: polex <= 0.25 s per local map; the original code 1.29 s")


def _offsets(found: pd.DataFrame, refs: pd.DataFrame):
    at = refs.set_index("utime").loc[found["utime"]]
    return found["x"].to_numpy() - at["x"].to_numpy(), found["y"].to_numpy() - at["y"].to_numpy()


def _headings(found: pd.DataFrame, refs: pd.DataFrame):
    return refs.set_index("utime").loc[found["utime"], "yaw"].to_numpy()


if __name__ == "__main__":
    main()
