"""Training objectives as plain functions of embedding batches."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def nt_xent(z1: torch.Tensor, z2: torch.Tensor, temperature: float = 0.07) -> torch.Tensor:
    """NT-Xent / InfoNCE (Chen et al., SimCLR, ICML 2020) over B positive pairs.

    z1, z2: (B, D) L2-normalised embeddings of two views of the same B landmarks. For each of
    the 2B embeddings the positive is its partner; the other 2B - 2 are negatives:
    loss = mean_i -log( exp(s_ip / tau) / sum_{k != i} exp(s_ik / tau) ).
    """
    z = torch.cat([z1, z2], dim=0)  # (2B, D)
    n = z1.shape[0]
    sim = z @ z.T / temperature  # (2B, 2B)
    sim = sim.masked_fill(torch.eye(2 * n, dtype=torch.bool, device=z.device), float("-inf"))
    partner = torch.cat([torch.arange(n, 2 * n), torch.arange(0, n)]).to(z.device)
    return F.cross_entropy(sim, partner)


def classification(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Cross-entropy over track ids (the supervised objective)."""
    return F.cross_entropy(logits, labels)
