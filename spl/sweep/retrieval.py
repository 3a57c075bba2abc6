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

import numpy as np
import pandas as pd

from spl import catalog, stages
from spl.artifacts import Run
from spl.config import Config
from spl.evaluate import protocol
from spl.evaluate.methods import (
    UNTRAINED,
    available_methods,
    describe_images,
    method_embeddings,
    method_similarity,
    training_seeds,
)
from spl.evaluate.stage import landmark_groups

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
QUERY_CHUNK = 8192


def query_embedder(run: Run, config: Config, method: str, k: int):
    """A function of a batch of sweep images -> their descriptors, by one method's encoder of seed
    folder k (untrained methods: `raw`'s flattened, normalised images, the hand-made baselines')."""
    if method in UNTRAINED:
        return lambda images: describe_images(config, method, images)
    from spl.train import checkpoint
    from spl.train.embedding import embed_batch
    from spl.train.loop import pick_device

    encoder = checkpoint.load_encoder(
        run.input(stages.TRAIN, f"{method}/seed{k}/model.pt"), pick_device(config.train.device)
    )
    batch = config.train.eval_batch
    return lambda images: np.concatenate(
        [embed_batch(encoder, images[i : i + batch]) for i in range(0, len(images), batch)]
    )


def sweep_ranks(run: Run, config: Config, observations: pd.DataFrame, images: np.ndarray) -> pd.DataFrame:
    """RANK_COLUMNS: every sweep observation's rank per method, training seed and database draw.

    Queries are embedded a chunk at a time (never all of them at once: `raw` embeddings are the
    images themselves) and each chunk is ranked against every draw's database.
    """
    database = catalog.draws(run)[0]
    database = database[database["database"] == config.evaluate.database_size]
    draws = [(int(seed), entries) for seed, entries in database.groupby("seed", sort=True)]
    answered = observations["detected"].to_numpy() | (observations["variant"] == "true").to_numpy()
    landmark = observations["landmark_id"].to_numpy()
    groups = landmark_groups(catalog.landmarks(run), catalog.split(run))
    observations = observations.assign(landmarks=observations["landmark_id"].map(groups))
    out = []
    for method in available_methods(config, run, images_only=True):
        for train_seed, k in training_seeds(config, method):
            embed = query_embedder(run, config, method, k)
            dbs = [method_embeddings(run, method, entries["row"].to_numpy(), k) for _, entries in draws]
            for start in range(0, len(observations), QUERY_CHUNK):
                rows = np.arange(start, min(start + QUERY_CHUNK, len(observations)))
                query = embed(np.asarray(images[rows]))
                for (seed, entries), db in zip(draws, dbs):
                    out.append(_rank_chunk(observations, rows, query, (db, method), entries, answered, landmark))
                    out[-1] = out[-1].assign(method=method, train_seed=train_seed, seed=seed)
    if not out:
        return pd.DataFrame({c: pd.Series(dtype="int64") for c in RANK_COLUMNS})
    return pd.concat(out, ignore_index=True)[RANK_COLUMNS]


def _rank_chunk(observations, rows, query, db_of_method, entries, answered, landmark) -> pd.DataFrame:
    """Ranks of one chunk of sweep queries against one draw's database descriptors of one method
    (queries of landmarks outside it left out; unanswered `detected` queries last)."""
    db, method = db_of_method
    landmarks = entries["landmark_id"].to_numpy()
    held = np.isin(landmark[rows], landmarks)
    rows, query = rows[held], query[held]
    rank = np.full(len(rows), len(entries), dtype=np.int64)
    ok = answered[rows]
    if ok.any():
        rank[ok] = protocol.correct_ranks(query[ok], db, landmark[rows[ok]], landmarks, method_similarity(method))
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
