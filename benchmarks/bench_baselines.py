"""Hand-made baselines: descriptors per second and queries matched per second, against `raw` in the same run.

    python benchmarks/bench_baselines.py [--run runs/paper] [--images 20000] [--database 1116] [--points 10000]

Reads the run's Pole-Images (04_pole_image/images.npy; the first `--images` of them), describes
them with every baseline and with `raw` (flatten and normalise: the floor, measured here), then
ranks 711 queries (the paper profile's SPL queries per draw) against `--database` entries with
each method's similarity. 04_pole_image's own rate is printed from the run's manifest for
comparison (the issue's bar: a baseline describes at least as many observations per second as
04 images them).

`fpfh` describes points, not images: `--points` observation rows (drawn at random) are described
through 06's `PointDescriptors` store (their scans read by `workers` processes), against reading
and cutting the same scans alone (decode-only: the part no descriptor can avoid) in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from spl import catalog, parallel
from spl.artifacts import Run
from spl.baselines import IMAGE_BASED
from spl.config import load_config
from spl.evaluate.methods import describe_images, method_similarity
from spl.evaluate.points import FpfhTask, PointDescriptors, pole_frame_clouds
from spl.pole_image.stage import scan_groups, scan_points_world
from spl.train.embedding import raw_embeddings


def rate(call, n: int, repeats: int = 2) -> float:
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        best = min(best, time.perf_counter() - start)
    return n / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", default="runs/paper", help="a run folder with 04_pole_image/images.npy")
    parser.add_argument("--images", type=int, default=20_000)
    parser.add_argument("--database", type=int, default=1116)
    parser.add_argument("--queries", type=int, default=711)
    parser.add_argument(
        "--points", type=int, default=10_000, help="observation rows described by fpfh (06 on the paper run: 26,825)"
    )
    args = parser.parse_args()
    run = Path(args.run)
    images = np.load(run / "04_pole_image" / "images.npy", mmap_mode="r")
    block = np.asarray(images[: args.images])
    config = load_config("quick")
    record = json.loads((run / "04_pole_image" / "_stage.json").read_text())
    n_images = len(images)
    print(
        f"{len(block)} Pole-Images of {run} ({block.shape[1]} x {block.shape[2]}); "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    print(f"04_pole_image (manifest): {n_images / record['seconds']:10.0f} images/s")
    raw_rate = rate(lambda: raw_embeddings(block, np.arange(len(block))), len(block))
    print(f"raw describe            : {raw_rate:10.0f} images/s")
    rng = np.random.default_rng(0)
    query_rows = rng.choice(len(block), min(args.queries, len(block)), replace=False)
    db_rows = rng.choice(len(block), min(args.database, len(block)), replace=False)
    for name in IMAGE_BASED:
        described = rate(lambda name=name: describe_images(config, name, block), len(block))
        q, d = describe_images(config, name, block[query_rows]), describe_images(config, name, block[db_rows])
        matched = rate(lambda name=name, q=q, d=d: method_similarity(name)(q, d), len(q))
        print(
            f"{name:<8} describe        : {described:10.0f} images/s  ratio to raw {described / raw_rate:6.2f}  "
            f"ratio to 04 {described / (n_images / record['seconds']):6.2f}"
        )
        print(f"{name:<8} match           : {matched:10.0f} queries/s against {len(d)} entries")
    if args.points:
        bench_fpfh(Run.open(run), args.points)


def _cut_only(task: FpfhTask) -> int:
    """Read a scan and cut its observations' neighbourhoods, describe nothing (the decode-only floor)."""
    points = scan_points_world(task.path, task.pose, task.min_return_range)
    return len(pole_frame_clouds(points, task)[0])


def bench_fpfh(run: Run, n: int) -> None:
    config = run.config
    obs = catalog.observations(run)
    rows = np.sort(np.random.default_rng(1).choice(len(obs), min(n, len(obs)), replace=False))
    store = PointDescriptors(run)
    start = time.perf_counter()
    store.get(rows)
    described = len(rows) / (time.perf_counter() - start)
    scans, groups = scan_groups(obs.iloc[rows], catalog.scans(run), Path("observations"))
    ground = catalog.image_stats(run)["ground_z"].to_numpy()
    poses = scans[["x", "y", "z", "roll", "pitch", "yaw"]].to_numpy(np.float64)
    image = config.image
    tasks = [
        FpfhTask(
            path,
            pose,
            obs[["x", "y"]].to_numpy()[rows[idx]],
            ground[rows[idx]],
            image.radius,
            image.below_ground,
            config.robot.min_return_range,
            (image.radius, 100, 0.5, 30),
        )
        for path, pose, idx in zip(scans["path"], poses, groups)
    ]
    start = time.perf_counter()
    list(parallel.imap(_cut_only, tasks, workers=config.workers, chunksize=4, progress=False))
    cut = len(rows) / (time.perf_counter() - start)
    print(
        f"fpfh     describe        : {described:10.0f} observations/s ({len(rows)} rows of {len(scans)} scans, "
        f"{config.workers} workers)"
    )
    print(f"decode + cut only       : {cut:10.0f} observations/s  fpfh ratio to decode-only {described / cut:6.2f}")


if __name__ == "__main__":
    main()
