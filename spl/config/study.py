"""The configuration of one run: every section, the run's identity and the named profiles.

`quick` (CI and smoke runs: a short stretch of the twin), `paper` (the whole study on the
twin), `seasons` (the paper's study on four twin sessions, trained on 2012-05-26 and queried
from 2012-01-15, 2012-08-04 and 2012-11-16) and `nclt` (real NCLT sessions; needs `data.root`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spl.config.sections import (
    DataConfig,
    DecodeConfig,
    DetectConfig,
    EvaluateConfig,
    LocalizeConfig,
    ParallelConfig,
    PoleImageConfig,
    RobotConfig,
    SweepConfig,
    TrackConfig,
    TrainConfig,
)
from spl.config.twin import SEASON_DATES, TwinConfig, twin_profile
from spl.errors import ConfigError

PROFILES = ("quick", "paper", "fullrate", "seasons", "nclt")
FULL_RATE_VIEW_SPACING_M = 2.4  # measured against 1.2, 0.6 and every scan: docs/performance.md
PAPER_DATABASE_SIZE = 359  # landmarks common to NCLT 2012-05-26 and 2012-08-04 in the source paper


@dataclass
class Config:
    """The resolved configuration of one run; saved as `runs/<run_id>/config.yaml`."""

    profile: str = "quick"
    seed: int = 0  # drives every random choice: twin, sampling, initialisation
    workers: int = 2  # processes for per-scan stages; 1 = in-process
    parallel: ParallelConfig = field(default_factory=ParallelConfig)  # local pool or Dask
    output_root: str = "runs"
    run_id: str = ""  # "" = the profile name, so re-running a profile reuses its stages
    data: DataConfig = field(default_factory=DataConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    decode: DecodeConfig = field(default_factory=DecodeConfig)
    detect: DetectConfig = field(default_factory=DetectConfig)
    track: TrackConfig = field(default_factory=TrackConfig)
    image: PoleImageConfig = field(default_factory=PoleImageConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)
    sweep: SweepConfig = field(default_factory=SweepConfig)
    localize: LocalizeConfig = field(default_factory=LocalizeConfig)
    twin: TwinConfig = field(default_factory=TwinConfig)

    @property
    def resolved_run_id(self) -> str:
        return self.run_id or self.profile

    @property
    def run_dir(self) -> Path:
        return Path(self.output_root) / self.resolved_run_id

    @property
    def data_root(self) -> Path:
        if self.data.root:
            return Path(self.data.root).expanduser()
        if self.data.source == "twin":
            return Path("data") / "twin" / self.profile
        raise ConfigError(
            f"data.root is required when data.source is '{self.data.source}' "
            "(the folder that holds <date>/velodyne_sync, e.g. --root /data/nclt)"
        )

    @property
    def session_folders(self) -> list[Path]:
        """The folders every per-scan stage reads scans from (one per session)."""
        return [self.data_root / date for date in self.data.sessions]

    @property
    def train_session(self) -> str:
        """The session the encoders train on and the database is drawn from."""
        return self.data.train_session or self.data.sessions[0]

    @property
    def encoder_session(self) -> str:
        """The session whose tracks the encoders train and validate on (`train.session`; by default
        the database session)."""
        return self.train.session or self.train_session

    @property
    def unseen_session(self) -> bool:
        """The encoders trained on another session than the database's: no landmark is a class."""
        return self.encoder_session != self.train_session

    @property
    def test_sessions(self) -> list[str]:
        """The sessions queries come from, in `data.sessions` order; each is evaluated on its own.
        The encoders' own session, where it is not the database's, is none of them."""
        return [date for date in self.data.sessions if date not in (self.train_session, self.encoder_session)]

    def validate(self) -> None:
        if self.profile not in PROFILES:
            raise ConfigError(f"profile: unknown profile '{self.profile}' (known: {', '.join(PROFILES)})")
        if self.data.source not in ("twin", "nclt"):
            raise ConfigError(f"data.source must be 'twin' or 'nclt', got '{self.data.source}'")
        sessions = self.data.sessions
        if len(sessions) < 2 or len(set(sessions)) != len(sessions):
            raise ConfigError(
                f"data.sessions must name at least two different sessions (a training session and "
                f"one or more test sessions), got {sessions}"
            )
        if self.data.train_session and self.data.train_session not in sessions:
            raise ConfigError(f"data.train_session '{self.data.train_session}' is not one of data.sessions {sessions}")
        if self.train.session and self.train.session not in sessions:
            raise ConfigError(f"train.session '{self.train.session}' is not one of data.sessions {sessions}")
        if not self.test_sessions:
            raise ConfigError(
                f"train.session '{self.train.session}' leaves no test session: with the encoders trained on "
                f"another session than the database ({self.train_session}), data.sessions needs a third, "
                f"got {sessions}"
            )
        if self.workers < 1:
            raise ConfigError(f"workers must be >= 1, got {self.workers}")
        for name in SECTION_NAMES:
            getattr(self, name).validate()

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def section(self, name: str) -> dict[str, Any]:
        """One section's parameters as a plain dict (what cache keys are built from)."""
        return dataclasses.asdict(getattr(self, name))

    def with_absolute_paths(self) -> Config:
        """A copy whose data root and output root are absolute: what a run folder records, so
        that a notebook opened from any working directory finds the same data."""
        data = dataclasses.replace(self.data, root=str(self.data_root.resolve()))
        return dataclasses.replace(self, data=data, output_root=str(Path(self.output_root).resolve()))


SECTION_NAMES = (
    "parallel",
    "data",
    "robot",
    "decode",
    "detect",
    "track",
    "image",
    "train",
    "evaluate",
    "sweep",
    "localize",
    "twin",
)


def profile_defaults(name: str) -> Config:
    """The named profile's configuration before any override."""
    if name not in PROFILES:
        raise ConfigError(f"profile: unknown profile '{name}' (known: {', '.join(PROFILES)})")
    if name == "quick":  # CI: a short budget (the quick stretch has ~40 training tracks), a small sweep, dense places
        sweep = SweepConfig(distances_m=[3.0, 10.0, 20.0, 30.0], bearings=2, max_landmarks=12)
        localize = LocalizeConfig(stride_m=5.0)  # the quick stretch is ~150 m of route: ~30 places
        # 25 m stretches for `train.split: region`: a 100 m one would be most of the route
        train = TrainConfig(epochs=30, region_block_m=25.0)
        return Config(profile=name, twin=twin_profile(name), train=train, sweep=sweep, localize=localize)
    # The study proper: three training seeds, and tables at the paper's database size too.
    study = dict(train=TrainConfig(seeds=3), evaluate=EvaluateConfig(extra_database_sizes=[PAPER_DATABASE_SIZE]))
    # At NCLT's own 10 Hz (real sessions, the fullrate twin) tracking reads every scan and the
    # dataset one scan per FULL_RATE_VIEW_SPACING_M of travel: the paper twin's spacing (2 s at 1.2 m/s).
    full_rate = TrackConfig(view_spacing_m=FULL_RATE_VIEW_SPACING_M)
    if name == "nclt":  # real data: every scan decoded, no twin; data.root must be given
        data = DataConfig(source="nclt")
        return Config(profile=name, data=data, twin=twin_profile("paper"), track=full_rate, **study)
    if name == "seasons":  # the database in May, queries from winter, summer and late autumn
        data = DataConfig(sessions=list(SEASON_DATES), train_session="2012-05-26")
        return Config(profile=name, data=data, twin=twin_profile(name), **study)
    if name == "fullrate":
        return Config(profile=name, twin=twin_profile(name), track=full_rate, **study)
    return Config(profile=name, twin=twin_profile(name), **study)
