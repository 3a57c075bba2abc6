"""Which methods an evaluation scores, their descriptors of given observation rows, and how
two descriptors compare.

Learned encoders (05_train) and `raw` give unit embeddings compared by cosine; the hand-made
baselines (`evaluate.baselines`, spl/baselines/) give their own descriptors and similarity;
`fpfh` is made from the observation's points, read from its scan by a `PointDescriptors`
store (spl/evaluate/points.py) that the caller keeps for the stage. `RowDescriptors` makes every
method's descriptors of a set of rows once, from one read of their images (06: a draw's database
entries, a job's queries), `raw` as a sparse matrix (`raw_sparse`, compared by `sparse_cosine`).
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse

from spl import catalog
from spl.artifacts import Run
from spl.baselines import HANDMADE, IMAGE_BASED, POINT_BASED
from spl.config import Config
from spl.train.embedding import raw_embeddings

#: Descriptors that need no training: one "training seed" (-1) each.
UNTRAINED = ("raw", *HANDMADE)
RAW_BATCH = 256  # images made dense at once by `raw_sparse`: (256, 28,800) float32 is 29 MB


def available_methods(config: Config, run: Run, images_only: bool = False) -> list[str]:
    """`evaluate.methods` (else `train.methods`) that have embeddings, `raw` where asked, then
    `evaluate.baselines` (`ringkey` only on max-height images: it reads heights from them; the
    point-based ones not where only images exist, `images_only`)."""
    wanted = config.evaluate.methods or config.train.methods
    methods = [m for m in wanted if m == "raw" or (m not in HANDMADE and catalog.has_embeddings(run, m))]
    for name in config.evaluate.baselines:
        if name == "ringkey" and config.image.encoding != "max_height":
            warnings.warn(
                f"ringkey left out: it reads heights from max_height images, not image.encoding "
                f"'{config.image.encoding}'",
                stacklevel=2,
            )
            continue
        if images_only and name in POINT_BASED:
            continue  # the caller counts it (07's sweep keeps images, not points)
        if name not in methods:
            methods.append(name)
    return methods


def training_seeds(config: Config, method: str) -> list[tuple[int, int]]:
    """(training seed, folder index k) of a method's encoders; untrained descriptors have none (seed -1)."""
    if method in UNTRAINED:
        return [(-1, 0)]
    return [(config.seed + k, k) for k in range(config.train.seeds)]


def describe_images(config: Config, method: str, images: np.ndarray) -> np.ndarray:
    """An untrained method's descriptors of a batch of Pole-Images (not the point-based ones)."""
    if method in POINT_BASED:
        raise ValueError(f"{method} describes an observation's points, not its Pole-Image")
    if method == "raw":
        return raw_embeddings(images, np.arange(len(images)))
    if method == "ringkey":
        return IMAGE_BASED[method].describe(images, config.image.z_max)
    return IMAGE_BASED[method].describe(images)


def method_embeddings(run: Run, method: str, rows: np.ndarray, k: int = 0, points=None) -> np.ndarray:
    """Descriptors of the given observation rows for one method (training seed folder k; `points`,
    a `PointDescriptors` store, for the point-based baselines)."""
    if method == "raw":
        return raw_embeddings(catalog.images(run), rows)
    if method in POINT_BASED:
        if points is None:
            raise ValueError(f"{method} needs the stage's PointDescriptors store (it reads the scans)")
        return points.get(rows)
    if method in IMAGE_BASED:
        order = np.argsort(rows)
        out = describe_images(run.config, method, np.asarray(catalog.images(run)[rows[order]]))
        return out[np.argsort(order)]
    embeddings = catalog.embeddings(run, method, k)
    order = np.argsort(rows)
    out = np.empty((len(rows), embeddings.shape[1]), dtype=np.float32)
    out[order] = embeddings[rows[order]]
    return out


def method_similarity(method: str):
    """(query, database) -> (Q, D) similarity of a method's descriptors; None = cosine of unit embeddings."""
    return HANDMADE[method].similarity if method in HANDMADE else None


def raw_sparse(images: np.ndarray) -> scipy.sparse.csr_matrix:
    """`raw`'s unit vectors of (n, rows, cols) images (`raw_embeddings`' float32 values, bit for bit)
    as a sparse float64 matrix: a Pole-Image has a return in ~1 % of its cells."""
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
    """(Q, D) cosines of `raw_sparse` vectors: the dense float64 product's, summed over the shared cells
    only (another order of summation: ~1e-16, far below `protocol.SIMILARITY_DECIMALS`)."""
    return (query @ database.T).toarray()


class RowDescriptors:
    """Every method's descriptors of a set of observation rows, each made once (on first request) from
    one read of the rows' Pole-Images; `get` returns those of some of the rows, in the order asked.

    A row's descriptor does not depend on the rows described with it, so the values are those of
    `method_embeddings` (`raw`'s as `raw_sparse`, compared by `similarity("raw")`). Rows are kept in
    the order first given: asked for all of them in that order (a job's queries, the database every
    job of a draw shares), `get` returns the descriptors it holds, uncopied (read them only)."""

    #: Kept in the dtype the method's similarity computes in: converted once, not once per comparison.
    DTYPES = {"fourier": np.float64}

    def __init__(self, run: Run, rows: np.ndarray, points=None):
        self.run, self.points = run, points
        rows = np.asarray(rows, dtype=np.int64)
        self.rows = rows[np.sort(np.unique(rows, return_index=True)[1])]
        self._order = np.argsort(self.rows)
        self._images: np.ndarray | None = None
        self._made: dict[tuple[str, int], object] = {}

    def get(self, method: str, rows: np.ndarray, k: int = 0):
        if (method, k) not in self._made:
            self._made[method, k] = self._make(method, k)
        made, rows = self._made[method, k], np.asarray(rows, dtype=np.int64)
        if np.array_equal(rows, self.rows):
            return made
        return made[self._order[np.searchsorted(self.rows[self._order], rows)]]

    @staticmethod
    def similarity(method: str):
        """How `get`'s descriptors compare (`method_similarity`, but `raw`'s sparse cosine)."""
        return sparse_cosine if method == "raw" else method_similarity(method)

    def _images_of_rows(self) -> np.ndarray:
        if self._images is None:
            ordered = np.asarray(catalog.images(self.run)[self.rows[self._order]])  # one pass over the map
            self._images = np.empty_like(ordered)
            self._images[self._order] = ordered
        return self._images

    def _make(self, method: str, k: int):
        if method == "raw":
            return raw_sparse(self._images_of_rows())
        if method in POINT_BASED:
            if self.points is None:
                raise ValueError(f"{method} needs the stage's PointDescriptors store (it reads the scans)")
            return self.points.get(self.rows)
        if method in IMAGE_BASED:
            described = describe_images(self.run.config, method, self._images_of_rows())
            return described.astype(self.DTYPES.get(method, described.dtype), copy=False)
        return np.asarray(catalog.embeddings(self.run, method, k)[self.rows])
