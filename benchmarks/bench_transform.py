"""Rigid transforms of scan points: `frames.transform` (fixed-order elementwise sums, the same bytes
on every CPU) against the BLAS product it replaced (`points @ R.T + t`), measured in the same run,
on the real NCLT scan's returns repeated to the size asked for (float64 as 02 and 03 use it,
float32 as 04 does). Also checks how far apart the two results are.

    python benchmarks/bench_transform.py [--points 30000] [--repeats 50]
"""

from __future__ import annotations

import argparse

import numpy as np
from bench_track import best_of
from threadpoolctl import threadpool_limits

from spl import DATA_DIR
from spl.datasets.nclt import read_scan
from spl.geometry import frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=30_000, help="returns per scan (the twin's: ~33k)")
    parser.add_argument("--repeats", type=int, default=50)
    args = parser.parse_args()
    scan = next(p for p in sorted(DATA_DIR.rglob("*.bin")))
    xyz = read_scan(scan).xyz
    body = np.resize(xyz, (args.points, 3))
    m = frames.body_to_world_matrix(np.array([10.0, -250.0, 0.3]), np.array([0.02, -0.01, 2.4]))
    print(f"{args.points} points (the real scan {scan.name}, repeated); best of {args.repeats}")
    with threadpool_limits(1, user_api="blas"):  # as every stage computes (parallel.fixed_threads)
        for dtype in (np.float64, np.float32):
            pts, rot, t = body.astype(dtype), m[:3, :3].astype(dtype), m[:3, 3].astype(dtype)
            blas = best_of(lambda p=pts, r=rot, t=t: p @ r.T + t, args.repeats)
            fixed = best_of(lambda p=pts, r=rot, t=t: frames.transform(p, r, t), args.repeats)
            gap = np.abs(frames.transform(pts, rot, t) - (pts @ rot.T + t)).max()
            print(
                f"  {np.dtype(dtype).name}: BLAS {args.points / blas / 1e6:6.1f} M points/s, "
                f"frames.transform {args.points / fixed / 1e6:6.1f} M points/s ({blas / fixed:.2f}x BLAS); "
                f"largest difference {gap:.2e} m"
            )


if __name__ == "__main__":
    main()
