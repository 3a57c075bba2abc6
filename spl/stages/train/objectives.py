"""The training objectives, all called the same way so the loop never branches on the method.

    result = objective(z, labels)   # z: (M B, D), views 1..M of B tracks in turn; labels: (M B,)

M is the objective's `views` (2 for SL and CL; `train.supcon_views` for SupCon): the sampler
draws that many observations per track. Each returns the loss and its own notion of a correct
prediction for the training-accuracy column of history.csv (SL: the class head's top-1; CL: the
partner is the most similar view in the batch; SupCon: the most similar other view is of the same
track). An objective with parameters (SL's class head) is trained with the encoder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from spl.config import TrainConfig
from spl.stages.train.losses import classification, nt_xent, supcon

#: The methods with a training objective (the others are untrained floors).
TRAINED = ("sl", "cl", "supcon")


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

    views = 2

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

    views = 2

    def __init__(self, temperature: float):
        super().__init__()
        self.temperature = temperature

    def forward(self, z: torch.Tensor, labels: torch.Tensor) -> ObjectiveResult:
        n = len(z) // 2
        loss = nt_xent(z[:n], z[n:], self.temperature)
        sim = z[:n] @ z[n:].T
        correct = int((sim.argmax(1) == torch.arange(n, device=z.device)).sum())
        return ObjectiveResult(loss, correct, n)


class SupervisedContrastiveObjective(nn.Module):
    """SupCon: every other view of a track in the batch is a positive (M views of B tracks, the
    same temperature as CL). At M = 2 it is CL's NT-Xent; M > 2 is what it adds."""

    def __init__(self, temperature: float, views: int):
        super().__init__()
        self.temperature, self.views = temperature, views

    def forward(self, z: torch.Tensor, labels: torch.Tensor) -> ObjectiveResult:
        loss = supcon(z, labels, self.temperature)
        sim = (z @ z.T).fill_diagonal_(float("-inf"))
        correct = int((labels[sim.argmax(1)] == labels).sum())
        return ObjectiveResult(loss, correct, len(z))


def build_objective(method: str, cfg: TrainConfig, n_classes: int) -> nn.Module:
    if method == "sl":
        return SupervisedObjective(cfg.embedding_dim, n_classes, cfg.sl_head, cfg.sl_scale)
    if method == "cl":
        return ContrastiveObjective(cfg.temperature)
    if method == "supcon":
        return SupervisedContrastiveObjective(cfg.temperature, cfg.supcon_views)
    raise ValueError(f"no training objective for method '{method}' (trained methods: {', '.join(TRAINED)})")
