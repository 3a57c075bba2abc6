"""The twin's world, routes and ground-truth poses, and 01's interpolated scan poses: seconds.

    python benchmarks/bench_poses.py [--profile paper] [--repeats 5] [--against CHECKOUT]

Times, in a process of its own: the world and both sessions' routes (`world_and_routes`: the
terrain, the placement, the routes' timing and poses), and the ground truth as `spl synth` writes
it (`world_to_nclt_pose`) and as 01_decode reads it back at every written scan's time
(`GroundTruth.interpolate`: slerp and the frame change). `--against CHECKOUT` runs the same in
another checkout's code (`git worktree add /tmp/before HEAD~1`), alternated, medians of
`--repeats`, and prints the ratios: what computing the poses with spl/geometry/libm.py (the same last bits
on every CPU) costs against NumPy's and SciPy's CPU-dependent functions.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path


def measure(profile: str) -> dict[str, float]:
    import spl
    from spl.config import load_config
    from spl.datasets.nclt import GroundTruth
    from spl.geometry import frames
    from spl.twin.writer import world_and_routes

    cfg = load_config(profile)
    start = time.perf_counter()
    _, routes = world_and_routes(cfg.twin, cfg.data.sessions, cfg.seed)
    built = time.perf_counter()
    for route in routes:
        xyz_o, rpy_o = frames.world_to_nclt_pose(route.gt_xyz_w, route.gt_rpy_w)
        GroundTruth(route.utime, xyz_o, rpy_o).interpolate(route.utime[route.written] + 37_000)
    done = time.perf_counter()
    poses = sum(len(r.utime) for r in routes)
    return {"world and routes": built - start, "ground truth": done - built, "poses": poses, "spl": spl.__file__}


def in_process_of(checkout: Path, profile: str) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    command = [sys.executable, __file__, "--profile", profile, "--once"]
    done = subprocess.run(command, env=env, cwd=checkout, capture_output=True, text=True, check=True)
    result = json.loads(done.stdout.strip().splitlines()[-1])
    if Path(result.pop("spl")).resolve() != (checkout / "spl" / "__init__.py").resolve():
        raise RuntimeError(f"the process for {checkout} imported another spl")
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="paper")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--against", type=Path, default=None)
    parser.add_argument("--once", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.once:
        print(json.dumps(measure(args.profile)))
        return
    here = Path(__file__).resolve().parent.parent
    sides = {"this": here} | ({"other": args.against.resolve()} if args.against else {})
    results: dict[str, list[dict[str, float]]] = {name: [] for name in sides}
    for _ in range(args.repeats):
        for name, checkout in reversed(sides.items()):
            results[name].append(in_process_of(checkout, args.profile))

    def median(name: str, key: str) -> float:
        values = sorted(r[key] for r in results[name])
        return values[len(values) // 2]

    print(f"{args.profile} profile, {results['this'][0]['poses']:.0f} poses, medians of {args.repeats} processes:")
    for key in ("world and routes", "ground truth"):
        line = f"{key:17s} {median('this', key):7.3f} s"
        if args.against:
            this, other = median("this", key), median("other", key)
            line += f" against {other:7.3f} s ({args.against}): ratio {this / other:.2f}"
        print(line)


if __name__ == "__main__":
    main()
