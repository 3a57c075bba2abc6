"""Which methods a stage scores and every method's descriptors of observation rows, through the
descriptor contract (base.py) alone.

A method is a trained encoder of 05_train (`Encoder`: `sl`, `cl`, `random`, one per training
seed) or a descriptor of the registry (registry.py: `raw`, `evaluate.baselines`, then
`evaluate.extra_descriptors`). `RowDescriptors` makes each method's descriptors of a set of rows
once, from one read of their images (06: a draw's database entries, a job's queries); the point
descriptors' values come from a `PointDescriptors` store (points.py) that the stage keeps.
"""

from __future__ import annotations

import warnings

import numpy as np

from spl.config import Config
from spl.descriptors import registry
from spl.descriptors.base import Descriptor
from spl.descriptors.encoder import Encoder
from spl.runs import catalog
from spl.runs.artifacts import Run


def descriptor_classes(config: Config) -> dict[str, type[Descriptor]]:
    """The registry's descriptors a study asks for, by name: `raw` (where asked), `evaluate.baselines`,
    `evaluate.extra_descriptors`."""
    return {
        "raw": registry.BUILT_IN["raw"],
        **{name: registry.BUILT_IN[name] for name in config.evaluate.baselines},
        **{cls.name: cls for cls in registry.extra(config)},
    }


def available_methods(config: Config, run: Run, images_only: bool = False) -> list[str]:
    """`evaluate.methods` (else `train.methods`) that have embeddings, `raw` where asked, then every
    descriptor of `evaluate.baselines` and `extra_descriptors` the study can score (one that says
    why not, `available`, is left out with a warning; point descriptors also where only images
    exist, `images_only`: the caller counts them)."""
    classes = descriptor_classes(config)
    wanted = config.evaluate.methods or config.train.methods
    methods = [m for m in wanted if m == "raw" or (m not in classes and catalog.has_embeddings(run, m))]
    for name, cls in classes.items():
        if name == "raw" or name in methods:
            continue
        reason = cls.available(config)
        if reason:
            warnings.warn(f"{name} left out: {reason}", stacklevel=2)
        elif not (images_only and cls.reads == "points"):
            methods.append(name)
    return methods


def point_methods(config: Config, methods: list[str]) -> list[str]:
    """Those of `methods` that describe points (read from the scans), in order."""
    classes = descriptor_classes(config)
    return [m for m in methods if m in classes and classes[m].reads == "points"]


def is_trained(config: Config, method: str) -> bool:
    return method not in descriptor_classes(config)


def training_seeds(config: Config, method: str) -> list[tuple[int, int]]:
    """(training seed, folder index k) of a method's encoders; untrained descriptors have one (seed -1)."""
    if not is_trained(config, method):
        return [(-1, 0)]
    return [(config.seed + k, k) for k in range(config.train.seeds)]


def descriptor(run: Run, method: str, k: int = 0) -> Descriptor:
    """The method's descriptor for a run (an encoder: that of training seed folder k)."""
    classes = descriptor_classes(run.config)
    return classes[method].from_config(run.config) if method in classes else Encoder(run, method, k)


class RowDescriptors:
    """Every method's descriptors of a set of observation rows, each made once (on first request) from
    one read of the rows' Pole-Images; `get` returns those of some of the rows, in the order asked.

    A row's descriptor does not depend on the rows described with it (the contract). Rows are kept
    in the order first given: asked for all of them in that order (a job's queries, the database
    every job of a draw shares), `get` returns the descriptors it holds, uncopied (read them only)."""

    def __init__(self, run: Run, rows: np.ndarray, points=None):
        self.run, self.points = run, points
        rows = np.asarray(rows, dtype=np.int64)
        self.rows = rows[np.sort(np.unique(rows, return_index=True)[1])]
        self._order = np.argsort(self.rows)
        self._images: np.ndarray | None = None
        self._made: dict[tuple[str, int], object] = {}
        self._descriptors: dict[tuple[str, int], Descriptor] = {}

    def descriptor(self, method: str, k: int = 0) -> Descriptor:
        if (method, k) not in self._descriptors:
            self._descriptors[method, k] = descriptor(self.run, method, k)
        return self._descriptors[method, k]

    def get(self, method: str, rows: np.ndarray, k: int = 0):
        if (method, k) not in self._made:
            self._made[method, k] = self._make(method, k)
        made, rows = self._made[method, k], np.asarray(rows, dtype=np.int64)
        if np.array_equal(rows, self.rows):
            return made
        return made[self._order[np.searchsorted(self.rows[self._order], rows)]]

    def forget(self, keep: tuple[str, int] | None = None) -> None:
        """Drop the descriptors made so far (except those of `keep`, a (method, k)); the rows'
        images stay."""
        self._made = {key: made for key, made in self._made.items() if key == keep}
        self._descriptors = {key: d for key, d in self._descriptors.items() if key == keep}

    def made_bytes(self, method: str, k: int = 0) -> int:
        """Bytes held by the method's descriptors made so far (0: not made)."""
        made = self._made.get((method, k))
        if made is None:
            return 0
        if hasattr(made, "nbytes"):
            return int(made.nbytes)
        parts = [getattr(made, part, None) for part in ("data", "indices", "indptr", "row", "col")]
        if any(part is not None for part in parts):  # a SciPy sparse matrix
            return sum(int(part.nbytes) for part in parts if part is not None)
        return 2**63 - 1  # a user's descriptor of unknown size: never kept

    def similarity(self, method: str, k: int = 0):
        """How `get`'s descriptors of a method compare: (query, database) -> (Q, D)."""
        return self.descriptor(method, k).similarity

    def _images_of_rows(self) -> np.ndarray:
        if self._images is None:
            ordered = np.asarray(catalog.images(self.run)[self.rows[self._order]])  # one pass over the map
            self._images = np.empty_like(ordered)
            self._images[self._order] = ordered
        return self._images

    def _make(self, method: str, k: int):
        described = self.descriptor(method, k)
        if isinstance(described, Encoder):
            return described.stored(self.rows)
        if described.reads == "points":
            if self.points is None:
                raise ValueError(f"{method} needs the stage's PointDescriptors store (it reads the scans)")
            out = self.points.get(method, self.rows)
        else:
            out = described.describe(self._images_of_rows())
        if isinstance(out, np.ndarray):
            return out.astype(described.dtype, copy=False)
        return out  # a sparse matrix (`raw`), kept as made


def method_embeddings(run: Run, method: str, rows: np.ndarray, k: int = 0, points=None):
    """Descriptors of the given observation rows for one method (training seed folder k; `points`,
    a `PointDescriptors` store, for the point descriptors)."""
    return RowDescriptors(run, rows, points).get(method, rows, k)


def method_similarity(run: Run, method: str, k: int = 0):
    """(query, database) -> (Q, D) similarity of a method's descriptors."""
    return descriptor(run, method, k).similarity
