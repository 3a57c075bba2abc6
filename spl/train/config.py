"""05_train parameters (one section of the study's typed configuration: `train.*`).

The defaults are the paper's settings (Adam, lr 1e-3, 30 epochs, NT-Xent with tau = 0.07,
128-D embeddings); widths and the stem are ours, sized for a CPU (see spl/train/model.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from spl.errors import ConfigError

METHODS = ("sl", "cl", "random", "raw")


@dataclass
class TrainConfig:
    """Encoders: supervised (cross-entropy over track ids) vs contrastive (NT-Xent)."""

    methods: list[str] = field(default_factory=lambda: ["sl", "cl", "random", "raw"])
    epochs: int = 30  # an epoch visits every training track once
    batch_tracks: int = 32  # B tracks x 2 observations per batch (2B images)
    lr: float = 1e-3  # Adam
    weight_decay: float = 0.0
    temperature: float = 0.07  # NT-Xent / InfoNCE
    embedding_dim: int = 128
    widths: list[int] = field(default_factory=lambda: [16, 32, 64, 128])  # channels of the 4 stages
    min_track_observations: int = 2  # a training track needs this many observations (different scans)
    augment_shift_deg: int = 3  # random column roll of up to this many degrees (pose yaw noise)
    augment_dropout: float = 0.1  # share of occupied pixels randomly emptied (sparser views)
    device: str = "auto"  # auto (CUDA when available), cpu or cuda
    threads: int = 0  # torch CPU threads; 0 = one per core
    eval_batch: int = 256

    def validate(self) -> None:
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown or not self.methods:
            raise ConfigError(f"train.methods must be a non-empty subset of {', '.join(METHODS)}, got {self.methods}")
        for name in ("epochs", "batch_tracks", "embedding_dim", "eval_batch"):
            if getattr(self, name) < 1:
                raise ConfigError(f"train.{name} must be >= 1, got {getattr(self, name)}")
        if self.batch_tracks < 2:
            raise ConfigError(f"train.batch_tracks must be >= 2 (contrastive negatives), got {self.batch_tracks}")
        if self.lr <= 0 or self.temperature <= 0 or self.weight_decay < 0:
            raise ConfigError("train.lr and train.temperature must be > 0, train.weight_decay >= 0")
        if len(self.widths) != 4 or min(self.widths) < 1:
            raise ConfigError(f"train.widths must list 4 positive channel counts, got {self.widths}")
        if self.min_track_observations < 2:
            raise ConfigError("train.min_track_observations must be >= 2 (a positive pair needs two views)")
        if not 0 <= self.augment_dropout < 1 or self.augment_shift_deg < 0:
            raise ConfigError("train.augment_dropout must be in [0, 1) and train.augment_shift_deg >= 0")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ConfigError(f"train.device must be auto, cpu or cuda, got '{self.device}'")
        if self.threads < 0:
            raise ConfigError(f"train.threads must be >= 0, got {self.threads}")
