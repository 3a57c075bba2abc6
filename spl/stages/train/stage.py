"""Stage 05_train: train every configured method on the encoders' session, embed every observation.

Reads `03_track/observations.parquet` and `04_pole_image/images.npy` (rows read through the
file: spl/runs/npy_rows.py). First splits the tracks of the encoders' session (`train.session`, by
default the database session; `split.parquet`: track_id,
role; spl/stages/train/split.py): the methods train on the `train` tracks only, are validated on
the `validation` tracks, and
never see the `unseen` ones. Then, for every method and training seed (`seed + k`, k <
`train.seeds`), writes `05_train/<method>/seed<k>/` with `model.pt` (spl/encoders/checkpoint.py),
`history.csv` (epoch, loss, accuracy, seconds, validation Recall@1/5/10, the chosen epoch)
and `embeddings.npy` (float32, N x dim, row i = observation i). `random` is the untrained
encoder of each seed (BatchNorm statistics estimated like the trained ones, validated once);
`raw` (cosine similarity of flattened, normalised images) needs no training and writes no
embeddings: `spl.descriptors.raw` computes them for the rows an evaluation needs.

The encoders train one per process of a pool of `workers` (each at `train.threads` torch threads,
so a job gives the same bytes in a pool and in-process; one at a time on a GPU).

One loop serves both objectives: a batch is B distinct training tracks x 2 observations
from different scans; SL applies cross-entropy over track ids to all 2B images, CL applies
NT-Xent to the B pairs. Every method runs under the same budget rule (spl/stages/train/loop.py).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spl.compute import heap, parallel
from spl.compute.parallel import progress_enabled
from spl.config import TrainConfig
from spl.descriptors.raw import raw_embeddings
from spl.encoders import checkpoint
from spl.encoders.embedding import embed, pick_device
from spl.errors import InputFormatError
from spl.runs import catalog
from spl.runs.atomic import write_csv, write_json, write_parquet
from spl.runs.npy_rows import NpyRows
from spl.runs.pipeline import StageContext, StageOutput
from spl.stages import POLE_IMAGE, TRAIN
from spl.stages.train.loop import (
    build,
    history_frame,
    recalibrate_batchnorm,
    set_threads,
    train_encoder,
    validate,
)
from spl.stages.train.objectives import TRAINED
from spl.stages.train.sampler import TrainingSet, training_set
from spl.stages.train.split import Region, ValidationSet, pole_spacing, split_tracks, validation_set


def estimate_bytes(ctx: StageContext) -> int:
    """Every encoder's embeddings of every observation (float32), its weights and history beside them."""
    import pyarrow.parquet as pq

    from spl.stages import TRACK

    rows = pq.ParquetFile(ctx.input(TRACK, "observations.parquet")).metadata.num_rows
    cfg = ctx.config.train
    encoders = len(cfg.methods) * cfg.seeds
    return encoders * (rows * cfg.embedding_dim * 4 + (8 << 20))


def compute(ctx: StageContext) -> StageOutput:
    """Split the tracks, train every method per training seed (resuming), embed all observations."""
    config, cfg = ctx.config, ctx.config.train
    observations, images = catalog.observations(ctx.run), catalog.images(ctx.run)
    if len(images) != len(observations):
        raise InputFormatError(
            f"{ctx.input(POLE_IMAGE, 'images.npy')} has {len(images)} images for "
            f"{len(observations)} observations (expected one per observation)"
        )
    split, ts, validation = training_inputs(observations, config)
    write_parquet(ctx.output("split.parquet"), split)
    set_threads(cfg.threads)
    out = StageOutput(
        counts={
            "training_tracks": ts.n_classes,
            "training_observations": len(ts.rows),
            "validation_tracks": len(validation) if validation else 0,
            "validation_queries": len(validation.query_rows) if validation else 0,
            "tracks_by_role": split["role"].value_counts().to_dict(),
            "device": str(pick_device(cfg.device)),
        },
        outputs=["split.parquet"],
    )
    if "raw" in cfg.methods:
        out.outputs.append(_raw(ctx, images, validation))
    jobs = encoder_jobs(ctx, ts, validation)
    if jobs and jobs[0].method in TRAINED and ts.n_classes < 2:
        raise InputFormatError(
            f"{TRAIN.name}: {ts.n_classes} training track(s) with >= {cfg.min_track_observations} "
            f"observations in session {config.encoder_session}; {jobs[0].method} needs at least 2"
        )
    workers = 1 if pick_device(cfg.device).type == "cuda" else config.workers  # one GPU: one job at a time
    # on Dask: one task per method and seed, on the workers that have `parallel.train_resources`
    seconds = parallel.imap_spawned(
        train_and_embed,
        jobs,
        workers=workers,
        initializer=parallel.fixed_worker_threads,
        initargs=(cfg.threads,),
        env=parallel.PASSIVE_OPENMP,
        # every step makes the same activations and gradients again, each a fresh mapping that faults
        # in page by page otherwise (`benchmarks/bench_heap.py --pieces "05 training"`: an SL and a CL
        # job at once, six epochs of the paper run, 33.5 s against 30.3 s, 5.1 s in the kernel against
        # 1.8 s, the same weights and ~650 MB peak each); each job gives them back at its end
        keep_freed_memory=True,
        backend=config.parallel,
        resources=config.parallel.resources_of_training(),
    )
    for job, elapsed in zip(jobs, seconds):
        out.counts[f"{job.method}_seed{job.k}_seconds"] = round(elapsed, 2)
        out.outputs += [f"{job.folder_name}/{name}" for name in ("model.pt", "history.csv", "embeddings.npy")]
    return out


def region_of(observations, config) -> Region | None:
    """`train.split: region`'s parameters; the default buffer: two image radii (two discs that far
    apart do not touch) plus the median spacing of the training session's poles."""
    cfg = config.train
    if cfg.split != "region":
        return None
    own = observations[observations["session"] == config.encoder_session]
    buffer = cfg.region_buffer_m or 2 * config.image.radius + pole_spacing(own)
    return Region(cfg.region_share, cfg.region_block_m, buffer)


def training_inputs(observations, config) -> tuple:
    """(split of the training session's tracks, the training set, the validation set or None)."""
    cfg = config.train
    split = split_tracks(
        observations,
        config.encoder_session,
        cfg.min_track_observations,
        cfg.validation_share,
        cfg.unseen_share,
        config.seed,
        region_of(observations, config),
    )
    tracks = {role: split.loc[split["role"] == role, "track_id"].to_numpy() for role in ("train", "validation")}
    ts = training_set(observations, config.encoder_session, cfg.min_track_observations, tracks["train"])
    validation = None
    if len(tracks["validation"]):
        validation = validation_set(
            observations,
            config.encoder_session,
            tracks["validation"],
            config.track.spl_max_points,
            cfg.validation_queries,
            config.seed,
        )
    return split, ts, validation


@dataclass
class EncoderJob:
    """One encoder to train (or initialise) and embed with: a method and training seed (picklable)."""

    method: str
    seed: int
    k: int  # the folder index: `<method>/seed<k>`
    folder: Path
    images: Path  # 04_pole_image/images.npy
    cfg: TrainConfig
    ts: TrainingSet
    validation: ValidationSet | None
    progress: bool

    @property
    def folder_name(self) -> str:
        return f"{self.method}/seed{self.k}"


def encoder_jobs(ctx: StageContext, ts: TrainingSet, validation: ValidationSet | None) -> list[EncoderJob]:
    """Every encoder of the stage, the trained ones first (the longest jobs start first in a pool)."""
    config, cfg = ctx.config, ctx.config.train
    methods = [m for m in cfg.methods if m in TRAINED] + [m for m in cfg.methods if m not in TRAINED and m != "raw"]
    jobs = []
    for method in methods:
        for k in range(cfg.seeds):
            folder = ctx.out_dir / f"{method}/seed{k}"
            folder.mkdir(parents=True, exist_ok=True)
            if ctx.force:
                for name in ("model.pt", "last.pt", "best.pt"):
                    (folder / name).unlink(missing_ok=True)
            jobs.append(
                EncoderJob(
                    method,
                    config.seed + k,
                    k,
                    folder,
                    ctx.input(POLE_IMAGE, "images.npy"),
                    cfg,
                    ts,
                    validation,
                    progress_enabled(ctx.progress) and config.workers <= 1,  # bars of parallel jobs interleave
                )
            )
    return jobs


def _raw(ctx: StageContext, images: np.ndarray, validation: ValidationSet | None) -> str:
    """raw needs no training: its description and, where there are validation tracks, its score."""
    record = {
        "method": "raw",
        "embedding": "flattened image, L2-normalised",
        "note": "computed on demand by spl.descriptors.raw",
    }
    if validation is not None:
        record["validation"] = validation.recall(
            raw_embeddings(images, validation.db_rows), raw_embeddings(images, validation.query_rows)
        )
    write_json(ctx.output("raw/method.json"), record)
    return "raw/method.json"


def train_and_embed(job: EncoderJob) -> float:
    """Train (or resume, or reuse) one encoder and write its embeddings; seconds taken."""
    try:
        return _train_and_embed(job)
    finally:
        heap.release_freed_memory()


def _train_and_embed(job: EncoderJob) -> float:
    start = time.perf_counter()
    method, seed, cfg, folder, ts, validation = job.method, job.seed, job.cfg, job.folder, job.ts, job.validation
    images, progress = NpyRows(job.images), job.progress
    if method == "random":
        encoder, _ = build(method, cfg, ts.n_classes, seed)
        encoder.to(pick_device(cfg.device))
        recalibrate_batchnorm(encoder, images, ts.rows, seed=seed)  # as trained ones
        row = {
            "epoch": 0,
            "chosen": True,
            **(validate(encoder, images, validation, cfg.eval_batch) if validation is not None else {}),
        }
        checkpoint.save(
            folder / "model.pt",
            checkpoint.identity(method, cfg, seed, ts.n_classes),
            encoder,
            None,
            None,
            0,
            [row],
            ts.track_ids,
        )
        history = history_frame([row])
    else:
        history = train_encoder(method, images, ts, cfg, seed, folder, validation, progress=progress)
    write_csv(folder / "history.csv", history)
    embed(
        checkpoint.load_encoder(folder / "model.pt", pick_device(cfg.device)),
        images,
        folder / "embeddings.npy",
        cfg.eval_batch,
        progress=progress,
    )
    return time.perf_counter() - start
