"""Hand-made baselines: descriptors per second and queries matched per second, against `raw` in the same run.

    python benchmarks/bench_baselines.py [--run runs/paper] [--images 20000] [--database 1116] [--points 10000]

Reads the run's Pole-Images (04_pole_image/images.npy; the first `--images` of them), describes
them with every baseline and with `raw` (flatten and normalise: the floor, measured here), then
ranks 711 queries (the paper profile's SPL queries per draw) against `--database` entries with
each method's similarity. 04_pole_image's own rate is printed from the run's manifest for
comparison (the issue's bar: a baseline describes at least as many observations per second as
04 images them).

Each path that 06 changed is timed against the one it replaced, kept here (`_reference_*`), in the
same run: ringkey's matching (shared columns by popcount, in cache-sized blocks; the same bytes),
ringkey's and fourier's describing (the same bytes), and `raw`'s matching (06's sparse cosine
against the dense float64 product; equal to ~1e-16).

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
import scipy.fft
from threadpoolctl import threadpool_limits

from spl.compute import parallel
from spl.config import load_config
from spl.descriptors import ringkey
from spl.descriptors.fourier import Fourier
from spl.descriptors.fpfh import Fpfh
from spl.descriptors.points import PointDescriptors, PointTask, pole_frame_clouds
from spl.descriptors.raw import raw_embeddings, raw_sparse, sparse_cosine
from spl.descriptors.ringkey import Ringkey
from spl.poles.scan_images import scan_groups, scan_points_world
from spl.runs import catalog
from spl.runs.artifacts import Run

MATCH_REPEATS = 4  # best of: a shared machine's other work moves a single run by 30 %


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
    with threadpool_limits(1, user_api="blas"):  # as in a stage (spl.compute.parallel.fixed_threads)
        for kind in (Fourier, Ringkey):
            name, descriptor = kind.name, kind.from_config(config)
            described = rate(lambda d=descriptor: d.describe(block), len(block))
            old = rate(lambda name=name: REFERENCE_DESCRIBE[name](block), len(block))
            same = np.array_equal(descriptor.describe(block[:500]), REFERENCE_DESCRIBE[name](block[:500]))
            q, d = descriptor.describe(block[query_rows]), descriptor.describe(block[db_rows])
            matched = rate(lambda s=descriptor.similarity, q=q, d=d: s(q, d), len(q), MATCH_REPEATS)
            print(
                f"{name:<8} describe        : {described:10.0f} images/s  ratio to raw {described / raw_rate:6.2f}  "
                f"ratio to 04 {described / (n_images / record['seconds']):6.2f}  "
                f"ratio to the old path ({old:.0f}/s) {described / old:5.2f} ({_verdict(same)})"
            )
            line = f"{name:<8} match           : {matched:10.0f} queries/s against {len(d)} entries"
            if name == "ringkey":
                old = rate(lambda q=q, d=d: _reference_ringkey_similarity(q, d), len(q), MATCH_REPEATS)
                same = np.array_equal(descriptor.similarity(q, d), _reference_ringkey_similarity(q, d))
                line += f"  ratio to the old path ({old:.0f}/s) {matched / old:5.2f} ({_verdict(same)})"
            print(line)
        bench_raw_matching(block[query_rows], block[db_rows])
    if args.points:
        bench_fpfh(Run.open(run), args.points)


def _verdict(same: bool) -> str:
    return "identical" if same else "DIFFERENT"


def bench_raw_matching(queries: np.ndarray, entries: np.ndarray) -> None:
    """06's `raw`: sparse unit vectors and their cosines, against the dense float64 product it replaced."""
    dense_q, dense_d = (raw_embeddings(x, np.arange(len(x))) for x in (queries, entries))
    sparse_q, sparse_d = raw_sparse(queries), raw_sparse(entries)
    dense = rate(lambda: _reference_raw_similarity(dense_q, dense_d), len(queries), MATCH_REPEATS)
    sparse = rate(lambda: sparse_cosine(sparse_q, sparse_d), len(queries), MATCH_REPEATS)
    described = rate(lambda: raw_sparse(entries), len(entries))
    diff = np.abs(sparse_cosine(sparse_q, sparse_d) - _reference_raw_similarity(dense_q, dense_d)).max()
    print(
        f"raw      match (sparse)  : {sparse:10.0f} queries/s against {len(entries)} entries  ratio to the old "
        f"dense product ({dense:.0f}/s) {sparse / dense:6.1f}  (max difference {diff:.1e}); "
        f"made sparse {described:.0f} images/s"
    )


# ------------------------------------------------------------------ the paths 06 replaced


def _reference_raw_similarity(query: np.ndarray, database: np.ndarray) -> np.ndarray:
    """`raw` as 06 compared it before: the dense float64 product of the flattened unit images."""
    return np.asarray(query, dtype=np.float64) @ np.asarray(database, dtype=np.float64).T


def _reference_ringkey_spectra(grids: np.ndarray):
    grids = np.asarray(grids, dtype=np.float64)
    norm = np.linalg.norm(grids, axis=1, keepdims=True)
    unit = grids / np.where(norm > 0, norm, 1.0)
    spectra = np.ascontiguousarray(np.fft.rfft(unit, axis=-1).transpose(2, 0, 1))
    masks = (norm[:, 0, :] > 0).astype(np.float64)
    shift = (np.arange(ringkey.SECTORS)[:, None] + np.arange(ringkey.SECTORS)[None, :]) % ringkey.SECTORS
    return spectra, masks, np.ascontiguousarray(masks[:, shift].transpose(1, 2, 0))


def _reference_ringkey_similarity(query: np.ndarray, database: np.ndarray) -> np.ndarray:
    """ringkey before: shared columns as a (Q, 60) x (60, 60, D) product of 0/1 masks, a division."""
    _, _, d_rolled = db = _reference_ringkey_spectra(database)
    out = np.empty((len(query), len(database)))
    for start in range(0, len(query), 64):
        qf, qm, _ = _reference_ringkey_spectra(query[start : start + 64])
        cos_sum = np.fft.irfft(np.conj(qf) @ db[0].transpose(0, 2, 1), n=ringkey.SECTORS, axis=0)
        shared = qm @ d_rolled
        cos_sum *= np.divide(1.0, shared, out=np.zeros_like(shared), where=shared > 0.5)
        out[start : start + 64] = cos_sum.max(axis=0)
    return out


def _reference_ringkey_describe(images: np.ndarray) -> np.ndarray:
    n, rows, cols = images.shape
    blocks = images.reshape(n, ringkey.RINGS, rows // ringkey.RINGS, ringkey.SECTORS, cols // ringkey.SECTORS)
    blocks = blocks.max(axis=(2, 4)).astype(np.float32)
    steps = np.where(blocks > 1, blocks - 1, np.float32(0.25))
    return np.where(blocks > 0, steps * np.float32(8.0 / 254.0), 0).astype(np.float32)


def _reference_fourier_describe(images: np.ndarray) -> np.ndarray:
    """fourier before: every row transformed, empty ones too."""
    n, rows, cols = images.shape
    out = np.empty((n, rows * (cols // 2 + 1)), dtype=np.float32)
    for start in range(0, n, 1024):
        block = images[start : start + 1024].astype(np.float32)
        out[start : start + len(block)] = np.abs(scipy.fft.rfft(block, axis=-1)).reshape(len(block), -1)
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)


REFERENCE_DESCRIBE = {"fourier": _reference_fourier_describe, "ringkey": _reference_ringkey_describe}


def _cut_only(task: PointTask) -> int:
    """Read a scan and cut its observations' neighbourhoods, describe nothing (the decode-only floor)."""
    points = scan_points_world(task.path, task.pose, task.min_return_range)
    return len(pole_frame_clouds(points, task)[0])


def bench_fpfh(run: Run, n: int) -> None:
    config = run.config
    obs = catalog.observations(run)
    rows = np.sort(np.random.default_rng(1).choice(len(obs), min(n, len(obs)), replace=False))
    store = PointDescriptors(run, [Fpfh.from_config(config)])
    start = time.perf_counter()
    store.get("fpfh", rows)
    described = len(rows) / (time.perf_counter() - start)
    scans, groups = scan_groups(obs.iloc[rows], catalog.scans(run), Path("observations"))
    ground = catalog.image_stats(run)["ground_z"].to_numpy()
    poses = scans[["x", "y", "z", "roll", "pitch", "yaw"]].to_numpy(np.float64)
    image = config.image
    tasks = [
        PointTask(
            path,
            pose,
            obs[["x", "y"]].to_numpy()[rows[idx]],
            ground[rows[idx]],
            image.radius,
            image.below_ground,
            config.robot.min_return_range,
            (),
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
