"""Hand-made baselines: descriptors per second and queries matched per second, against `raw` in the same run.

    python benchmarks/bench_baselines.py [--run runs/paper] [--images 20000] [--database 1116]

Reads the run's Pole-Images (04_pole_image/images.npy; the first `--images` of them), describes
them with every baseline and with `raw` (flatten and normalise: the floor, measured here), then
ranks 711 queries (the paper profile's SPL queries per draw) against `--database` entries with
each method's similarity. 04_pole_image's own rate is printed from the run's manifest for
comparison (the issue's bar: a baseline describes at least as many observations per second as
04 images them).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from spl.baselines import HANDMADE
from spl.config import load_config
from spl.evaluate.methods import describe_images, method_similarity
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
    for name in HANDMADE:
        described = rate(lambda name=name: describe_images(config, name, block), len(block))
        q, d = describe_images(config, name, block[query_rows]), describe_images(config, name, block[db_rows])
        matched = rate(lambda name=name, q=q, d=d: method_similarity(name)(q, d), len(q))
        print(
            f"{name:<8} describe        : {described:10.0f} images/s  ratio to raw {described / raw_rate:6.2f}  "
            f"ratio to 04 {described / (n_images / record['seconds']):6.2f}"
        )
        print(f"{name:<8} match           : {matched:10.0f} queries/s against {len(d)} entries")


if __name__ == "__main__":
    main()
