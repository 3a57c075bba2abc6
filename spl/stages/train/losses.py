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


def supcon(z: torch.Tensor, labels: torch.Tensor, temperature: float = 0.07) -> torch.Tensor:
    """Supervised contrastive loss (Khosla et al., NeurIPS 2020, eq. 2, L_out) of a batch.

    z: (N, D) L2-normalised embeddings, labels: (N,). Every embedding i is an anchor; its
    positives P(i) are the other embeddings of its label, A(i) every embedding but itself:
    loss = mean_i  -1/|P(i)| sum_{p in P(i)} log( exp(z_i.z_p / tau) / sum_{a in A(i)} exp(z_i.z_a / tau) )
    (anchors without a positive are left out). With two views of distinct labels it is NT-Xent.
    """
    n = len(z)
    own = torch.eye(n, dtype=torch.bool, device=z.device)
    sim = (z @ z.T / temperature).masked_fill(own, float("-inf"))
    log_prob = sim - torch.logsumexp(sim, dim=1, keepdim=True)
    positive = (labels[:, None] == labels[None, :]) & ~own
    count = positive.sum(dim=1)
    per_anchor = -log_prob.masked_fill(~positive, 0.0).sum(dim=1) / count.clamp(min=1)
    return per_anchor[count > 0].mean()


def classification(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Cross-entropy over track ids (the supervised objective)."""
    return F.cross_entropy(logits, labels)
