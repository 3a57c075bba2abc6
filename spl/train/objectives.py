"""The training objectives, all called the same way so the loop never branches on the method.

    result = objective(z, labels)   # z: (2B, D) first views then second views; labels: (2B,)

Each returns the loss and its own notion of a correct prediction for the training-accuracy
column of history.csv (SL: the class head's top-1; CL: the partner is the most similar view
in the batch). An objective with parameters (SL's class head) is trained with the encoder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from spl.config import TrainConfig
from spl.train.losses import classification, nt_xent


@dataclass
class ObjectiveResult:
    loss: torch.Tensor
    correct: int  # predictions counted as right in this batch
    seen: int  # predictions made in this batch


class SupervisedObjective(nn.Module):
    """SL: cross-entropy over training tracks of a classifier on the unit embedding.

    head "linear": W z + b. On a unit z its logits stay within about +-||w||, so the softmax
    starts flat and trains slowly (NormFace, Wang et al. 2017). "cosine": s cos(w_c, z) with a
    fixed scale s (NormFace; CosFace and ArcFace without their margin). "learnable": the same
    with s learnt, from `scale` (NormFace's learnable scale, as log s).
    """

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


class ContrastiveObjective(nn.Module):
    """CL: NT-Xent over the B positive pairs (z[:B], z[B:]); the labels only define the pairs."""

    def __init__(self, temperature: float):
        super().__init__()
        self.temperature = temperature

    def forward(self, z: torch.Tensor, labels: torch.Tensor) -> ObjectiveResult:
        n = len(z) // 2
        loss = nt_xent(z[:n], z[n:], self.temperature)
        sim = z[:n] @ z[n:].T
        correct = int((sim.argmax(1) == torch.arange(n, device=z.device)).sum())
        return ObjectiveResult(loss, correct, n)


def build_objective(method: str, cfg: TrainConfig, n_classes: int) -> nn.Module:
    if method == "sl":
        return SupervisedObjective(cfg.embedding_dim, n_classes, cfg.sl_head, cfg.sl_scale)
    if method == "cl":
        return ContrastiveObjective(cfg.temperature)
    raise ValueError(f"no training objective for method '{method}' (trained methods: sl, cl)")
