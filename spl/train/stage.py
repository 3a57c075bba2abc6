"""Stage 05_train: train every configured method on the training session, embed every observation.

Reads `03_track/observations.parquet` and `04_pole_image/images.npy` (memory-mapped); writes
per method `05_train/<method>/` with `model.pt` (spl/train/checkpoint.py), `history.csv`
(epoch, loss, accuracy, seconds) and `embeddings.npy` (float32, N x dim, row i = observation
i). `random` is the untrained encoder (BatchNorm statistics estimated like the trained ones);
`raw` (cosine similarity of flattened, normalised images) needs no training and writes no
embeddings: `spl.train.embedding.raw_embeddings` computes them for the rows an evaluation needs.

One loop serves both objectives: a batch is B distinct training tracks x 2 observations
from different scans; SL applies cross-entropy over track ids to all 2B images, CL applies
NT-Xent to the B pairs.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

from spl import catalog
from spl.artifacts import write_csv, write_json
from spl.errors import InputFormatError
from spl.parallel import progress_enabled
from spl.pipeline import StageContext, StageOutput
from spl.stages import POLE_IMAGE, TRAIN
from spl.train import checkpoint
from spl.train.embedding import embed
from spl.train.loop import HISTORY_COLUMNS, build, pick_device, recalibrate_batchnorm, set_threads, train_encoder
from spl.train.sampler import TrainingSet, training_set


def compute(ctx: StageContext) -> StageOutput:
    """Train every configured method (resuming from checkpoints) and embed all observations."""
    config, cfg = ctx.config, ctx.config.train
    observations, images = catalog.observations(ctx.run), catalog.images(ctx.run)
    if len(images) != len(observations):
        raise InputFormatError(
            f"{ctx.input(POLE_IMAGE, 'images.npy')} has {len(images)} images for "
            f"{len(observations)} observations (expected one per observation)"
        )
    ts = training_set(observations, config.train_session, cfg.min_track_observations)
    set_threads(cfg.threads)
    out = StageOutput(
        counts={
            "training_tracks": ts.n_classes,
            "training_observations": len(ts.rows),
            "device": str(pick_device(cfg.device)),
        }
    )
    for method in cfg.methods:
        method_dir = ctx.out_dir / method
        method_dir.mkdir(parents=True, exist_ok=True)
        if ctx.force and (method_dir / "model.pt").exists():
            (method_dir / "model.pt").unlink()
        if method == "raw":
            write_json(
                method_dir / "method.json",
                {
                    "method": "raw",
                    "embedding": "flattened image, L2-normalised",
                    "note": "computed on demand by spl.train.embedding.raw_embeddings",
                },
            )
            out.outputs.append(f"{method}/method.json")
            continue
        start = time.perf_counter()
        _train_and_embed(ctx, method, images, ts, method_dir)
        out.counts[f"{method}_seconds"] = round(time.perf_counter() - start, 2)
        out.outputs += [f"{method}/model.pt", f"{method}/history.csv", f"{method}/embeddings.npy"]
    return out


def _train_and_embed(ctx: StageContext, method: str, images: np.ndarray, ts: TrainingSet, method_dir: Path) -> None:
    config, cfg = ctx.config, ctx.config.train
    progress = progress_enabled(ctx.progress)
    if method in ("sl", "cl") and ts.n_classes < 2:
        raise InputFormatError(
            f"{TRAIN.name}: {ts.n_classes} training track(s) with >= {cfg.min_track_observations} "
            f"observations in session {config.train_session}; {method} needs at least 2"
        )
    if method == "random":
        encoder, _ = build(method, cfg, ts.n_classes, config.seed)
        encoder.to(pick_device(cfg.device))
        recalibrate_batchnorm(encoder, images, ts.rows, cfg.eval_batch, seed=config.seed)  # as trained ones
        checkpoint.save(
            method_dir / "model.pt",
            checkpoint.identity(method, cfg, config.seed, ts.n_classes),
            encoder,
            None,
            None,
            0,
            [],
            ts.track_ids,
        )
        history = pd.DataFrame(columns=HISTORY_COLUMNS)
    else:
        history = train_encoder(method, images, ts, cfg, config.seed, method_dir, progress=progress)
    write_csv(method_dir / "history.csv", history)
    embed(
        checkpoint.load_encoder(method_dir / "model.pt", pick_device(cfg.device)),
        images,
        method_dir / "embeddings.npy",
        cfg.eval_batch,
        progress=progress,
    )
