"""Hand-made descriptors scored beside the learned encoders: no training, the same protocol.

Every module compares its descriptors with `similarity` ((Q, ...) x (D, ...) -> (Q, D), higher is
more alike), with which 06_range_analysis (and 07_range_sweep for the image ones) ranks under the
protocol's tie rule. The image ones (`IMAGE_BASED`) describe Pole-Images (`describe`, (n, rows,
cols) uint8 -> float32 arrays); the point one describes an observation's points
(spl/evaluate/points.py reads them from the scans):

- `fourier` (fourier.py): magnitudes of each row's DFT along theta, cosine (LiDAR Iris's
  Fourier-domain rotation invariance);
- `ringkey` (ringkey.py): a Scan Context ring x sector grid of maximum height, column-wise
  cosine at the best column shift (Kim & Kim, IROS 2018);
- `fpfh` (fpfh.py): Open3D's FPFH at the pole centre of the observation's points, Euclidean
  (Rusu et al., ICRA 2009).

`raw` (the flattened image, cosine; spl.train.embedding.raw_embeddings) is the floor they share.
"""

from __future__ import annotations

from types import ModuleType

from spl.baselines import fourier, fpfh, ringkey

IMAGE_BASED: dict[str, ModuleType] = {"fourier": fourier, "ringkey": ringkey}
POINT_BASED: dict[str, ModuleType] = {"fpfh": fpfh}
HANDMADE: dict[str, ModuleType] = {**IMAGE_BASED, **POINT_BASED}
