"""Embeddings of every observation (streamed to disk) and the `raw` baseline computed on demand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from spl.artifacts import atomic_path
from spl.train.model import PoleEncoder, images_to_tensor


@torch.no_grad()
def embed(encoder: PoleEncoder, images: np.ndarray, out_path: Path, batch: int = 256, progress: bool = False) -> None:
    """Embeddings of every image, streamed in order into `out_path` (float32, N x dim)."""
    from tqdm.auto import tqdm

    device = next(encoder.parameters()).device
    encoder.eval()
    dim = encoder.head.out_features
    with atomic_path(out_path) as tmp:
        out = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float32, shape=(len(images), dim))
        for start in tqdm(range(0, len(images), batch), desc="embed", disable=not progress, unit="batch"):
            out[start : start + batch] = encoder(images_to_tensor(images[start : start + batch], device)).cpu().numpy()
        out.flush()
        del out


def raw_embeddings(images: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The `raw` baseline for selected rows: flattened images, L2-normalised (float32)."""
    flat = np.asarray(images[np.sort(rows)], dtype=np.float32).reshape(len(rows), -1)
    flat = flat[np.argsort(np.argsort(rows))]
    norm = np.linalg.norm(flat, axis=1, keepdims=True)
    return flat / np.maximum(norm, 1e-12)
