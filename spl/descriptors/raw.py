"""`raw`: the flattened Pole-Image, unit-normalised, compared by cosine: the floor every other
descriptor should clear.

A Pole-Image has a return in ~1 % of its cells, so `describe` gives a sparse matrix (CSR, float64)
holding `raw_embeddings`' float32 values bit for bit; `similarity` sums products over the cells two
images share (another order of summation than the dense product's: ~1e-16, far below
`protocol.SIMILARITY_DECIMALS`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse

from spl.descriptors.base import Descriptor

RAW_BATCH = 256  # images made dense at once by `raw_sparse`: (256, 28,800) float32 is 29 MB


def raw_embeddings(images: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Dense `raw` descriptors of selected rows: flattened images, L2-normalised (float32)."""
    flat = np.asarray(images[np.sort(rows)], dtype=np.float32).reshape(len(rows), -1)
    flat = flat[np.argsort(np.argsort(rows))]
    norm = np.linalg.norm(flat, axis=1, keepdims=True)
    return flat / np.maximum(norm, 1e-12)


def raw_sparse(images: np.ndarray) -> scipy.sparse.csr_matrix:
    """`raw`'s unit vectors of (n, rows, cols) images (`raw_embeddings`' float32 values, bit for bit)
    as a sparse float64 matrix."""
    images = np.asarray(images)
    flat = images.reshape(len(images), int(np.prod(images.shape[1:])))
    data, indices, counts = [], [], [np.zeros(1, np.int64)]
    for start in range(0, len(flat), RAW_BATCH):
        block = flat[start : start + RAW_BATCH]
        dense = block.astype(np.float32)
        # raw_embeddings' norm: over the dense row, as its pairwise sum groups the cells by position
        norm = np.maximum(np.linalg.norm(dense, axis=1), 1e-12)
        cells = np.flatnonzero(block != 0)  # row-major, as CSR holds them (a bool mask: 5 x faster than uint8)
        row, col = np.divmod(cells, flat.shape[1])
        data.append((dense.ravel()[cells] / norm[row]).astype(np.float64))
        indices.append(col)
        counts.append(np.count_nonzero(block, axis=1))
    indptr = np.cumsum(np.concatenate(counts))
    arrays = (np.concatenate(data or [np.zeros(0)]), np.concatenate(indices or [np.zeros(0, np.int64)]), indptr)
    return scipy.sparse.csr_matrix(arrays, shape=flat.shape)


def sparse_cosine(query: scipy.sparse.csr_matrix, database: scipy.sparse.csr_matrix) -> np.ndarray:
    """(Q, D) cosines of `raw_sparse` vectors."""
    return (query @ database.T).toarray()


class Raw(Descriptor):
    name = "raw"
    reads = "images"
    dtype = np.float64

    def describe(self, batch: np.ndarray) -> scipy.sparse.csr_matrix:
        return raw_sparse(batch)

    def similarity(self, query, database) -> np.ndarray:
        return sparse_cosine(query, database)
