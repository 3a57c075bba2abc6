"""SL: cross-entropy of a class head over the training tracks (its training accuracy: the head's top-1)."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from spl.config import TrainConfig
from spl.stages.train.losses import classification
from spl.stages.train.objectives.base import Objective, ObjectiveResult


class SupervisedObjective(Objective):
    """SL: cross-entropy over training tracks of a classifier on the unit embedding.

    head "linear": W z + b. On a unit z its logits stay within about +-||w||, so the softmax
    starts flat and trains slowly (NormFace, Wang et al. 2017). "cosine": s cos(w_c, z) with a
    fixed scale s (NormFace; CosFace and ArcFace without their margin). "learnable": the same
    with s learnt, from `scale` (NormFace's learnable scale, as log s).
    """

    method = "sl"
    views = 2

    @classmethod
    def build(cls, cfg: TrainConfig, n_classes: int) -> SupervisedObjective:
        return cls(cfg.embedding_dim, n_classes, cfg.sl_head, cfg.sl_scale)

    def __init__(self, dim: int, n_classes: int, head: str = "linear", scale: float = 1.0):
        super().__init__()
        self.head = head
        self.fc = nn.Linear(dim, n_classes, bias=head == "linear")
        if head == "learnable":
            self.log_scale = nn.Parameter(torch.tensor(math.log(scale)))
        else:
            self.register_buffer("log_scale", torch.tensor(math.log(scale)))

    def logits(self, z: torch.Tensor) -> torch.Tensor:
        if self.head == "linear":
            return self.fc(z)
        return self.log_scale.exp() * (z @ F.normalize(self.fc.weight, dim=1).T)

    def forward(self, z: torch.Tensor, labels: torch.Tensor) -> ObjectiveResult:
        logits = self.logits(z)
        correct = int((logits.argmax(1) == labels).sum())
        return ObjectiveResult(classification(logits, labels), correct, len(z))
