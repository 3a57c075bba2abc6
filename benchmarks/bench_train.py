"""Encoder throughput on this machine: training images/s for SL and CL, embedding images/s, and
the training of several encoders at once as 05_train runs them (a pool of spawned workers).

    python benchmarks/bench_train.py [--steps 10] [--batch-tracks 32] [--device cpu|cuda] [--no-amp]
    python benchmarks/bench_train.py --jobs 2          # + 2 encoders at once vs one at a time
    python benchmarks/bench_train.py --jobs 2 --against-threads 2   # + those jobs at 2 threads each
    python benchmarks/bench_train.py --pools           # + the encoder's pools vs F.max_pool2d's
    python benchmarks/bench_train.py --run runs/paper  # + a full-size epoch of the run, per step
    python benchmarks/bench_train.py --against /tmp/before  # + against the code of another checkout
    python benchmarks/bench_train.py --portable        # + the portable mode against native kernels

Random 80 x 360 Pole-Images (7% occupied) in batches of 2B images, the study's default
encoder; ratios are against a baseline measured in the same run: training against forward-only
(embedding) throughput; `--jobs`: the pool's total training images/s against one encoder at a
time in this process (the same thread count per encoder, so the same bytes either way: the
speed-up comes from filling the cores that one small network leaves idle); `--against-threads N`:
the same pool with N threads per encoder (another result, not only another speed: the weight
gradients sum in another order). `--pools`: training and embedding with the encoder's pools
against the same network pooling with `F.max_pool2d` as it did before (the same bytes); the embedding
rate is also printed against passes of 256 images (the default before; the same bytes),
alternated, medians of 7. `--run`: one epoch of the run's training set through 05's own loop
pieces, with the share of time per step. `--against CHECKOUT`: SL and CL training and embedding
images/s of this checkout's code against another's (`git worktree add /tmp/before HEAD~1`), each
in its own process importing its own `spl`, alternated, medians of 5. `--portable`: the same
rates with every library capped at x86-64-v3 (SPL_PORTABLE=1) against this machine's own kernels
(SPL_PORTABLE=0), alternated processes, medians of 5 (on an AVX2 machine the two are one).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from spl.compute.machine import PORTABLE_ENVIRONMENT, native_environment
from spl.compute.parallel import PASSIVE_OPENMP, fixed_worker_threads, imap_spawned
from spl.config import TrainConfig
from spl.encoders.model import PoleEncoder, images_to_tensor, ring_pad, uint8_tensor
from spl.stages.train.augment import augment
from spl.stages.train.losses import classification, nt_xent
from spl.stages.train.objectives import SupervisedObjective


def synthetic_images(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.where(rng.random((n, 80, 360)) < 0.07, rng.integers(1, 256, (n, 80, 360)), 0).astype(np.uint8)


def train_rate(args: tuple[str, int, int, str, bool]) -> float:
    """Training images/s of one encoder: `steps` steps of 2B synthetic images (after 2 warm-up steps)."""
    method, steps, batch_tracks, device_name, amp = args
    cfg = TrainConfig()
    device = torch.device(device_name)
    n = 2 * batch_tracks
    images = synthetic_images(n)
    torch.manual_seed(0)
    encoder = PoleEncoder(cfg.widths, cfg.embedding_dim).to(device)
    head = SupervisedObjective(cfg.embedding_dim, 1000, cfg.sl_head, cfg.sl_scale).to(device)
    params = list(encoder.parameters()) + (list(head.parameters()) if method == "sl" else [])
    optimizer = torch.optim.Adam(params, lr=cfg.lr)
    labels = torch.arange(n, device=device) % batch_tracks
    mixed = device.type == "cuda" and amp
    scaler = torch.amp.GradScaler("cuda") if mixed else None
    generator = torch.Generator().manual_seed(0)
    for step in range(steps + 2):
        if step == 2:
            _sync(device)
            start = time.perf_counter()  # two warm-up steps
        x = images_to_tensor(augment(uint8_tensor(images), cfg.augment_shift_deg, cfg.augment_dropout, generator))
        x = x.pin_memory().to(device, non_blocking=True) if device.type == "cuda" else x
        with torch.autocast(device.type, dtype=torch.float16, enabled=mixed):
            z = encoder(x)
            loss = classification(head.logits(z), labels) if method == "sl" else nt_xent(z[: n // 2], z[n // 2 :], 0.07)
        optimizer.zero_grad()
        if scaler is None:
            loss.backward()
            optimizer.step()
        else:
            scaler.scale(loss).backward()
            scaler.step(optimizer)
            scaler.update()
    _sync(device)
    return steps * n / (time.perf_counter() - start)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def embed_rate(device: torch.device, batch: int = TrainConfig.eval_batch, images: int = 1024) -> float:
    """Embedding images/s of the default encoder, `batch` images per pass (`train.eval_batch`)."""
    cfg = TrainConfig()
    encoder = PoleEncoder(cfg.widths, cfg.embedding_dim).to(device).eval()
    data = synthetic_images(images)
    with torch.inference_mode():
        encoder(images_to_tensor(data[:batch], device))
        _sync(device)
        start = time.perf_counter()
        for first in range(0, images, batch):
            encoder(images_to_tensor(data[first : first + batch], device))
        _sync(device)
    return images / (time.perf_counter() - start)


def reference_forward(self: PoleEncoder, x: torch.Tensor) -> torch.Tensor:
    """The encoder's forward with `F.max_pool2d` for both pools, as before (the same values; the
    circular pad keeps the channels-last layout, as the encoder's does, so only the pools differ)."""
    x = self.stem(F.max_pool2d(x.contiguous(memory_format=torch.channels_last), 2))
    x = F.max_pool2d(ring_pad(x, 1), 3, stride=2, padding=(1, 0))
    return F.normalize(self.head(self.stages(x).mean(dim=(2, 3))), dim=1)


def pool_ratios(batch_tracks: int, repeats: int = 7) -> None:
    """SL training and embedding images/s, the encoder's pools against `reference_forward`'s."""
    cfg = TrainConfig()
    images = synthetic_images(cfg.eval_batch)
    labels = torch.arange(2 * batch_tracks) % batch_tracks
    models = {}
    for name in ("reference", "encoder"):
        torch.manual_seed(0)
        encoder = PoleEncoder(cfg.widths, cfg.embedding_dim)
        if name == "reference":
            encoder.forward = types.MethodType(reference_forward, encoder)
        head = SupervisedObjective(cfg.embedding_dim, 1000, cfg.sl_head, cfg.sl_scale)
        models[name] = (encoder, head, torch.optim.Adam(list(encoder.parameters()) + list(head.parameters())))

    def train(name: str, steps: int = 6) -> float:
        encoder, head, optimizer = models[name]
        encoder.train()
        generator = torch.Generator().manual_seed(0)
        start = time.perf_counter()
        for _ in range(steps):
            views = augment(uint8_tensor(images[: 2 * batch_tracks]), 3, 0.1, generator)
            loss = classification(head.logits(encoder(images_to_tensor(views))), labels)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        return steps * 2 * batch_tracks / (time.perf_counter() - start)

    def embed(name: str) -> float:
        encoder = models[name][0].eval()
        with torch.no_grad():
            start = time.perf_counter()
            encoder(images_to_tensor(images))
        return len(images) / (time.perf_counter() - start)

    rates = {key: [] for key in ("train reference", "train encoder", "embed reference", "embed encoder")}
    for name in models:
        train(name, 2)
    for _ in range(repeats):
        for name in models:
            rates[f"train {name}"].append(train(name))
            rates[f"embed {name}"].append(embed(name))
    median = {key: float(np.median(values)) for key, values in rates.items()}
    for step in ("train", "embed"):
        print(
            f"{step} SL with the encoder's pools {median[f'{step} encoder']:8.1f} images/s, with F.max_pool2d "
            f"{median[f'{step} reference']:8.1f}: ratio {median[f'{step} encoder'] / median[f'{step} reference']:.2f}"
        )


def epoch_profile(run_dir: str) -> None:
    """One epoch of SL and CL on the run's training set, timed per step of `spl.stages.train.loop._epoch`."""
    from spl.runs import catalog
    from spl.runs.artifacts import Run
    from spl.runs.npy_rows import NpyRows
    from spl.stages import POLE_IMAGE
    from spl.stages.train.loop import build, read_batch, validate
    from spl.stages.train.sampler import epoch_batches
    from spl.stages.train.stage import training_inputs

    run = Run.open(run_dir)
    config, cfg = run.config, run.config.train
    observations = catalog.observations(run)
    images = NpyRows(run.input(POLE_IMAGE, "images.npy"))
    _, ts, validation = training_inputs(observations, config)
    print(f"\n{run_dir}: {ts.n_classes} training tracks, {len(ts.rows)} observations; one epoch per method")
    for method in ("sl", "cl"):
        encoder, objective = build(method, cfg, ts.n_classes, config.seed)
        optimizer = torch.optim.Adam(list(encoder.parameters()) + list(objective.parameters()), lr=cfg.lr)
        spent = dict.fromkeys(("sampler", "read", "augment", "forward", "loss", "backward", "optimizer"), 0.0)
        rng = np.random.default_rng([config.seed, 1])
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
        clock = time.perf_counter()
        batches = epoch_batches(ts, cfg.batch_tracks, rng, objective.views)
        spent["sampler"] += time.perf_counter() - clock
        encoder.train()
        for positions in batches:
            t0 = time.perf_counter()
            batch = read_batch(images, ts.rows[positions])
            t1 = time.perf_counter()
            x = images_to_tensor(augment(uint8_tensor(batch), cfg.augment_shift_deg, cfg.augment_dropout, generator))
            t2 = time.perf_counter()
            z = encoder(x)
            t3 = time.perf_counter()
            result = objective(z, torch.as_tensor(ts.labels[positions]))
            t4 = time.perf_counter()
            optimizer.zero_grad(set_to_none=True)
            result.loss.backward()
            t5 = time.perf_counter()
            optimizer.step()
            t6 = time.perf_counter()
            for name, a, b in (
                ("read", t0, t1),
                ("augment", t1, t2),
                ("forward", t2, t3),
                ("loss", t3, t4),
                ("backward", t4, t5),
                ("optimizer", t5, t6),
            ):
                spent[name] += b - a
        clock = time.perf_counter()
        validate(encoder, images, validation, cfg.eval_batch)
        spent["validation (once)"] = time.perf_counter() - clock
        total = sum(spent.values())
        n_images = len(batches) * 2 * cfg.batch_tracks
        shares = "  ".join(f"{k} {100 * v / total:.1f} %" for k, v in spent.items())
        print(f"{method.upper()}: {total:.2f} s, {n_images / total:.0f} images/s  {shares}")
    rate = embed_rate(torch.device("cpu"))
    print(f"embedding every observation ({len(images)}): {len(images) / rate:.0f} s at {rate:.0f} images/s")


def pooled_rate(work: list[tuple], threads: int, batch_images: int) -> float:
    """Training images/s in all of `work`'s encoders trained at once on spawned workers of `threads`
    torch threads each (the pool's start included)."""
    start = time.perf_counter()
    pool = imap_spawned(
        train_rate,
        work,
        workers=len(work),
        initializer=fixed_worker_threads,
        initargs=(threads,),
        env=PASSIVE_OPENMP,
    )
    list(pool)
    return sum(steps for _, steps, *_ in work) * batch_images / (time.perf_counter() - start)


def checkout_rates(checkout: Path, steps: int, batch_tracks: int, **variables: str) -> dict[str, float]:
    """SL and CL training and embedding images/s (CPU) with the `spl` of `checkout`, in a process of
    its own (this file, run by `--rates-only`), with `variables` added to its environment."""
    env = {**os.environ, "PYTHONPATH": str(checkout), **variables}
    command = [sys.executable, __file__, "--rates-only", "--steps", str(steps), "--batch-tracks", str(batch_tracks)]
    done = subprocess.run(command, env=env, cwd=checkout, capture_output=True, text=True, check=True)
    rates = json.loads(done.stdout.strip().splitlines()[-1])
    if Path(rates.pop("spl")).resolve() != (checkout / "spl").resolve():
        raise RuntimeError(f"the process for {checkout} imported another spl")
    return rates


def against_ratios(other: Path, steps: int, batch_tracks: int, repeats: int = 5) -> None:
    """This checkout's rates against `other`'s, alternated, medians of `repeats`."""
    here = Path(__file__).resolve().parent.parent
    rates = {"this": [], "other": []}
    for _ in range(repeats):
        for name, checkout in (("other", other), ("this", here)):
            rates[name].append(checkout_rates(checkout, steps, batch_tracks))
    print(f"\nthis checkout ({here}) against {other}, medians of {repeats} alternated processes:")
    for key in ("train sl", "train cl", "embed"):
        this, before = (float(np.median([r[key] for r in rates[name]])) for name in ("this", "other"))
        print(f"{key:9s} {this:8.1f} images/s against {before:8.1f}: ratio {this / before:.2f}")


def portable_ratios(steps: int, batch_tracks: int, repeats: int = 5) -> None:
    """This checkout's rates in the portable mode (SPL_PORTABLE=1: every library capped at
    x86-64-v3) against its native kernels (SPL_PORTABLE=0), alternated, medians of `repeats`."""
    here = Path(__file__).resolve().parent.parent
    clean = native_environment()  # the native side must not inherit a cap
    rates = {"1": [], "0": []}
    saved = dict(os.environ)
    try:
        os.environ.clear()
        os.environ.update(clean)
        for _ in range(repeats):
            for mode in ("0", "1"):
                # the cap in the environment itself: this file imports NumPy before spl
                cap = PORTABLE_ENVIRONMENT if mode == "1" else {}
                rates[mode].append(checkout_rates(here, steps, batch_tracks, SPL_PORTABLE=mode, **cap))
    finally:
        os.environ.clear()
        os.environ.update(saved)
    print(f"\nportable (SPL_PORTABLE=1) against native (SPL_PORTABLE=0), medians of {repeats} alternated processes:")
    for key in ("train sl", "train cl", "embed"):
        portable, native = (float(np.median([r[key] for r in rates[mode]])) for mode in ("1", "0"))
        print(f"{key:9s} {portable:8.1f} images/s against {native:8.1f}: ratio {portable / native:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--batch-tracks", type=int, default=TrainConfig.batch_tracks)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu", choices=("cpu", "cuda"))
    parser.add_argument("--no-amp", action="store_true", help="on CUDA: float32 instead of mixed precision")
    parser.add_argument("--jobs", type=int, default=0, help="also train this many encoders at once (spawned pool)")
    parser.add_argument("--run", default=None, help="also profile one full-size epoch of this run folder")
    parser.add_argument("--threads", type=int, default=TrainConfig.threads, help="torch threads per encoder")
    parser.add_argument("--against-threads", type=int, default=0, help="with --jobs: also at this many threads each")
    parser.add_argument("--pools", action="store_true", help="also the encoder's pools against F.max_pool2d's")
    parser.add_argument("--against", type=Path, default=None, help="also against another checkout's code")
    parser.add_argument("--portable", action="store_true", help="also the portable mode against native kernels")
    parser.add_argument("--rates-only", action="store_true", help=argparse.SUPPRESS)  # one side of --against
    args = parser.parse_args()
    cfg = TrainConfig(threads=args.threads)
    torch.set_num_threads(cfg.threads)
    device = torch.device(args.device)
    amp = not args.no_amp
    if args.rates_only:
        import spl

        rates = {f"train {m}": train_rate((m, args.steps, args.batch_tracks, "cpu", False)) for m in ("sl", "cl")}
        print(json.dumps({**rates, "embed": embed_rate(torch.device("cpu")), "spl": str(Path(spl.__file__).parent)}))
        return
    rates = {m: train_rate((m, args.steps, args.batch_tracks, args.device, amp)) for m in ("sl", "cl")}
    embedding = embed_rate(device)
    n = 2 * args.batch_tracks
    precision = "mixed precision" if device.type == "cuda" and amp else "float32"
    print(f"device {device} ({precision}), {torch.get_num_threads()} threads, batches of {n} images")
    for method, rate in rates.items():
        print(f"train {method.upper()}   {rate:8.1f} images/s   ratio to embedding {rate / embedding:.3f}")
    print(f"embed      {embedding:8.1f} images/s")
    larger = embed_rate(device, 256)
    print(f"embed in passes of {cfg.eval_batch} (train.eval_batch) against 256: ratio {embedding / larger:.2f}")
    if args.jobs > 1:
        for method in ("sl", "cl"):
            work = [(method, args.steps * 3, args.batch_tracks, args.device, amp)] * args.jobs
            pooled = pooled_rate(work, cfg.threads, n)
            alone = train_rate(work[0])
            print(
                f"{args.jobs} {method.upper()} encoders at once: {pooled:8.1f} images/s in all (spawn included), "
                f"one at a time {alone:8.1f}: ratio {pooled / alone:.2f}"
            )
            if args.against_threads:
                other = pooled_rate(work, args.against_threads, n)
                print(
                    f"{args.jobs} {method.upper()} encoders at once at {args.against_threads} threads each: "
                    f"{other:8.1f} images/s in all; at {cfg.threads}: ratio {pooled / other:.2f}"
                )
    if args.pools:
        pool_ratios(args.batch_tracks)
    if args.run:
        epoch_profile(args.run)
    if args.against:
        against_ratios(args.against.resolve(), args.steps, args.batch_tracks)
    if args.portable:
        portable_ratios(args.steps, args.batch_tracks)


if __name__ == "__main__":
    main()
