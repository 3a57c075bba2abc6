"""An encoder's embeddings: of every observation (streamed to disk), of a batch, on the device chosen."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from spl.artifacts import NpyRowWriter, atomic_path
from spl.encoders.model import PoleEncoder, images_to_tensor


def pick_device(name: str = "auto") -> torch.device:
    """CUDA when available (or asked for), else the CPU."""
    if name == "cuda" or (name == "auto" and torch.cuda.is_available()):
        return torch.device("cuda")
    return torch.device("cpu")


@torch.no_grad()
def embed(encoder: PoleEncoder, images: np.ndarray, out_path: Path, batch: int = 256, progress: bool = False) -> None:
    """Embeddings of every image, streamed in order into `out_path` (float32, N x dim)."""
    from tqdm.auto import tqdm

    encoder.eval()
    dim = encoder.head.out_features
    with atomic_path(out_path) as tmp, NpyRowWriter(tmp, (len(images), dim), np.float32) as out:
        starts = tqdm(range(0, len(images), batch), desc="embed", disable=not progress, unit="batch")
        for start in starts:
            block = embed_batch(encoder, images[start : start + batch])
            out.write(np.arange(start, start + len(block)), block)


@torch.no_grad()
def embed_batch(encoder: PoleEncoder, images: np.ndarray) -> np.ndarray:
    """(n, dim) float32 unit embeddings of a batch of uint8 images (the encoder in eval mode)."""
    device = next(encoder.parameters()).device
    return encoder.eval()(images_to_tensor(images, device)).cpu().numpy()
