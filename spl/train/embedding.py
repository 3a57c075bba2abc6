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

    encoder.eval()
    dim = encoder.head.out_features
    with atomic_path(out_path) as tmp:
        out = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float32, shape=(len(images), dim))
        starts = tqdm(range(0, len(images), batch), desc="embed", disable=not progress, unit="batch")
        for start in starts:
            out[start : start + batch] = embed_batch(encoder, images[start : start + batch])
        out.flush()
        del out


@torch.no_grad()
def embed_batch(encoder: PoleEncoder, images: np.ndarray) -> np.ndarray:
    """(n, dim) float32 unit embeddings of a batch of uint8 images (the encoder in eval mode)."""
    device = next(encoder.parameters()).device
    return encoder.eval()(images_to_tensor(images, device)).cpu().numpy()


def raw_embeddings(images: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The `raw` baseline for selected rows: flattened images, L2-normalised (float32)."""
    flat = np.asarray(images[np.sort(rows)], dtype=np.float32).reshape(len(rows), -1)
    flat = flat[np.argsort(np.argsort(rows))]
    norm = np.linalg.norm(flat, axis=1, keepdims=True)
    return flat / np.maximum(norm, 1e-12)
