"""SupCon: every other view of a track in the batch is a positive (its training accuracy: the most
similar other view is of the same track)."""

from __future__ import annotations

import torch

from spl.config import TrainConfig
from spl.stages.train.losses import supcon
from spl.stages.train.objectives.base import Objective, ObjectiveResult


class SupervisedContrastiveObjective(Objective):
    """SupCon: every other view of a track in the batch is a positive (M views of B tracks, the
    same temperature as CL). At M = 2 it is CL's NT-Xent; M > 2 is what it adds."""

    method = "supcon"

    @classmethod
    def build(cls, cfg: TrainConfig, n_classes: int) -> SupervisedContrastiveObjective:
        return cls(cfg.temperature, cfg.supcon_views)

    def __init__(self, temperature: float, views: int):
        super().__init__()
        self.temperature, self.views = temperature, views

    def forward(self, z: torch.Tensor, labels: torch.Tensor) -> ObjectiveResult:
        loss = supcon(z, labels, self.temperature)
        sim = (z @ z.T).fill_diagonal_(float("-inf"))
        correct = int((labels[sim.argmax(1)] == labels).sum())
        return ObjectiveResult(loss, correct, len(z))
