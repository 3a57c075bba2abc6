"""Sweep observations as queries against 06_range_analysis's database draws, every method and seed.

Each method embeds the sweep's images with its own encoder of each training seed (05_train's
`model.pt`; `raw` flattens them; the hand-made baselines describe them), and every sweep
observation is ranked against each database draw of the headline size (`evaluate.database_size`)
with the protocol's rule: the method's similarity (cosine, or the baseline's own), ties against
the query (`protocol.correct_ranks`). A `detected` observation whose
pole the detector missed ranks last (`rank = database_entries`: a miss at every K), and a query
whose landmark is not in a draw's database (a subsampled database) is left out of that draw.
`landmarks` is 06's group of the landmark (seen, unseen, validation, too_few_views).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from spl.compute import heap, parallel
from spl.config import Config
from spl.descriptors.methods import RowDescriptors, available_methods, descriptor, training_seeds
from spl.retrieval import protocol
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.npy_rows import NpyRows

RANK_COLUMNS = [
    "method",
    "variant",
    "train_seed",
    "seed",
    "database_entries",
    "obs_id",
    "landmark_id",
    "landmarks",
    "distance",
    "bearing_index",
    "n_points",
    "detected",
    "rank",
]
#: Queries per ranking task: a chunk's `fourier` descriptors are float64 (2,048 x 14,480 values:
#: 237 MB), and two workers hold one each. A multiple of ringkey's own chunk of 64.
QUERY_CHUNK = 2048
#: Fewer sweep observations are ranked in-process: each worker's start (torch) takes seconds.
POOL_MIN_QUERIES = 8192


def sweep_ranks(run: Run, config: Config, observations: pd.DataFrame, images_path: Path) -> pd.DataFrame:
    """RANK_COLUMNS: every sweep observation's rank per method, training seed and database draw.

    One task per method, training seed and chunk of queries (never all queries at once: `raw`
    embeddings are the images themselves), each ranked against every draw's database, on
    `workers` spawned processes at the stage's thread counts (from POOL_MIN_QUERIES observations);
    the frames are concatenated by method, training seed and draw (`in_draw_order`), so the bytes
    depend neither on the workers nor on the chunks.
    """
    database = catalog.draws(run)[0]
    database = database[database["database"] == config.evaluate.database_size]
    groups = protocol.landmark_groups(catalog.landmarks(run), catalog.split(run), config.unseen_session)
    observations = observations.assign(landmarks=observations["landmark_id"].map(groups))
    shared = RankInputs(run, observations, database, Path(images_path))
    tasks = [
        RankTask(shared, method, train_seed, k, start, min(start + QUERY_CHUNK, len(observations)))
        for method in available_methods(config, run, images_only=True)
        for train_seed, k in training_seeds(config, method)
        for start in range(0, len(observations), QUERY_CHUNK)
    ]
    out = parallel.imap_spawned(
        rank_task,
        tasks,
        workers=config.workers if len(observations) >= POOL_MIN_QUERIES else 1,
        initializer=parallel.fixed_worker_threads,
        initargs=(config.train.threads,),
        env=parallel.PASSIVE_OPENMP,
        # a chunk makes its similarities, ringkey's products and fourier's float64 descriptors draw
        # after draw; each task gives back what it freed, so a worker holds its draws' images and one
        # task's arrays at most
        keep_freed_memory=True,
        backend=config.parallel,
    )
    try:
        frames = in_draw_order(tasks, list(out))
    finally:
        _KEPT.clear()  # ranked in this process (one worker): nothing outlives the stage
    if not frames:
        return pd.DataFrame({c: pd.Series(dtype="int64") for c in RANK_COLUMNS})
    return pd.concat(frames, ignore_index=True)[RANK_COLUMNS]


def in_draw_order(tasks: list[RankTask], results: list[list[pd.DataFrame]]) -> list[pd.DataFrame]:
    """The tasks' frames (one per draw each) as method, training seed, draw, then query order: the
    same rows in the same order whatever the chunks of queries."""
    ordered = []
    for _, block in itertools.groupby(range(len(tasks)), key=lambda i: (tasks[i].method, tasks[i].train_seed)):
        block = list(block)
        for draw in range(len(results[block[0]])):
            ordered += [results[i][draw] for i in block]
    return ordered


@dataclass
class RankInputs:
    """What every ranking task reads (picklable: the run, the sweep's observations, 06's draws)."""

    run: Run
    observations: pd.DataFrame
    database: pd.DataFrame  # 06's draws of the headline database size
    images: Path  # 07's images.npy


@dataclass
class RankTask:
    inputs: RankInputs
    method: str
    train_seed: int
    k: int
    start: int  # the chunk's observations: start .. stop - 1
    stop: int


def rank_task(task: RankTask) -> list[pd.DataFrame]:
    """One chunk of sweep queries of one method and seed, ranked against every draw (in draw order).

    Only the answered queries are read and described: a `detected` one whose pole the detector
    missed ranks last whatever its descriptor (~14 % of the paper sweep's observations)."""
    observations = task.inputs.observations
    method, k = task.method, task.k
    draws = [(int(seed), entries) for seed, entries in task.inputs.database.groupby("seed", sort=True)]
    answered = observations["detected"].to_numpy() | (observations["variant"] == "true").to_numpy()
    landmark = observations["landmark_id"].to_numpy()
    rows = np.arange(task.start, task.stop)
    databases = _kept_databases(task.inputs, draws, (method, k))
    described, mine = descriptor(task.inputs.run, method, k), answered[rows]
    query = None  # a chunk of missed detections only: nothing to describe
    if mine.any():
        images = NpyRows(task.inputs.images)[rows[mine]]
        query = described.describe(images)  # `raw`'s sparse: ~1 % of a Pole-Image's cells hold a return
        del images
    query_index = np.cumsum(mine) - 1  # row i of the chunk -> its row of `query` (where answered)
    out = []
    for (seed, entries), database in zip(draws, databases):
        db = database.get(method, entries["row"].to_numpy(), k)
        frame = _rank_chunk(
            observations, rows, (query, query_index), (db, described.similarity), entries, answered, landmark
        )
        out.append(frame.assign(method=method, train_seed=task.train_seed, seed=seed))
        if database.made_bytes(method, k) > KEEP_BYTES:
            database.forget()  # made again by the next task: cheaper than holding it (fourier's float64)
    del query
    heap.release_freed_memory()
    return out


#: This process's database of each draw (its images, read once) and the descriptors of the method it
#: ranks now, kept from task to task: a worker ranks chunk after chunk of one method against the same
#: draws, and each fresh read of a draw's 1,122 images through a new memory map faults every page in
#: again (~0.13 s, a third of `raw`'s task).
_KEPT: dict = {}
#: The most bytes of one draw's database descriptors kept for the next task (`fourier`'s are 130 MB).
KEEP_BYTES = 32 * 2**20


def _kept_databases(inputs: RankInputs, draws: list[tuple[int, pd.DataFrame]], method: tuple[str, int]) -> list:
    """One `RowDescriptors` per draw of this process (made for the first task of these draws),
    holding the descriptors of `method` (a (name, k)) alone. A row's descriptors do not depend on
    the rows described with it (the descriptor contract), so keeping them changes no byte."""
    key = (str(inputs.run.dir), tuple((seed, entries["row"].to_numpy().tobytes()) for seed, entries in draws))
    if _KEPT.get("key") != key:
        _KEPT.clear()
        _KEPT.update(key=key, databases=[RowDescriptors(inputs.run, e["row"].to_numpy()) for _, e in draws])
    for database in _KEPT["databases"]:
        database.forget(keep=method)
    return _KEPT["databases"]


def _rank_chunk(observations, rows, queries, db_of_method, entries, answered, landmark) -> pd.DataFrame:
    """Ranks of one chunk of sweep queries against one draw's database descriptors of one method
    (queries of landmarks outside it left out; unanswered `detected` queries last). `queries`:
    (the answered rows' descriptors, each chunk row's index among them)."""
    (query, query_index), (db, similarity) = queries, db_of_method
    landmarks = entries["landmark_id"].to_numpy()
    held = np.flatnonzero(np.isin(landmark[rows], landmarks))
    rows = rows[held]
    rank = np.full(len(rows), len(entries), dtype=np.int64)
    ok = answered[rows]
    if ok.any():
        picked = query_index[held[ok]]  # indices: `raw`'s queries are a sparse matrix
        rank[ok] = protocol.correct_ranks(query[picked], db, landmark[rows[ok]], landmarks, similarity)
    meta = observations.iloc[rows]
    return pd.DataFrame(
        {
            "variant": meta["variant"].to_numpy(),
            "database_entries": len(entries),
            "obs_id": meta["obs_id"].to_numpy(),
            "landmark_id": meta["landmark_id"].to_numpy(),
            "landmarks": meta["landmarks"].to_numpy(),
            "distance": meta["distance"].to_numpy(),
            "bearing_index": meta["bearing_index"].to_numpy(),
            "n_points": meta["n_points"].to_numpy(),
            "detected": meta["detected"].to_numpy(),
            "rank": rank,
        }
    )
