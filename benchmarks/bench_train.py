"""Encoder throughput on this machine: training images/s for SL and CL, and embedding images/s.

    python benchmarks/bench_train.py [--steps 10] [--batch-tracks 32]

Random 80 x 360 Pole-Images (7% occupied) in batches of 2B images, the study's default
encoder; the ratio is training throughput over forward-only (embedding) throughput.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from spl.config import TrainConfig
from spl.train.loop import pick_device, set_threads
from spl.train.losses import classification, nt_xent
from spl.train.model import PoleEncoder, images_to_tensor
from spl.train.objectives import SupervisedObjective


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--batch-tracks", type=int, default=TrainConfig.batch_tracks)
    args = parser.parse_args()
    cfg = TrainConfig()
    set_threads(cfg.threads)
    device = pick_device(cfg.device)
    rng = np.random.default_rng(0)
    n = 2 * args.batch_tracks
    images = np.where(rng.random((n, 80, 360)) < 0.07, rng.integers(1, 256, (n, 80, 360)), 0).astype(np.uint8)
    x = images_to_tensor(images, device)
    rates = {}
    for method in ("sl", "cl"):
        torch.manual_seed(0)
        encoder = PoleEncoder(cfg.widths, cfg.embedding_dim).to(device)
        head = SupervisedObjective(cfg.embedding_dim, 1000).to(device)
        params = list(encoder.parameters()) + (list(head.parameters()) if method == "sl" else [])
        optimizer = torch.optim.Adam(params, lr=cfg.lr)
        labels = torch.arange(n, device=device) % args.batch_tracks
        for step in range(args.steps + 2):
            if step == 2:
                start = time.perf_counter()  # two warm-up steps
            z = encoder(x)
            loss = (
                classification(head.logits(z), labels)
                if method == "sl"
                else nt_xent(z[: n // 2], z[n // 2 :], cfg.temperature)
            )
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        rates[method] = args.steps * n / (time.perf_counter() - start)
    encoder.eval()
    with torch.no_grad():
        batch = images_to_tensor(np.repeat(images, 4, axis=0), device)
        encoder(batch)
        start = time.perf_counter()
        for _ in range(3):
            encoder(batch)
        embed_rate = 3 * len(batch) / (time.perf_counter() - start)
    print(f"device {device}, {torch.get_num_threads()} threads, batches of {n} images")
    for method, rate in rates.items():
        print(f"train {method.upper()}   {rate:8.1f} images/s   ratio to embedding {rate / embed_rate:.3f}")
    print(f"embed      {embed_rate:8.1f} images/s")


if __name__ == "__main__":
    main()
