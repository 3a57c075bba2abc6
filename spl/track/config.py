"""03_track parameters (one section of the study's typed configuration: `track.*`)."""

from __future__ import annotations

from dataclasses import dataclass

from spl.errors import ConfigError


@dataclass
class TrackConfig:
    """Tracking, SPL observations and landmarks common to both sessions."""

    gate_base: float = 0.5  # r_gate = gate_base + gate_per_metre * range (m)
    gate_per_metre: float = 0.02
    min_hits: int = 3  # a tentative track is confirmed after this many detections
    max_misses: int = 5  # a track ends after this many local maps without a detection in range
    merge_distance: float = 0.3  # fragments of one pole closer than this are merged
    weight_min_range: float = 2.0  # position weight 1 / max(range, this)^2: centre error grows with range
    max_range: float = 30.0  # observations: poles within this range of the sensor (m)
    cut_margin: float = 0.1  # observation points: within track radius + margin of the centre
    spl_max_points: int = 10  # is_spl = n_points < spl_max_points (the paper's threshold)
    match_radius: float = 1.0  # landmarks: mutual nearest train/test tracks within this (m)
    gt_radius: float = 1.0  # twin: a detection's true pole is the nearest one within this (m)

    def validate(self) -> None:
        for name in ("gate_base", "max_range", "match_radius", "weight_min_range", "gt_radius"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"track.{name} must be > 0, got {getattr(self, name)}")
        for name in ("gate_per_metre", "merge_distance", "cut_margin"):
            if getattr(self, name) < 0:
                raise ConfigError(f"track.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("min_hits", "max_misses", "spl_max_points"):
            if getattr(self, name) < 1:
                raise ConfigError(f"track.{name} must be >= 1, got {getattr(self, name)}")
