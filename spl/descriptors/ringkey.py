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

Vectorised: the column-wise cosine sums at every shift are circular cross-correlations over the
sectors, computed with real FFTs for all pairs (one complex matrix product per frequency); the
counts of shared non-empty columns are popcounts of the columns' bit masks, one rotated mask per
shift, so they are exact integers whatever sums the FFT would round.
"""

from __future__ import annotations

import numpy as np

from spl.descriptors.base import Descriptor

RINGS, SECTORS = 20, 60
#: Queries per complex product. BLAS sums a product's last rows in another order than its others
#: (OpenBLAS's edge kernels), so the chunk sets the scores' last bits: 64, as the scores were always made.
QUERY_CHUNK = 64
#: Queries whose (SECTORS, BLOCK, D) scores are made at once from a chunk's product: small enough to
#: stay in the cache through the FFT, the counts and the maximum (1.6 MB for 1,116 entries).
BLOCK = 4
#: 1 / n for n shared columns, 0 for none: the factor each shift's cosine sum is multiplied by.
_RECIPROCAL = np.concatenate([[0.0], 1.0 / np.arange(1, SECTORS + 1)])
_BITS = np.uint64(1) << np.arange(SECTORS, dtype=np.uint64)


def describe(images: np.ndarray, z_max: float = 8.0) -> np.ndarray:
    """(n, RINGS, SECTORS) float32 maximum height (m) per bin of (n, rows, cols) max-height images."""
    images = np.asarray(images)
    n, rows, cols = images.shape
    if rows % RINGS or cols % SECTORS:
        raise ValueError(
            f"ringkey needs image rows divisible by {RINGS} and cols by {SECTORS}, got {rows} x {cols} "
            f"(image.rows, image.cols)"
        )
    # the rings' maximum first, over whole rows of cells (contiguous): 3.6 x faster than both axes at once
    rings = images.reshape(n, RINGS, rows // RINGS, cols).max(axis=2)
    blocks = rings.reshape(n, RINGS, SECTORS, cols // SECTORS).max(axis=3).astype(np.float32)
    # Pixel v holds heights round to (v - 1) steps; v = 1 (ground: [0, half a step)) counts a quarter
    # step, so every bin with a return is non-zero, as in Scan Context (only empty bins are 0).
    steps = np.where(blocks > 1, blocks - 1, np.float32(0.25))
    return np.where(blocks > 0, steps * np.float32(z_max / 254.0), 0).astype(np.float32)


def _spectra(grids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Of (n, RINGS, SECTORS) grids: (F, n, RINGS) spectra over the sectors of the unit columns (an
    empty column stays zero) and (n,) uint64 masks of the non-empty columns (bit j: column j)."""
    grids = np.asarray(grids, dtype=np.float64)
    norm = np.linalg.norm(grids, axis=1, keepdims=True)
    unit = grids / np.where(norm > 0, norm, 1.0)
    spectra = np.ascontiguousarray(np.fft.rfft(unit, axis=-1).transpose(2, 0, 1))
    masks = np.bitwise_or.reduce(np.where(norm[:, 0, :] > 0, _BITS, np.uint64(0)), axis=1)
    return spectra, masks


def rotated_masks(masks: np.ndarray) -> np.ndarray:
    """(SECTORS, n) column masks turned so that bit j of [s, i] is entry i's column j + s (mod SECTORS)."""
    s = np.arange(SECTORS, dtype=np.uint64)[:, None]
    full = np.uint64((1 << SECTORS) - 1)
    # the left shift by SECTORS - s is by 60 at s = 0: in range for uint64, and masked off by `full`
    return ((masks[None, :] >> s) | (masks[None, :] << (np.uint64(SECTORS) - s))) & full


def shared_columns(query_masks: np.ndarray, rotated: np.ndarray) -> np.ndarray:
    """(SECTORS, Q, D) uint8 count of the columns j non-empty in query q and in entry d's column j + s."""
    return np.bitwise_count(query_masks[None, :, None] & rotated[:, None, :])


def _scores(products: np.ndarray, query_masks: np.ndarray, rotated: np.ndarray) -> np.ndarray:
    """(SECTORS, Q, D) mean column cosines from the (F, Q, D) products of the spectra."""
    scores = np.fft.irfft(products, n=SECTORS, axis=0)  # sum_j a[j] b[j + s] = irfft(conj(A) * B)[s]
    scores *= np.take(_RECIPROCAL, shared_columns(query_masks, rotated))
    return scores


def _products(query_spectra: np.ndarray, database_spectra: np.ndarray) -> np.ndarray:
    """(F, Q, D): conj(query) x database spectra summed over the rings, one matrix product per frequency."""
    return np.conj(query_spectra) @ database_spectra.transpose(0, 2, 1)


def shifted_scores(query: np.ndarray, database: np.ndarray) -> np.ndarray:
    """(SECTORS, Q, D) mean column cosine of query q against database entry d rolled by n sectors
    (column j of q against column j + n of d), over the columns non-empty in both (0 where none)."""
    (qf, qm), (df, dm) = _spectra(query), _spectra(database)
    return _scores(_products(qf, df), qm, rotated_masks(dm))


def similarity(query: np.ndarray, database: np.ndarray) -> np.ndarray:
    """(Q, D) Scan Context similarity (1 - distance) at the best shift, in query chunks."""
    df, dm = _spectra(database)
    rotated = rotated_masks(dm)
    out = np.empty((len(query), len(database)), dtype=np.float64)
    for start in range(0, len(query), QUERY_CHUNK):
        qf, qm = _spectra(query[start : start + QUERY_CHUNK])
        products = _products(qf, df)
        for first in range(0, len(qm), BLOCK):
            block = slice(first, first + BLOCK)
            out[start + first : start + first + BLOCK] = _scores(products[:, block], qm[block], rotated).max(axis=0)
    return out


def best_shift(query: np.ndarray, database: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((Q, D) similarity, (Q, D) the sector shift n that gives it: q's column j matches d's j + n)."""
    scores = shifted_scores(query, database)
    return scores.max(axis=0), scores.argmax(axis=0)


class Ringkey(Descriptor):
    name = "ringkey"
    reads = "images"

    def __init__(self, z_max: float = 8.0):
        self.z_max = z_max

    @classmethod
    def from_config(cls, config) -> Ringkey:
        return cls(config.image.z_max)

    @classmethod
    def available(cls, config) -> str | None:
        if config.image.encoding != "max_height":
            return f"it reads heights from max_height images, not image.encoding '{config.image.encoding}'"
        return None

    def describe(self, batch: np.ndarray) -> np.ndarray:
        return describe(batch, self.z_max)

    def similarity(self, query: np.ndarray, database: np.ndarray) -> np.ndarray:
        return similarity(query, database)
