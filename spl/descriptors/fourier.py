"""`fourier`: the magnitude of each Pole-Image row's discrete Fourier transform along theta.

Source: LiDAR Iris (Wang, Sun, Xu, Zhang, IROS 2020) obtains rotation invariance in the Fourier
domain: a yaw rotation of the sensor is a circular shift of the image's columns, and a circular
shift changes only the phase of the DFT along that axis. LiDAR Iris estimates the shift by phase
correlation and compares LoG-Gabor binary codes by Hamming distance; this baseline keeps the
invariance alone: the magnitudes |DFT_theta| of every row (rows x (cols // 2 + 1) values),
flattened, unit-normalised and compared by cosine similarity.

What differs from the original: the image is a pole-centred Pole-Image (80 radial rows of
3.75 cm, 360 one-degree columns), not a whole scan's bird's-eye iris of height bits; no Gabor
filtering; the magnitude discards the shift instead of estimating it (so it also forgets how
the rows' features line up with each other in theta, which a shift search would keep).
"""

from __future__ import annotations

import numpy as np
import scipy.fft

from spl.descriptors.base import Descriptor

BATCH = 1024  # images transformed at once: at most (1024 x 80, 181) complex64, 119 MB


def describe(images: np.ndarray) -> np.ndarray:
    """(n, rows * (cols // 2 + 1)) float32 unit descriptors of (n, rows, cols) images."""
    images = np.asarray(images)
    n, rows, cols = images.shape
    out = np.zeros((n, rows, cols // 2 + 1), dtype=np.float32)
    for start in range(0, n, BATCH):
        block = images[start : start + BATCH]
        # an empty row's transform is zero (half the rows of a paper image): only the others are made
        image, row = np.nonzero(block.any(axis=2))
        # scipy's FFT keeps float32 and runs ~10x numpy's on these small rows
        out[start + image, row] = np.abs(scipy.fft.rfft(block[image, row].astype(np.float32), axis=-1))
    out = out.reshape(n, -1)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.maximum(norm, 1e-12)


def similarity(query: np.ndarray, database: np.ndarray) -> np.ndarray:
    """(Q, D) cosine similarity of unit descriptors, in float64 (see `protocol.SIMILARITY_DECIMALS`)."""
    return np.asarray(query, dtype=np.float64) @ np.asarray(database, dtype=np.float64).T


class Fourier(Descriptor):
    name = "fourier"
    reads = "images"
    dtype = np.float64  # compared in float64: converted once, not once per comparison

    def describe(self, batch: np.ndarray) -> np.ndarray:
        return describe(batch)

    def similarity(self, query: np.ndarray, database: np.ndarray) -> np.ndarray:
        return similarity(query, database)
