"""CL: NT-Xent over positive pairs (its training accuracy: the partner is the most similar view in the batch)."""

from __future__ import annotations

import torch

from spl.config import TrainConfig
from spl.stages.train.losses import nt_xent
from spl.stages.train.objectives.base import Objective, ObjectiveResult


class ContrastiveObjective(Objective):
    """CL: NT-Xent over the B positive pairs (z[:B], z[B:]); the labels only define the pairs."""

    method = "cl"
    views = 2

    @classmethod
    def build(cls, cfg: TrainConfig, n_classes: int) -> ContrastiveObjective:
        return cls(cfg.temperature)

    def __init__(self, temperature: float):
        super().__init__()
        self.temperature = temperature

    def forward(self, z: torch.Tensor, labels: torch.Tensor) -> ObjectiveResult:
        n = len(z) // 2
        loss = nt_xent(z[:n], z[n:], self.temperature)
        sim = z[:n] @ z[n:].T
        correct = int((sim.argmax(1) == torch.arange(n, device=z.device)).sum())
        return ObjectiveResult(loss, correct, n)
