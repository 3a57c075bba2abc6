"""The training loop: one loop for every objective, resumable, seeded per epoch.

Every random choice of epoch e derives from (seed, e), so a run resumed from the checkpoint
of epoch e - 1 continues exactly as an uninterrupted one.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from torch import nn

from spl.config import TrainConfig
from spl.encoders import checkpoint
from spl.encoders.embedding import embed_batch, passes, pick_device
from spl.encoders.model import PoleEncoder, images_to_tensor, uint8_tensor
from spl.stages.train.augment import augment
from spl.stages.train.objectives import TRAINED, build_objective
from spl.stages.train.sampler import TrainingSet, epoch_batches
from spl.stages.train.split import ValidationSet

HISTORY_COLUMNS = ["epoch", "loss", "accuracy", "seconds", "val_r1", "val_r5", "val_r10", "chosen"]


def set_threads(threads: int) -> None:
    torch.set_num_threads(threads or os.cpu_count() or 1)


def build(method: str, cfg: TrainConfig, n_classes: int, seed: int) -> tuple[PoleEncoder, nn.Module | None]:
    """The encoder and (for a trained method) its objective, initialised from `seed` in that order."""
    torch.manual_seed(seed)
    encoder = PoleEncoder(cfg.widths, cfg.embedding_dim)
    objective = build_objective(method, cfg, n_classes) if method in TRAINED else None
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
    validation: ValidationSet | None = None,
    stop_after: int | None = None,
    progress: bool = False,
) -> pd.DataFrame:
    """Train (or resume, or reuse) one encoder under the budget rule; write `out_dir/model.pt`.

    The rule, the same for every method: at most `cfg.epochs` epochs; with a validation set,
    every `cfg.validate_every` epochs (and at the last) validation Recall@K is scored, the best
    Recall@1 so far is kept (`best.pt`; ties keep the earlier epoch), and with `cfg.patience`
    training stops after that many epochs without a better one. `model.pt` then holds the best
    epoch's weights (the last epoch's without a validation set), BatchNorm re-estimated. A
    resumable state is written after every epoch (`last.pt`); `stop_after` ends the run after
    that many epochs in total without finishing (an interruption). Returns the history.
    """
    from tqdm.auto import tqdm

    device = pick_device(cfg.device)
    encoder, objective = build(method, cfg, ts.n_classes, seed)
    encoder.to(device)
    objective.to(device)
    optimizer = torch.optim.Adam(
        list(encoder.parameters()) + list(objective.parameters()), lr=cfg.lr, weight_decay=cfg.weight_decay
    )
    ident = checkpoint.identity(method, cfg, seed, ts.n_classes)
    final, last, best_path = out_dir / "model.pt", out_dir / "last.pt", out_dir / "best.pt"
    if final.exists() and checkpoint.resumable(done := checkpoint.load(final, device), ident):
        return history_frame(done["history"])
    history, first_epoch = [], 1
    rule = EarlyStopping(cfg.patience if validation is not None else 0)
    if last.exists() and checkpoint.resumable(state := checkpoint.load(last, device), ident):
        encoder.load_state_dict(state["encoder"])
        objective.load_state_dict(state["objective"])
        optimizer.load_state_dict(state["optimizer"])
        history, first_epoch, rule = state["history"], state["epoch"] + 1, EarlyStopping(**state["best"])
    end = cfg.epochs if stop_after is None else min(cfg.epochs, stop_after)
    stopped = False
    for epoch in tqdm(range(first_epoch, end + 1), desc=f"train {method}", disable=not progress, unit="epoch"):
        row = _epoch(encoder, objective, optimizer, images, ts, cfg, seed, epoch, device)
        if validation is not None and (epoch % cfg.validate_every == 0 or epoch == cfg.epochs):
            row.update(validate(encoder, images, validation, cfg.eval_batch))
            if rule.observe(epoch, row["val_r1"]):
                checkpoint.save(best_path, ident, encoder, objective, None, epoch, [], ts.track_ids)
        history.append(row)
        stopped = rule.should_stop(epoch)
        checkpoint.save(last, ident, encoder, objective, optimizer, epoch, history, ts.track_ids, best=rule.state())
        if stopped:
            break
    if not (stopped or (history and history[-1]["epoch"] == cfg.epochs)):
        return history_frame(history)  # interrupted: resumable from last.pt
    chosen = rule.best_epoch if rule.best_epoch else history[-1]["epoch"]
    if chosen != history[-1]["epoch"]:
        kept = checkpoint.load(best_path, device)
        encoder.load_state_dict(kept["encoder"])
        objective.load_state_dict(kept["objective"])
    recalibrate_batchnorm(encoder, images, ts.rows, seed=seed)
    for row in history:
        row["chosen"] = row["epoch"] == chosen
    checkpoint.save(final, ident, encoder, objective, None, chosen, history, ts.track_ids, best=rule.state())
    best_path.unlink(missing_ok=True)
    last.unlink(missing_ok=True)
    return history_frame(history)


@dataclass
class EarlyStopping:
    """The budget rule's memory: the best validation Recall@1 so far and its epoch (ties keep the
    earlier epoch); with `patience` > 0, stop once that many epochs passed without a better one."""

    patience: int = 0
    best_epoch: int = 0
    best_r1: float = -1.0

    def observe(self, epoch: int, val_r1: float) -> bool:
        """Record a validation score; True if it is the best so far."""
        if val_r1 > self.best_r1:
            self.best_epoch, self.best_r1 = epoch, val_r1
            return True
        return False

    def should_stop(self, epoch: int) -> bool:
        return bool(self.patience and self.best_epoch and epoch - self.best_epoch >= self.patience)

    def state(self) -> dict:
        return {"patience": self.patience, "best_epoch": self.best_epoch, "best_r1": self.best_r1}


def replay(val_r1: dict[int, float], patience: int, epochs: int) -> tuple[int, int]:
    """(chosen epoch, last epoch run) of the budget rule on a history of validation scores by epoch."""
    rule = EarlyStopping(patience)
    for epoch in range(1, epochs + 1):
        if epoch in val_r1:
            rule.observe(epoch, val_r1[epoch])
        if rule.should_stop(epoch):
            return rule.best_epoch, epoch
    return (rule.best_epoch or epochs), epochs


def history_frame(history: list[dict]) -> pd.DataFrame:
    frame = pd.DataFrame(history)
    for column in HISTORY_COLUMNS:
        if column not in frame:
            frame[column] = False if column == "chosen" else np.nan
    return frame[HISTORY_COLUMNS]


@torch.no_grad()
def validate(encoder: nn.Module, images: np.ndarray, validation: ValidationSet, batch: int) -> dict[str, float]:
    """Validation Recall@1/5/10 (%) of the encoder as it is now (eval mode, running BatchNorm)."""
    was_training = encoder.training  # embed_batch puts it in eval mode
    rows = np.concatenate([validation.db_rows, validation.query_rows])
    z = np.concatenate([embed_batch(encoder, read_batch(images, rows[part])) for part in passes(len(rows), batch)])
    recall = validation.recall(z[: len(validation.db_rows)], z[len(validation.db_rows) :])
    encoder.train(was_training)
    return recall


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
    # Mixed precision on a GPU only: the CPU path stays float32, bit for bit the pinned results.
    # The loss scale restarts at a resume (a GPU run resumed is equal up to float rounding).
    mixed = device.type == "cuda" and cfg.amp
    scaler = torch.amp.GradScaler("cuda") if mixed else None
    start, losses, correct, seen = time.perf_counter(), [], 0, 0
    for positions in epoch_batches(ts, cfg.batch_tracks, rng, objective.views):
        batch = read_batch(images, ts.rows[positions])
        views = augment(uint8_tensor(batch), cfg.augment_shift_deg, cfg.augment_dropout, generator)
        x = images_to_tensor(views, device)
        labels = torch.as_tensor(ts.labels[positions], device=device)
        with torch.autocast(device.type, dtype=torch.float16, enabled=mixed):
            result = objective(encoder(x), labels)
        optimizer.zero_grad(set_to_none=True)
        if scaler is None:
            result.loss.backward()
            optimizer.step()
        else:
            scaler.scale(result.loss).backward()
            scaler.step(optimizer)
            scaler.update()
        losses.append(result.loss.detach().item())
        correct, seen = correct + result.correct, seen + result.seen
    return {
        "epoch": epoch,
        "loss": float(np.mean(losses)) if losses else np.nan,
        "accuracy": correct / seen if seen else np.nan,
        "seconds": time.perf_counter() - start,
    }


#: Images per batch of the BatchNorm re-estimate: a result (each batch's variance is averaged), so
#: fixed, unlike `train.eval_batch`, which only says how many images an inference pass takes.
BATCHNORM_BATCH = 256


@torch.no_grad()
def recalibrate_batchnorm(
    encoder: PoleEncoder,
    images: np.ndarray,
    rows: np.ndarray,
    batch: int = BATCHNORM_BATCH,
    max_images: int = 4096,
    seed: int = 0,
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
