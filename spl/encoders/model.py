"""A lightweight ResNet encoder for 80 x 360 Pole-Images (He et al., CVPR 2016, BasicBlocks).

The image is periodic in theta (columns), so every convolution pads circularly along the
columns and with zeros along the radius. The image is first max-pooled 2 x 2 (a sparse
return survives a max-pool, unlike an average), then a stride-2 stem and a max-pool bring it
to 10 x 45 before the first stage: ~9 M multiply-adds per image with the default widths
(ResNet-18 at full resolution: ~2 G), which is what a 2-core CPU can train in minutes.

Activations and weights are channels-last (NHWC) throughout: a training step runs ~1.3x
faster than in NCHW, where oneDNN converted every convolution's input and output (and their
gradients) to its NHWC kernels and back, and the stem's weight gradient (one input channel) ran
a kernel ~13x slower. The circular pad keeps that layout (`ring_pad`; `F.pad(mode="circular")` returns NCHW).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.autograd.function import once_differentiable


class RingConv(nn.Conv2d):
    """Conv2d with circular padding along the width (theta) and zero padding along the height (r)."""

    def __init__(self, cin: int, cout: int, kernel: int = 3, stride: int = 1):
        # The convolution zero-pads the rows itself; only the columns are padded by hand.
        super().__init__(cin, cout, kernel, stride=stride, padding=(kernel // 2, 0), bias=False)
        self.pad = kernel // 2

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(ring_pad(x, self.pad))


def ring_pad(x: torch.Tensor, pad: int) -> torch.Tensor:
    """`F.pad(x, (pad, pad, 0, 0), mode="circular")`, value for value, in x's memory layout."""
    if pad == 0:  # cat with empty tensors may pick another layout
        return x
    return torch.cat([x[..., x.shape[-1] - pad :], x, x[..., :pad]], dim=-1)


class BasicBlock(nn.Module):
    """Two 3x3 ring convolutions with a residual connection."""

    def __init__(self, cin: int, cout: int, stride: int = 1):
        super().__init__()
        self.conv1, self.bn1 = RingConv(cin, cout, 3, stride), nn.BatchNorm2d(cout)
        self.conv2, self.bn2 = RingConv(cout, cout, 3, 1), nn.BatchNorm2d(cout)
        self.shortcut = nn.Identity()
        if stride != 1 or cin != cout:
            self.shortcut = nn.Sequential(nn.Conv2d(cin, cout, 1, stride=stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = F.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return F.relu(out + self.shortcut(x))


class PoleEncoder(nn.Module):
    """Pole-Image (B, 1, 80, 360) -> L2-normalised embedding (B, dim)."""

    def __init__(self, widths: list[int] = (16, 32, 64, 128), dim: int = 128):
        super().__init__()
        w = list(widths)
        self.stem = nn.Sequential(RingConv(1, w[0], 3, stride=2), nn.BatchNorm2d(w[0]), nn.ReLU(inplace=True))
        self.stages = nn.Sequential(
            BasicBlock(w[0], w[0]),  # (B, w0, 10, 45) after the pools below
            BasicBlock(w[0], w[1], stride=2),  # (B, w1, 5, 23)
            BasicBlock(w[1], w[2], stride=2),  # (B, w2, 3, 12)
            BasicBlock(w[2], w[3], stride=2),  # (B, w3, 2, 6)
        )
        self.head = nn.Linear(w[3], dim)
        self.to(memory_format=torch.channels_last)  # loaded weights are copied into this layout

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = max_pool_2x2(x.contiguous(memory_format=torch.channels_last))  # (B, 1, 40, 180)
        x = self.stem(x)  # (B, w0, 20, 90)
        x = ring_max_pool_3x3(x)  # (B, w0, 10, 45)
        x = self.stages(x)
        x = x.mean(dim=(2, 3))  # global average pool: (B, w3)
        return F.normalize(self.head(x), dim=1)


def max_pool_2x2(x: torch.Tensor) -> torch.Tensor:
    """`F.max_pool2d(x, 2)`, value for value, as elementwise maxima of strided views: ~3x faster on
    one channel, where PyTorch's pooling kernel runs one window at a time. The rows' maxima come
    first, of whole rows (contiguous), then the columns' of half as many. Only without a gradient
    to the input (the images never need one); with one, max_pool2d's own routing of ties is kept."""
    if x.requires_grad:
        return F.max_pool2d(x, 2)
    h, w = x.shape[-2] // 2 * 2, x.shape[-1] // 2 * 2
    rows = torch.maximum(x[..., 0:h:2, :w], x[..., 1:h:2, :w])
    return torch.maximum(rows[..., 0::2], rows[..., 1::2])


def ring_max_pool_3x3(x: torch.Tensor) -> torch.Tensor:
    """3 x 3 max-pool, stride 2, circular along the columns and padded along the rows.

    Without a gradient (validation, embeddings), elementwise maxima of strided views (`_ring_pool_views`,
    ~4x faster); with one, `RingMaxPool`: PyTorch's pooling kernel and its backward in channels-last
    layout, where the kernel is vectorised over the channels (~7x faster at 16 channels than in
    NCHW). Both give max_pool2d's values, and the kernel chooses the same element of every window
    in either layout (the first in window order), so the gradient is the same too. One difference:
    where +0 and -0 tie as a window's maximum, the views may keep the other zero (equal under ==).
    The stem's BatchNorm makes a -0 only where a channel's mean is exactly zero; either pool gives
    the same bytes for the paper run's 97,195 embeddings (NCHW: every encoder; channels-last: SL,
    CL and random of d4fc63e's paper run)."""
    if torch.is_grad_enabled() and x.requires_grad:
        return RingMaxPool.apply(x)
    return _ring_pool_views(x)


class RingMaxPool(torch.autograd.Function):
    """The circular pad, the layout change and the pool in one step, forward and backward.

    Padding, then converting to channels-last, then pooling (as autograd composes them) copies the
    activations twice forward and three times backward, with a zeroed gradient each way; here the
    padded channels-last tensor is written once, and the gradient of its wrapped columns is added to
    the columns they copy. The kernels are PyTorch's own, so every value and gradient is the same
    (two-term sums at the wrapped columns, as the pad's backward makes them; tested against it)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        w = x.shape[-1]
        padded = torch.empty((*x.shape[:-1], w + 2), dtype=x.dtype, device=x.device, memory_format=torch.channels_last)
        padded[..., 1 : w + 1] = x
        padded[..., 0] = x[..., w - 1]
        padded[..., w + 1] = x[..., 0]
        out, index = torch.ops.aten.max_pool2d_with_indices(padded, [3, 3], [2, 2], [1, 0])
        ctx.save_for_backward(padded, index)
        return out.contiguous(memory_format=torch.channels_last)

    @staticmethod
    @once_differentiable  # a second derivative through it is refused, not silently zero
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        padded, index = ctx.saved_tensors
        w = padded.shape[-1] - 2
        padded_grad = torch.ops.aten.max_pool2d_with_indices_backward(
            grad, padded, [3, 3], [2, 2], [1, 0], [1, 1], False, index
        )
        x_grad = padded_grad[..., 1 : w + 1].contiguous(memory_format=torch.channels_last)
        x_grad[..., w - 1] += padded_grad[..., 0]
        x_grad[..., 0] += padded_grad[..., w + 1]
        return x_grad


def _ring_pool_views(x: torch.Tensor) -> torch.Tensor:
    """`ring_max_pool_3x3`'s values from strided views: output (r, c) is the maximum of rows
    2r-1..2r+1 (those that exist) and columns 2c-1..2c+1 (mod the width). Rows first (whole rows,
    contiguous), then the columns of half as many."""
    h, w = x.shape[-2:]
    out_h, out_w = (h + 1) // 2, (w + 1) // 2
    centre, odd = x[..., 0::2, :], x[..., 1::2, :]  # rows 2r and 2r+1
    edge = torch.full_like(centre[..., :1, :], -torch.inf)  # the pad's rows
    below = torch.cat([odd, edge], -2) if h % 2 else odd
    above = torch.cat([edge, odd[..., : out_h - 1, :]], -2)
    rows = torch.maximum(torch.maximum(above, centre), below)
    centre, odd = rows[..., 0::2], rows[..., 1::2]  # columns 2c and 2c+1
    right = torch.cat([odd, rows[..., :1]], -1) if w % 2 else odd
    left = torch.cat([rows[..., -1:], odd[..., : out_w - 1]], -1)
    return torch.maximum(torch.maximum(left, centre), right)


def uint8_tensor(images) -> torch.Tensor:
    """uint8 (B, rows, cols) array -> uint8 (B, 1, rows, cols) tensor (a copy of a read-only memmap slice)."""
    array = np.asarray(images)
    if not array.flags.writeable:  # a slice of the read-only memmap: torch wants its own copy
        array = array.copy()
    return torch.from_numpy(array).unsqueeze(1)


def images_to_tensor(images, device: torch.device | str = "cpu") -> torch.Tensor:
    """uint8 (B, rows, cols) array or (B, 1, rows, cols) tensor -> float (B, 1, rows, cols) in [0, 1]."""
    t = images if isinstance(images, torch.Tensor) else uint8_tensor(images)
    if torch.device(device).type == "cuda":  # uint8 over the bus (a quarter of float32), from pinned memory
        t = t.pin_memory().to(device, non_blocking=True)
    return t.to(device=device, dtype=torch.float32).div_(255.0)
