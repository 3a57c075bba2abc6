"""06_range_analysis parameters (one section of the study's typed configuration: `evaluate.*`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from spl.errors import ConfigError


@dataclass
class EvaluateConfig:
    """The paper's database/query protocol, plus bootstrap intervals and repeated draws."""

    methods: list[str] = field(default_factory=list)  # empty = every method 05_train produced
    range_edges: list[float] = field(default_factory=lambda: [5.0, 10.0])  # bins <=5, (5,10], >10 m
    ks: list[int] = field(default_factory=lambda: [1, 5, 10])  # the tables' Recall@K
    curve_k: int = 25  # the Recall@K curve runs K = 1..curve_k
    n_seeds: int = 5  # repetitions of the database and query draws (seed + k)
    bootstrap: int = 1000  # resamples of the queries for the confidence intervals
    ci: float = 0.95  # confidence level of the bootstrap intervals
    examples: int = 6  # queries shown with their top-5 retrievals

    def validate(self) -> None:
        if sorted(self.range_edges) != list(self.range_edges) or any(e <= 0 for e in self.range_edges):
            raise ConfigError(f"evaluate.range_edges must be increasing and > 0, got {self.range_edges}")
        if not self.ks or min(self.ks) < 1 or self.curve_k < max(self.ks):
            raise ConfigError(f"evaluate.ks must be >= 1 and <= evaluate.curve_k ({self.curve_k}), got {self.ks}")
        if self.n_seeds < 1 or self.bootstrap < 1 or self.examples < 0:
            raise ConfigError("evaluate.n_seeds and evaluate.bootstrap must be >= 1, evaluate.examples >= 0")
        if not 0 < self.ci < 1:
            raise ConfigError(f"evaluate.ci must be in (0, 1), got {self.ci}")
