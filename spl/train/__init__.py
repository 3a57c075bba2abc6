"""Stage 05_train: supervised (SL) and contrastive (CL) encoders of Pole-Images, plus baselines.

Reads `03_track/observations.parquet` and `04_pole_image/images.npy` (memory-mapped); trains
on the training session only; writes per method `05_train/<method>/` with `model.pt`
(weights, optimizer, epoch, config, seed), `history.csv` (epoch, loss, accuracy, seconds)
and `embeddings.npy` (float32, N x dim, row i = observation i). `random` is the untrained
encoder; `raw` (cosine similarity of flattened, normalised images) needs no training and
writes no embeddings: `raw_embeddings` computes them for the rows an evaluation needs.

One loop serves both objectives: a batch is B distinct training tracks x 2 observations
from different scans; SL applies cross-entropy over track ids to all 2B images, CL applies
NT-Xent to the B pairs. Every random choice of epoch e derives from (seed, e), so a run
resumed from the checkpoint of epoch e - 1 continues exactly as an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from torch import nn

from spl.artifacts import Run, StageResult, atomic_path, fingerprint, timed, write_csv, write_json
from spl.config import Config
from spl.train.config import TrainConfig
from spl.train.losses import classification, nt_xent
from spl.train.model import PoleEncoder, images_to_tensor

STAGE = "05_train"
TRACK_STAGE, IMAGE_STAGE = "03_track", "04_pole_image"


def pick_device(name: str = "auto") -> torch.device:
    """CUDA when available (or asked for), else the CPU."""
    if name == "cuda" or (name == "auto" and torch.cuda.is_available()):
        return torch.device("cuda")
    return torch.device("cpu")


def set_threads(threads: int) -> None:
    torch.set_num_threads(threads or os.cpu_count() or 1)


# --------------------------------------------------------------------------- data


@dataclasses.dataclass
class TrainingSet:
    """Training-session observations grouped by track: rows into images.npy and class labels."""

    rows: np.ndarray  # (M,) row of each usable observation in observations / images
    labels: np.ndarray  # (M,) class index 0..n_classes-1 (one class per track)
    starts: np.ndarray  # (n_classes + 1,) rows[starts[c]:starts[c+1]] belong to class c
    track_ids: np.ndarray  # (n_classes,) the track id of each class

    @property
    def n_classes(self) -> int:
        return len(self.track_ids)


def training_set(observations: pd.DataFrame, session: str, min_observations: int) -> TrainingSet:
    """Tracks of `session` with at least `min_observations` observations from distinct scans."""
    obs = observations.reset_index(drop=True)
    train = obs[obs["session"] == session]
    scans_per_track = train.groupby("track_id")["utime"].nunique()
    keep = np.sort(scans_per_track.index[scans_per_track >= min_observations].to_numpy())
    train = train[train["track_id"].isin(keep)]
    # One observation per (track, scan): two views of a pair must come from different scans.
    train = train.drop_duplicates(["track_id", "utime"]).sort_values(["track_id", "utime"], kind="stable")
    labels = np.searchsorted(keep, train["track_id"].to_numpy())
    starts = np.searchsorted(labels, np.arange(len(keep) + 1))
    return TrainingSet(train.index.to_numpy(), labels, starts, keep)


def epoch_batches(ts: TrainingSet, batch_tracks: int, rng: np.random.Generator) -> list[np.ndarray]:
    """One epoch: every class once, in batches of B classes x 2 distinct observations.

    Returns a list of (2B,) positions into ts.rows / ts.labels: the B first views, then
    the B second views.
    """
    order = rng.permutation(ts.n_classes)
    batches = []
    for start in range(0, len(order), batch_tracks):
        classes = order[start:start + batch_tracks]
        if len(classes) < 2:
            continue  # a lone track has no negative
        size = ts.starts[classes + 1] - ts.starts[classes]
        first = rng.integers(0, size)
        second = (first + rng.integers(1, size)) % size  # a different observation
        a, b = ts.starts[classes] + first, ts.starts[classes] + second
        batches.append(np.concatenate([a, b]))
    return batches


def augment(x: torch.Tensor, shift_deg: int, dropout: float, generator: torch.Generator) -> torch.Tensor:
    """Random column roll (yaw error) per image and random emptying of occupied pixels."""
    if shift_deg:
        shifts = torch.randint(-shift_deg, shift_deg + 1, (x.shape[0],), generator=generator)
        cols = x.shape[-1]
        idx = (torch.arange(cols)[None, :] - shifts[:, None]) % cols  # (B, W)
        x = torch.gather(x, 3, idx[:, None, None, :].expand_as(x))
    if dropout:
        keep = torch.rand(x.shape, generator=generator) >= dropout
        x = x * keep
    return x


# --------------------------------------------------------------------------- training


class Classifier(nn.Module):
    """Linear classifier on the embedding (SL); the embedding is what retrieval uses."""

    def __init__(self, dim: int, n_classes: int):
        super().__init__()
        self.fc = nn.Linear(dim, n_classes)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.fc(z)


def build(method: str, cfg: TrainConfig, n_classes: int, seed: int) -> tuple[PoleEncoder, Classifier | None]:
    torch.manual_seed(seed)
    encoder = PoleEncoder(cfg.widths, cfg.embedding_dim)
    head = Classifier(cfg.embedding_dim, n_classes) if method == "sl" else None
    return encoder, head


def _parameters(encoder: nn.Module, head: nn.Module | None) -> list[nn.Parameter]:
    return list(encoder.parameters()) + (list(head.parameters()) if head is not None else [])


def train_encoder(method: str, images: np.ndarray, ts: TrainingSet, cfg: TrainConfig, seed: int, out_dir: Path,
                  stop_after: int | None = None, progress: bool = False) -> pd.DataFrame:
    """Train (or resume) one encoder; checkpoint `out_dir/model.pt` after every epoch.

    `stop_after` ends the run after that many epochs in total (simulates an interruption).
    Returns the history (epoch, loss, accuracy, seconds).
    """
    device = pick_device(cfg.device)
    encoder, head = build(method, cfg, ts.n_classes, seed)
    encoder.to(device)
    if head is not None:
        head.to(device)
    optimizer = torch.optim.Adam(_parameters(encoder, head), lr=cfg.lr, weight_decay=cfg.weight_decay)
    checkpoint_path = out_dir / "model.pt"
    history: list[dict] = []
    first_epoch = 1
    identity = {"method": method, "config": dataclasses.asdict(cfg), "seed": seed, "n_classes": ts.n_classes}
    if checkpoint_path.exists():
        state = torch.load(checkpoint_path, map_location=device, weights_only=False)
        if all(state.get(k) == v for k, v in identity.items()):
            encoder.load_state_dict(state["encoder"])
            if head is not None:
                head.load_state_dict(state["head"])
            optimizer.load_state_dict(state["optimizer"])
            history, first_epoch = state["history"], state["epoch"] + 1
    last = cfg.epochs if stop_after is None else min(cfg.epochs, stop_after)
    from tqdm.auto import tqdm

    for epoch in tqdm(range(first_epoch, last + 1), desc=f"train {method}", disable=not progress, unit="epoch"):
        rng = np.random.default_rng([seed, epoch])
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
        encoder.train()
        if head is not None:
            head.train()
        start, losses, correct, seen = time.perf_counter(), [], 0, 0
        for positions in epoch_batches(ts, cfg.batch_tracks, rng):
            rows = ts.rows[positions]
            order = np.argsort(rows, kind="stable")  # memmap reads in file order
            batch = np.empty((len(rows),) + images.shape[1:], dtype=np.uint8)
            batch[order] = images[rows[order]]
            x = augment(images_to_tensor(batch), cfg.augment_shift_deg, cfg.augment_dropout, generator).to(device)
            z = encoder(x)  # (2B, dim)
            n = len(rows) // 2
            if method == "sl":
                labels = torch.as_tensor(ts.labels[positions], device=device)
                logits = head(z)
                loss = classification(logits, labels)
                correct += int((logits.argmax(1) == labels).sum())
            else:
                loss = nt_xent(z[:n], z[n:], cfg.temperature)
                sim = z[:n] @ z[n:].T
                correct += int((sim.argmax(1) == torch.arange(n, device=device)).sum())
            seen += len(rows) if method == "sl" else n
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            losses.append(loss.detach().item())
        if epoch == cfg.epochs:
            recalibrate_batchnorm(encoder, images, ts.rows, cfg.eval_batch, seed=seed)
        history.append({"epoch": epoch, "loss": float(np.mean(losses)) if losses else np.nan,
                        "accuracy": correct / seen if seen else np.nan,
                        "seconds": time.perf_counter() - start})
        state = {**identity, "encoder": encoder.state_dict(), "head": head.state_dict() if head is not None else None,
                 "optimizer": optimizer.state_dict(), "epoch": epoch, "history": history,
                 "track_ids": ts.track_ids}
        with atomic_path(checkpoint_path) as tmp:
            torch.save(state, tmp)
    return pd.DataFrame(history, columns=["epoch", "loss", "accuracy", "seconds"])


@torch.no_grad()
def recalibrate_batchnorm(encoder: PoleEncoder, images: np.ndarray, rows: np.ndarray, batch: int = 256,
                          max_images: int = 4096, seed: int = 0) -> None:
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
        encoder(images_to_tensor(images[rows[start:start + batch]], device))
    for m, momentum in zip(norms, saved):
        m.momentum = momentum
    encoder.eval()


def load_encoder(path: Path, device: torch.device | str = "cpu") -> PoleEncoder:
    """The encoder saved in a model.pt (in eval mode)."""
    state = torch.load(path, map_location=device, weights_only=False)
    cfg = state["config"]
    encoder = PoleEncoder(cfg["widths"], cfg["embedding_dim"])
    encoder.load_state_dict(state["encoder"])
    return encoder.to(device).eval()


@torch.no_grad()
def embed(encoder: PoleEncoder, images: np.ndarray, out_path: Path, batch: int = 256, progress: bool = False) -> None:
    """Embeddings of every image, streamed in order into `out_path` (float32, N x dim)."""
    from tqdm.auto import tqdm

    device = next(encoder.parameters()).device
    encoder.eval()
    dim = encoder.head.out_features
    with atomic_path(out_path) as tmp:
        out = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float32, shape=(len(images), dim))
        for start in tqdm(range(0, len(images), batch), desc="embed", disable=not progress, unit="batch"):
            out[start:start + batch] = encoder(images_to_tensor(images[start:start + batch], device)).cpu().numpy()
        out.flush()
        del out


def raw_embeddings(images: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The `raw` baseline for selected rows: flattened images, L2-normalised (float32)."""
    flat = np.asarray(images[np.sort(rows)], dtype=np.float32).reshape(len(rows), -1)
    flat = flat[np.argsort(np.argsort(rows))]
    norm = np.linalg.norm(flat, axis=1, keepdims=True)
    return flat / np.maximum(norm, 1e-12)


# --------------------------------------------------------------------------- stage


def run(config: Config, run: Run, force: bool = False, progress: bool | None = None) -> StageResult:
    """Train every configured method (resuming from checkpoints) and embed all observations."""
    from spl.parallel import progress_enabled

    progress = progress_enabled(progress)
    cfg = config.train
    stages = run.manifest().get("stages", {})
    upstream = {s: stages.get(s, {}).get("cache_key", "") for s in (TRACK_STAGE, IMAGE_STAGE)}
    key = fingerprint({"stage": STAGE, "params": config.section("train"), "seed": config.seed, **upstream})
    if not force and (cached := run.cached(STAGE, key)):
        run.record(STAGE, cached)
        return cached
    observations = pd.read_parquet(run.dir / TRACK_STAGE / "observations.parquet")
    images = np.load(run.dir / IMAGE_STAGE / "images.npy", mmap_mode="r")
    if len(images) != len(observations):
        raise ValueError(f"{run.dir / IMAGE_STAGE / 'images.npy'} has {len(images)} images for "
                         f"{len(observations)} observations (expected one per observation)")
    ts = training_set(observations, config.train_session, cfg.min_track_observations)
    set_threads(cfg.threads)
    out_dir = run.stage_dir(STAGE)
    outputs, counts = [], {"training_tracks": ts.n_classes, "training_observations": len(ts.rows),
                           "device": str(pick_device(cfg.device))}
    with timed() as clock:
        for method in cfg.methods:
            method_dir = out_dir / method
            method_dir.mkdir(parents=True, exist_ok=True)
            if force and (method_dir / "model.pt").exists():
                (method_dir / "model.pt").unlink()
            if method == "raw":
                write_json(method_dir / "method.json", {"method": "raw", "embedding": "flattened image, L2-normalised",
                                                        "note": "computed on demand by spl.train.raw_embeddings"})
                outputs.append(f"{method}/method.json")
                continue
            if method in ("sl", "cl") and ts.n_classes < 2:
                raise ValueError(f"05_train: {ts.n_classes} training track(s) with >= {cfg.min_track_observations} "
                                 f"observations in session {config.train_session}; {method} needs at least 2")
            start = time.perf_counter()
            if method == "random":
                encoder, _ = build(method, cfg, ts.n_classes, config.seed)
                encoder.to(pick_device(cfg.device))
                recalibrate_batchnorm(encoder, images, ts.rows, cfg.eval_batch, seed=config.seed)  # as trained ones
                state = {"method": method, "config": dataclasses.asdict(cfg), "seed": config.seed, "epoch": 0,
                         "encoder": encoder.state_dict(), "history": []}
                with atomic_path(method_dir / "model.pt") as tmp:
                    torch.save(state, tmp)
                history = pd.DataFrame(columns=["epoch", "loss", "accuracy", "seconds"])
            else:
                history = train_encoder(method, images, ts, cfg, config.seed, method_dir, progress=progress)
            write_csv(method_dir / "history.csv", history)
            embed(load_encoder(method_dir / "model.pt", pick_device(cfg.device)), images,
                  method_dir / "embeddings.npy", cfg.eval_batch, progress=progress)
            counts[f"{method}_seconds"] = round(time.perf_counter() - start, 2)
            outputs += [f"{method}/model.pt", f"{method}/history.csv", f"{method}/embeddings.npy"]
    result = StageResult(outputs=outputs, counts=counts, cache_key=key, seconds=clock["seconds"])
    run.record(STAGE, result)
    return result


def load_embeddings(run: Run, method: str) -> np.ndarray:
    return np.load(run.dir / STAGE / method / "embeddings.npy", mmap_mode="r")


def load_history(run: Run, method: str) -> pd.DataFrame:
    return pd.read_csv(run.dir / STAGE / method / "history.csv")
