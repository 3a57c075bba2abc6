"""Which methods an evaluation scores, their descriptors of given observation rows, and how
two descriptors compare.

Learned encoders (05_train) and `raw` give unit embeddings compared by cosine; the hand-made
baselines (`evaluate.baselines`, spl/baselines/) give their own descriptors and similarity;
`fpfh` is made from the observation's points, read from its scan by a `PointDescriptors`
store (spl/evaluate/points.py) that the caller keeps for the stage.
"""

from __future__ import annotations

import warnings

import numpy as np

from spl import catalog
from spl.artifacts import Run
from spl.baselines import HANDMADE, IMAGE_BASED, POINT_BASED
from spl.config import Config
from spl.train.embedding import raw_embeddings

#: Descriptors that need no training: one "training seed" (-1) each.
UNTRAINED = ("raw", *HANDMADE)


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
