"""The descriptor contract: what every method the study scores provides, built in or a user's.

A descriptor turns observations into arrays (`describe`) and compares two sets of them
(`similarity`: higher is more alike). What it describes is declared by `reads`:

- "images": a batch of Pole-Images, (n, rows, cols) uint8 (04_pole_image's `images.npy` rows,
  07's sweep images);
- "points": a `PointBatch`, each observation's points in its pole frame (x, y about the pole
  centre in the world's axes, z above the pole's ground level) and where the robot was;
- "encoder": a trained encoder of 05_train; its descriptors are 05's embeddings (`Encoder`).

06_range_analysis, 07_range_sweep (image descriptors only) and 08_localize rank every method the
same way: `protocol.correct_ranks(describe(queries), describe(database), ..., similarity)`, the
similarities rounded to `protocol.SIMILARITY_DECIMALS` and ties counted against the query. A
descriptor's output for an observation must not depend on the other observations of its batch
(rows are described in whatever batches the stage finds convenient).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

READS = ("images", "points", "encoder")


@dataclass
class PointBatch:
    """Observations' points for a point descriptor: `clouds[i]` (N_i, 3) float64 in observation i's
    pole frame, `robots[i]` (3,) where the robot's sensor was, in the same frame."""

    clouds: list[np.ndarray]
    robots: np.ndarray

    def __len__(self) -> int:
        return len(self.clouds)


def cosine(query: np.ndarray, database: np.ndarray) -> np.ndarray:
    """(Q, D) cosine of unit descriptors, in float64: a float32 product's rounding (~1e-7) blurs ties
    and differs between BLAS kernels."""
    return np.asarray(query, dtype=np.float64) @ np.asarray(database, dtype=np.float64).T


class Descriptor:
    """One method of describing and comparing observations.

    Subclasses set `name` (how tables call it: lower case, digits and `_`) and `reads`, implement
    `describe`, and override `similarity` unless their descriptors are unit vectors compared by
    cosine. `from_config` builds one for a study (its parameters from the configuration);
    `available` says why a study cannot score it (None: it can).
    """

    name: ClassVar[str]
    reads: ClassVar[str] = "images"
    #: The dtype a stage keeps descriptors in: the one `similarity` computes in, converted once.
    dtype: ClassVar[type] = np.float32

    @classmethod
    def from_config(cls, config) -> Descriptor:
        return cls()

    @classmethod
    def available(cls, config) -> str | None:
        return None

    def describe(self, batch) -> np.ndarray:
        """(n, ...) descriptors of a batch: images (n, rows, cols) uint8, or a `PointBatch`."""
        raise NotImplementedError

    def similarity(self, query: np.ndarray, database: np.ndarray) -> np.ndarray:
        """(Q, D) similarity of query and database descriptors, higher is more alike (float64)."""
        return cosine(query, database)
