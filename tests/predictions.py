"""Predictions as a tool outside the study writes them for `spl score`: one similarity per (draw,
query, database entry) of an `spl export` folder's draws."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from threadpoolctl import threadpool_limits


def long_predictions(bench: Path, describe, method: str, train_seed: int = -1) -> pd.DataFrame:
    """`describe(rows) -> (n, dim)` unit descriptors of observation rows, compared by cosine."""
    database, queries = pd.read_parquet(bench / "database.parquet"), pd.read_parquet(bench / "queries.parquet")
    blocks = []
    for (seed, size, session, name), q in queries.groupby(["seed", "database", "session", "query_set"]):
        d = database[(database["seed"] == seed) & (database["database"] == size)]
        with threadpool_limits(1, user_api="blas"):  # as 06 ranks: the last digits must not depend on threads
            sim = describe(q["row"].to_numpy()).astype(np.float64) @ describe(d["row"].to_numpy()).astype(np.float64).T
        blocks.append(
            pd.DataFrame(
                {
                    "seed": seed,
                    "database": size,
                    "session": session,
                    "query_set": name,
                    "query_obs_id": np.repeat(q["obs_id"].to_numpy(), len(d)),
                    "entry_obs_id": np.tile(d["obs_id"].to_numpy(), len(q)),
                    "similarity": sim.ravel(),
                    "method": method,
                    "train_seed": train_seed,
                }
            )
        )
    return pd.concat(blocks, ignore_index=True)
