"""Decode throughput: the vectorised reader vs the NCLT dev kit's struct loop vs raw bytes.

All three read the same files (copies of the real NCLT scan) in the same run; the page
cache is warmed first so the comparison is of decoding, not of the disk.

    python benchmarks/bench_decode.py [--files 200] [--struct-files 5]
"""

from __future__ import annotations

import argparse
import shutil
import struct
import tempfile
import time
from pathlib import Path

import numpy as np

from spl.datasets.nclt import read_scan

REAL_SCAN = (
    Path(__file__).resolve().parent.parent / "spl/data/nclt_sample/2012-01-15/velodyne_sync/1326652795280148.bin"
)


def read_raw(path: Path) -> int:
    with open(path, "rb") as fh:
        return len(fh.read()) // 8


def read_struct_loop(path: Path) -> int:
    """The dev kit's `read_vel_sync.py` style: one struct.unpack and conversion per record."""
    points = []
    with open(path, "rb") as fh:
        while record := fh.read(8):
            x, y, z, intensity, laser = struct.unpack("<HHHBB", record)
            points.append((x * 0.005 - 100.0, y * 0.005 - 100.0, z * 0.005 - 100.0, intensity, laser))
    return len(points)


def read_vectorised(path: Path) -> int:
    return len(read_scan(path))


def throughput(fn, files: list[Path], repeats: int) -> float:
    """Best-of-`repeats` points per second over `files`."""
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        n = sum(fn(f) for f in files)
        best = min(best, time.perf_counter() - start)
    return n / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=200, help="scan files for raw and vectorised reads")
    parser.add_argument("--struct-files", type=int, default=5, help="scan files for the (slow) struct loop")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        files = []
        for i in range(args.files):
            files.append(Path(tmp) / f"{1_326_652_795_280_148 + i * 100_000}.bin")
            shutil.copyfile(REAL_SCAN, files[-1])
        for f in files:
            read_raw(f)  # warm the page cache
        raw = throughput(read_raw, files, args.repeats)
        vec = throughput(read_vectorised, files, args.repeats)
        loop = throughput(read_struct_loop, files[: args.struct_files], 1)
    print(f"files: {args.files} copies of the real NCLT scan (23,546 points each)")
    print(f"raw bytes read          {raw / 1e6:10.1f} M points/s")
    print(f"vectorised read_scan    {vec / 1e6:10.1f} M points/s")
    print(f"struct loop (dev kit)   {loop / 1e6:10.3f} M points/s  ({args.struct_files} files)")
    print(f"ratio vectorised / struct loop : {vec / loop:8.1f}x  (target >= 100x)")
    print(f"ratio raw read / vectorised    : {raw / vec:8.2f}x  (target <= 3x)")


if __name__ == "__main__":
    main()
