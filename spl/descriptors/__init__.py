"""Descriptors of pole observations: one contract (base.py) for every method the study scores.

- base.py: `Descriptor` (name, reads, from_config, available, describe, similarity), `PointBatch`;
- raw.py, fourier.py, ringkey.py, fpfh.py: the built-in untrained descriptors, each in its own
  module with its source and what differs from it;
- encoder.py: a trained encoder of 05_train as a descriptor (its embeddings);
- registry.py: the descriptors by name: built in, entry points (`spl.descriptors`), import paths
  (`evaluate.extra_descriptors`);
- methods.py: which methods a stage scores, and their descriptors of observation rows;
- points.py: the point descriptors' values, read from the scans once per stage.

docs/descriptors.md shows how to score a descriptor of one's own.
"""

from spl.descriptors.base import Descriptor, PointBatch, cosine

__all__ = ["Descriptor", "PointBatch", "cosine"]
