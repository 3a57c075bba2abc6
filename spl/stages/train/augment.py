"""Sparsity augmentation of Pole-Image batches: a yaw error and lost returns."""

from __future__ import annotations

import torch


def augment(x: torch.Tensor, shift_deg: int, dropout: float, generator: torch.Generator) -> torch.Tensor:
    """Random column roll (yaw error) per image and random emptying of occupied pixels.

    `x`: (B, 1, rows, cols) of any dtype (the loop augments the uint8 images, a quarter of the
    bytes of float32; rolling and emptying are exact in both, so either gives the same values)."""
    if shift_deg:
        shifts = torch.randint(-shift_deg, shift_deg + 1, (x.shape[0],), generator=generator)
        cols = x.shape[-1]
        idx = (torch.arange(cols)[None, :] - shifts[:, None]) % cols  # (B, W)
        x = torch.gather(x, 3, idx[:, None, None, :].expand_as(x))
    if dropout:
        keep = torch.rand(x.shape, generator=generator) >= dropout
        x = x * keep
    return x
