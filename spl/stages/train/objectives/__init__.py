"""The training objectives, one module each, all called the same way (base.py): SL (supervised.py),
CL (contrastive.py), SupCon (supcon.py). `OBJECTIVES` maps a method name to its objective."""

from __future__ import annotations

from spl.config import TrainConfig
from spl.stages.train.objectives.base import Objective, ObjectiveResult
from spl.stages.train.objectives.contrastive import ContrastiveObjective
from spl.stages.train.objectives.supcon import SupervisedContrastiveObjective
from spl.stages.train.objectives.supervised import SupervisedObjective

#: Method name -> its objective, in the order the methods train.
OBJECTIVES: dict[str, type[Objective]] = {
    cls.method: cls for cls in (SupervisedObjective, ContrastiveObjective, SupervisedContrastiveObjective)
}
#: The methods with a training objective (the others are untrained floors).
TRAINED = tuple(OBJECTIVES)


def build_objective(method: str, cfg: TrainConfig, n_classes: int) -> Objective:
    if method not in OBJECTIVES:
        raise ValueError(f"no training objective for method '{method}' (trained methods: {', '.join(TRAINED)})")
    return OBJECTIVES[method].build(cfg, n_classes)


__all__ = [
    "OBJECTIVES",
    "TRAINED",
    "ContrastiveObjective",
    "Objective",
    "ObjectiveResult",
    "SupervisedContrastiveObjective",
    "SupervisedObjective",
    "build_objective",
]
