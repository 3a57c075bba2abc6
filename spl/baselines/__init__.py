"""Hand-made descriptors scored beside the learned encoders: no training, the same protocol.

Each module computes descriptors of Pole-Images (`describe`, (n, rows, cols) uint8 -> float32
arrays) and compares them (`similarity`, (Q, ...) x (D, ...) -> (Q, D), higher is more alike);
06_range_analysis and 07_range_sweep rank with it under the protocol's tie rule:

- `fourier` (fourier.py): magnitudes of each row's DFT along theta, cosine (LiDAR Iris's
  Fourier-domain rotation invariance);
- `ringkey` (ringkey.py): a Scan Context ring x sector grid of maximum height, column-wise
  cosine at the best column shift (Kim & Kim, IROS 2018).

`raw` (the flattened image, cosine; spl.train.embedding.raw_embeddings) is the floor they share.
"""

from __future__ import annotations

from types import ModuleType

from spl.baselines import fourier, ringkey

HANDMADE: dict[str, ModuleType] = {"fourier": fourier, "ringkey": ringkey}
