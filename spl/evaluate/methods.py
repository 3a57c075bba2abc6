"""Which methods an evaluation scores, and their unit embeddings of given observation rows."""

from __future__ import annotations

import numpy as np

from spl import catalog
from spl.artifacts import Run
from spl.config import Config
from spl.train.embedding import raw_embeddings


def available_methods(config: Config, run: Run) -> list[str]:
    """`evaluate.methods` (else `train.methods`) that have embeddings; `raw` always."""
    wanted = config.evaluate.methods or config.train.methods
    return [m for m in wanted if m == "raw" or catalog.has_embeddings(run, m)]


def training_seeds(config: Config, method: str) -> list[tuple[int, int]]:
    """(training seed, folder index k) of a method's encoders; `raw` has none (seed -1)."""
    if method == "raw":
        return [(-1, 0)]
    return [(config.seed + k, k) for k in range(config.train.seeds)]


def method_embeddings(run: Run, method: str, rows: np.ndarray, k: int = 0) -> np.ndarray:
    """Unit embeddings of the given observation rows for one method (training seed folder k)."""
    if method == "raw":
        return raw_embeddings(catalog.images(run), rows)
    embeddings = catalog.embeddings(run, method, k)
    order = np.argsort(rows)
    out = np.empty((len(rows), embeddings.shape[1]), dtype=np.float32)
    out[order] = embeddings[rows[order]]
    return out
