"""A trained encoder of 05_train as a descriptor: 05's embeddings of the study's observations,
or new images embedded by its `model.pt` (07's sweep); unit vectors compared by cosine.

One instance per method and training seed folder (`sl`, `cl`, `random`; seed folder k)."""

from __future__ import annotations

import numpy as np

from spl import stages
from spl.descriptors.base import Descriptor
from spl.runs import catalog


class Encoder(Descriptor):
    reads = "encoder"

    def __init__(self, run, method: str, k: int = 0):
        self.run, self.name, self.k = run, method, k
        self._encoder = None

    def stored(self, rows: np.ndarray) -> np.ndarray:
        """05's embeddings of observation rows, in the order asked (read in row order)."""
        rows = np.asarray(rows, dtype=np.int64)
        embeddings = catalog.embeddings(self.run, self.name, self.k)
        order = np.argsort(rows)
        out = np.empty((len(rows), embeddings.shape[1]), dtype=np.float32)
        out[order] = embeddings[rows[order]]
        return out

    def describe(self, batch: np.ndarray) -> np.ndarray:
        """Embeddings of new images by the encoder's `model.pt`, `train.eval_batch` at a time."""
        from spl.encoders import checkpoint  # torch is loaded only where new images are embedded
        from spl.encoders.embedding import embed_batch, passes, pick_device

        config = self.run.config
        if self._encoder is None:
            path = self.run.input(stages.TRAIN, f"{self.name}/seed{self.k}/model.pt")
            self._encoder = checkpoint.load_encoder(path, pick_device(config.train.device))
        parts = [embed_batch(self._encoder, batch[part]) for part in passes(len(batch), config.train.eval_batch)]
        return np.concatenate(parts) if parts else np.zeros((0, self._encoder.head.out_features), np.float32)
