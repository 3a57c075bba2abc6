"""What every training objective is: called the same way, so the loop never branches on the method.

    result = objective(z, labels)   # z: (M B, D), views 1..M of B tracks in turn; labels: (M B,)

M is the objective's `views`: the sampler draws that many observations per track. `forward`
returns the loss and the objective's own notion of a correct prediction for the training-accuracy
column of history.csv. An objective with parameters (SL's class head) is trained with the encoder.
A new objective is one module in this package with one `Objective` subclass naming its `method`
and building itself from the configuration (`build`), its entry in `OBJECTIVES`
(spl/stages/train/objectives/__init__.py) and its method name in `spl.config.METHODS`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn

from spl.config import TrainConfig


@dataclass
class ObjectiveResult:
    loss: torch.Tensor
    correct: int  # predictions counted as right in this batch
    seen: int  # predictions made in this batch


class Objective(nn.Module):
    """A training objective: `method` (the name in `train.methods`), `views` per track, `forward`."""

    method: ClassVar[str] = ""
    views: int = 2

    @classmethod
    def build(cls, cfg: TrainConfig, n_classes: int) -> Objective:
        raise NotImplementedError

    def forward(self, z: torch.Tensor, labels: torch.Tensor) -> ObjectiveResult:
        raise NotImplementedError
