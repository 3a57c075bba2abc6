"""An encoder's embeddings: of every observation (streamed to disk), of a batch, on the device chosen."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from spl.encoders.model import PoleEncoder, images_to_tensor
from spl.runs.atomic import NpyRowWriter, atomic_path


def pick_device(name: str = "auto") -> torch.device:
    """CUDA when available (or asked for), else the CPU."""
    if name == "cuda" or (name == "auto" and torch.cuda.is_available()):
        return torch.device("cuda")
    return torch.device("cpu")


#: The fewest images an inference pass takes: on the CPU a pass of one to three images gives other
#: last bits than the same images among more (oneDNN's kernels), so a shorter last pass joins the
#: one before it, and a batch of fewer images is padded with empty ones (`embed_batch`).
MIN_PASS = 8


def passes(n: int, batch: int) -> list[slice]:
    """The inference passes over n images, `batch` (at least MIN_PASS) at a time, none shorter than
    MIN_PASS (unless n is)."""
    starts = list(range(0, n, max(batch, MIN_PASS)))
    if len(starts) > 1 and n - starts[-1] < MIN_PASS:
        starts.pop()
    return [slice(a, b) for a, b in zip(starts, starts[1:] + [n])]


@torch.no_grad()
def embed(encoder: PoleEncoder, images: np.ndarray, out_path: Path, batch: int = 64, progress: bool = False) -> None:
    """Embeddings of every image, streamed in order into `out_path` (float32, N x dim)."""
    from tqdm.auto import tqdm

    encoder.eval()
    dim = encoder.head.out_features
    with atomic_path(out_path) as tmp, NpyRowWriter(tmp, (len(images), dim), np.float32) as out:
        for part in tqdm(passes(len(images), batch), desc="embed", disable=not progress, unit="batch"):
            block = embed_batch(encoder, images[part])
            out.write(np.arange(part.start, part.start + len(block)), block)


@torch.no_grad()
def embed_batch(encoder: PoleEncoder, images: np.ndarray) -> np.ndarray:
    """(n, dim) float32 unit embeddings of a batch of uint8 images (the encoder in eval mode).

    Fewer than MIN_PASS images are embedded among empty ones up to MIN_PASS, so an image's bytes
    never depend on how few others it came with (a descriptor's contract)."""
    device = next(encoder.parameters()).device
    images, n = np.asarray(images), len(images)
    if 0 < n < MIN_PASS:
        images = np.concatenate([images, np.zeros((MIN_PASS - n, *images.shape[1:]), images.dtype)])
    return encoder.eval()(images_to_tensor(images, device)).cpu().numpy()[:n]
