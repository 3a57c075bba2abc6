"""`ringkey`: a Scan Context ring x sector grid of maximum height about the pole, best column shift.

Source: Scan Context (Kim & Kim, IROS 2018): the points about a place are binned into
N_r = 20 rings x N_s = 60 sectors, each bin holding the maximum height of its points (0 where
empty); two descriptors are compared column by column (a column is one sector's 20 rings) at
every circular column shift, and the distance is
    d(q, c) = min over shifts n of  1 - (1 / E_n) sum_j cos(q_j, c_{j+n}),
with the sum and E_n over the columns j that are non-empty in both (as the authors' reference
code does); the shift search makes it invariant to the sensor's yaw. Here similarity = 1 - d.

What differs from the original: the grid is about the pole, not the sensor, and spans the
Pole-Image's radius (3 m: 15 cm rings, 6-degree sectors) instead of 80 m; heights are above
the pole's ground level. The grid is computed from the Pole-Image (`image.encoding:
max_height`), which holds the same points' maximum height per (3.75 cm, 1 degree) cell: the
maximum over each 4 x 6 block of cells is the maximum over the ring x sector bin, with the
image's height quantisation (z_max / 254 = 3.1 cm). Scan Context's ring key (a fast
pre-selection by ring occupancy) is not needed: every database entry is compared.

Vectorised: the column-wise cosine sums and the counts of shared non-empty columns at every
shift are circular cross-correlations over the sectors, computed with real FFTs for all pairs.
"""

from __future__ import annotations

import numpy as np

RINGS, SECTORS = 20, 60
QUERY_CHUNK = 64  # queries compared at once: (60, 64, D) float64 scores, 34 MB for 1,116 entries


def describe(images: np.ndarray, z_max: float = 8.0) -> np.ndarray:
    """(n, RINGS, SECTORS) float32 maximum height (m) per bin of (n, rows, cols) max-height images."""
    images = np.asarray(images)
    n, rows, cols = images.shape
    if rows % RINGS or cols % SECTORS:
        raise ValueError(
            f"ringkey needs image rows divisible by {RINGS} and cols by {SECTORS}, got {rows} x {cols} "
            f"(image.rows, image.cols)"
        )
    blocks = images.reshape(n, RINGS, rows // RINGS, SECTORS, cols // SECTORS).max(axis=(2, 4)).astype(np.float32)
    # Pixel v holds heights round to (v - 1) steps; v = 1 (ground: [0, half a step)) counts a quarter
    # step, so every bin with a return is non-zero, as in Scan Context (only empty bins are 0).
    steps = np.where(blocks > 1, blocks - 1, np.float32(0.25))
    return np.where(blocks > 0, steps * np.float32(z_max / 254.0), 0).astype(np.float32)


def _spectra(grids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Of (n, RINGS, SECTORS) grids: (F, n, RINGS) spectra over the sectors of the unit columns
    (an empty column stays zero), (n, SECTORS) non-empty column masks, and (SECTORS, SECTORS, n)
    those masks rolled: [s, j, i] = mask of entry i's column j + s."""
    grids = np.asarray(grids, dtype=np.float64)
    norm = np.linalg.norm(grids, axis=1, keepdims=True)
    unit = grids / np.where(norm > 0, norm, 1.0)
    spectra = np.ascontiguousarray(np.fft.rfft(unit, axis=-1).transpose(2, 0, 1))
    masks = (norm[:, 0, :] > 0).astype(np.float64)
    shift = (np.arange(SECTORS)[:, None] + np.arange(SECTORS)[None, :]) % SECTORS  # [s, j] -> j + s
    return spectra, masks, np.ascontiguousarray(masks[:, shift].transpose(1, 2, 0))


def _shifted(query: tuple, database: tuple) -> np.ndarray:
    """(SECTORS, Q, D) scores of `shifted_scores` from `_spectra` of both sides."""
    (qf, qm, _), (df, _, d_rolled) = query, database
    # sum_j a[j] b[j + s] = irfft(conj(A) * B)[s]; summed over rings: one matrix product per frequency
    cos_sum = np.fft.irfft(np.conj(qf) @ df.transpose(0, 2, 1), n=SECTORS, axis=0)
    shared = qm @ d_rolled  # (SECTORS, Q, D): columns non-empty in both at each shift
    cos_sum *= np.divide(1.0, shared, out=np.zeros_like(shared), where=shared > 0.5)
    return cos_sum


def shifted_scores(query: np.ndarray, database: np.ndarray) -> np.ndarray:
    """(SECTORS, Q, D) mean column cosine of query q against database entry d rolled by n sectors
    (column j of q against column j + n of d), over the columns non-empty in both (0 where none)."""
    return _shifted(_spectra(query), _spectra(database))


def similarity(query: np.ndarray, database: np.ndarray) -> np.ndarray:
    """(Q, D) Scan Context similarity (1 - distance) at the best shift, in query chunks."""
    db = _spectra(database)
    out = np.empty((len(query), len(database)), dtype=np.float64)
    for start in range(0, len(query), QUERY_CHUNK):
        out[start : start + QUERY_CHUNK] = _shifted(_spectra(query[start : start + QUERY_CHUNK]), db).max(axis=0)
    return out


def best_shift(query: np.ndarray, database: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((Q, D) similarity, (Q, D) the sector shift n that gives it: q's column j matches d's j + n)."""
    scores = shifted_scores(query, database)
    return scores.max(axis=0), scores.argmax(axis=0)
