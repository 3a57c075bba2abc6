"""The training loop: one loop for every objective, resumable, seeded per epoch.

Every random choice of epoch e derives from (seed, e), so a run resumed from the checkpoint
of epoch e - 1 continues exactly as an uninterrupted one.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from torch import nn

from spl.config import TrainConfig
from spl.train import checkpoint
from spl.train.augment import augment
from spl.train.model import PoleEncoder, images_to_tensor
from spl.train.objectives import build_objective
from spl.train.sampler import TrainingSet, epoch_batches

HISTORY_COLUMNS = ["epoch", "loss", "accuracy", "seconds"]


def pick_device(name: str = "auto") -> torch.device:
    """CUDA when available (or asked for), else the CPU."""
    if name == "cuda" or (name == "auto" and torch.cuda.is_available()):
        return torch.device("cuda")
    return torch.device("cpu")


def set_threads(threads: int) -> None:
    torch.set_num_threads(threads or os.cpu_count() or 1)


def build(method: str, cfg: TrainConfig, n_classes: int, seed: int) -> tuple[PoleEncoder, nn.Module | None]:
    """The encoder and (for a trained method) its objective, initialised from `seed` in that order."""
    torch.manual_seed(seed)
    encoder = PoleEncoder(cfg.widths, cfg.embedding_dim)
    objective = build_objective(method, cfg, n_classes) if method in ("sl", "cl") else None
    return encoder, objective


def read_batch(images: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The images of `rows`, read from the memmap in file order."""
    order = np.argsort(rows, kind="stable")
    batch = np.empty((len(rows),) + images.shape[1:], dtype=np.uint8)
    batch[order] = images[rows[order]]
    return batch


def train_encoder(
    method: str,
    images: np.ndarray,
    ts: TrainingSet,
    cfg: TrainConfig,
    seed: int,
    out_dir: Path,
    stop_after: int | None = None,
    progress: bool = False,
) -> pd.DataFrame:
    """Train (or resume) one encoder; checkpoint `out_dir/model.pt` after every epoch.

    `stop_after` ends the run after that many epochs in total (simulates an interruption).
    Returns the history (epoch, loss, accuracy, seconds).
    """
    from tqdm.auto import tqdm

    device = pick_device(cfg.device)
    encoder, objective = build(method, cfg, ts.n_classes, seed)
    encoder.to(device)
    objective.to(device)
    optimizer = torch.optim.Adam(
        list(encoder.parameters()) + list(objective.parameters()), lr=cfg.lr, weight_decay=cfg.weight_decay
    )
    path, ident = out_dir / "model.pt", checkpoint.identity(method, cfg, seed, ts.n_classes)
    history, first_epoch = [], 1
    if path.exists() and checkpoint.resumable(state := checkpoint.load(path, device), ident):
        encoder.load_state_dict(state["encoder"])
        objective.load_state_dict(state["objective"])
        optimizer.load_state_dict(state["optimizer"])
        history, first_epoch = state["history"], state["epoch"] + 1
    last = cfg.epochs if stop_after is None else min(cfg.epochs, stop_after)
    for epoch in tqdm(range(first_epoch, last + 1), desc=f"train {method}", disable=not progress, unit="epoch"):
        history.append(_epoch(encoder, objective, optimizer, images, ts, cfg, seed, epoch, device))
        if epoch == cfg.epochs:
            recalibrate_batchnorm(encoder, images, ts.rows, cfg.eval_batch, seed=seed)
        checkpoint.save(path, ident, encoder, objective, optimizer, epoch, history, ts.track_ids)
    return pd.DataFrame(history, columns=HISTORY_COLUMNS)


def _epoch(
    encoder: nn.Module,
    objective: nn.Module,
    optimizer: torch.optim.Optimizer,
    images: np.ndarray,
    ts: TrainingSet,
    cfg: TrainConfig,
    seed: int,
    epoch: int,
    device: torch.device,
) -> dict:
    rng = np.random.default_rng([seed, epoch])
    generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
    encoder.train()
    objective.train()
    start, losses, correct, seen = time.perf_counter(), [], 0, 0
    for positions in epoch_batches(ts, cfg.batch_tracks, rng):
        batch = read_batch(images, ts.rows[positions])
        x = augment(images_to_tensor(batch), cfg.augment_shift_deg, cfg.augment_dropout, generator).to(device)
        result = objective(encoder(x), torch.as_tensor(ts.labels[positions], device=device))
        optimizer.zero_grad(set_to_none=True)
        result.loss.backward()
        optimizer.step()
        losses.append(result.loss.detach().item())
        correct, seen = correct + result.correct, seen + result.seen
    return {
        "epoch": epoch,
        "loss": float(np.mean(losses)) if losses else np.nan,
        "accuracy": correct / seen if seen else np.nan,
        "seconds": time.perf_counter() - start,
    }


@torch.no_grad()
def recalibrate_batchnorm(
    encoder: PoleEncoder, images: np.ndarray, rows: np.ndarray, batch: int = 256, max_images: int = 4096, seed: int = 0
) -> None:
    """Recompute BatchNorm statistics as exact averages over (at most `max_images`, drawn
    with `seed`) training images.

    Running averages from a few hundred small training batches lag the final weights, and
    embeddings are computed in eval mode, so they are re-estimated once training ends.
    """
    if len(rows) > max_images:
        rows = np.random.default_rng(seed).choice(rows, max_images, replace=False)
    norms = [m for m in encoder.modules() if isinstance(m, nn.BatchNorm2d)]
    saved = [m.momentum for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # cumulative average over all batches below
    device = next(encoder.parameters()).device
    encoder.train()
    rows = np.sort(rows)
    for start in range(0, len(rows), batch):
        encoder(images_to_tensor(images[rows[start : start + batch]], device))
    for m, momentum in zip(norms, saved):
        m.momentum = momentum
    encoder.eval()
