"""One checkpoint format for every encoder (`model.pt`), the untrained `random` one included.

    {"format", "method", "config", "seed", "n_classes", "epoch", "history", "track_ids", "best",
     "encoder": state dict, "objective": state dict or None, "optimizer": state dict or None}

`model.pt` is the finished encoder (the chosen epoch, BatchNorm re-estimated); during training
`last.pt` holds the resumable state and `best.pt` the best validated weights.

`identity` (method, config, seed, n_classes) decides whether a checkpoint may be resumed.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from spl.config import TrainConfig
from spl.encoders.model import PoleEncoder
from spl.runs.atomic import atomic_path

FORMAT = 3


def identity(method: str, cfg: TrainConfig, seed: int, n_classes: int) -> dict[str, Any]:
    return {"method": method, "config": dataclasses.asdict(cfg), "seed": seed, "n_classes": n_classes}


def save(
    path: Path,
    ident: dict[str, Any],
    encoder: nn.Module,
    objective: nn.Module | None,
    optimizer: torch.optim.Optimizer | None,
    epoch: int,
    history: list[dict],
    track_ids: np.ndarray,
    best: dict | None = None,
) -> None:
    state = {
        "format": FORMAT,
        **ident,
        "epoch": epoch,
        "history": history,
        "best": best,
        "track_ids": track_ids,
        "encoder": encoder.state_dict(),
        "objective": objective.state_dict() if objective is not None else None,
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
    }
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def load(path: Path, device: torch.device | str = "cpu") -> dict[str, Any]:
    return torch.load(path, map_location=device, weights_only=False)


#: Settings that say how to compute, not what: a checkpoint resumes across them (not `threads`:
#: the thread count changes a CPU-trained encoder's bytes).
HOW_NOT_WHAT = ("device", "eval_batch", "amp")


def resumable(state: dict[str, Any], ident: dict[str, Any]) -> bool:
    """A checkpoint of this format and identity (anything else is trained anew); the device and
    evaluation batch and mixed-precision setting a run used do not count."""

    def what(values: dict[str, Any]) -> dict[str, Any]:
        return {**values, "config": {k: v for k, v in (values.get("config") or {}).items() if k not in HOW_NOT_WHAT}}

    return state.get("format") == FORMAT and all(what(state).get(k) == v for k, v in what(ident).items())


def load_encoder(path: Path, device: torch.device | str = "cpu") -> PoleEncoder:
    """The encoder saved in a model.pt (in eval mode)."""
    state = load(path, device)
    cfg = state["config"]
    encoder = PoleEncoder(cfg["widths"], cfg["embedding_dim"])
    encoder.load_state_dict(state["encoder"])
    return encoder.to(device).eval()
