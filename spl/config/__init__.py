"""The study's typed configuration: plain section classes (`sections`, `twin`), the run's
configuration and profiles (`study`), and the loader (`parser`).

This package imports nothing from the stages, so `spl config` and every caller can resolve a
configuration without loading torch or Open3D.
"""

from spl.config.parser import config_from_dict, dump_config, load_config, parse_set_flags, read_config
from spl.config.sections import (
    DEFAULT_SESSIONS,
    ENCODINGS,
    GROUND_MODES,
    HEADLINE_PAIR,
    METHODS,
    THETA_REFS,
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
from spl.config.study import PROFILES, SECTION_NAMES, Config, profile_defaults
from spl.config.twin import TWIN_PROFILES, TwinConfig, twin_profile

__all__ = [
    "DEFAULT_SESSIONS",
    "ENCODINGS",
    "GROUND_MODES",
    "HEADLINE_PAIR",
    "METHODS",
    "PROFILES",
    "SECTION_NAMES",
    "THETA_REFS",
    "TWIN_PROFILES",
    "Config",
    "DataConfig",
    "DecodeConfig",
    "DetectConfig",
    "EvaluateConfig",
    "ParallelConfig",
    "PoleImageConfig",
    "RobotConfig",
    "LocalizeConfig",
    "SweepConfig",
    "TrackConfig",
    "TrainConfig",
    "TwinConfig",
    "config_from_dict",
    "dump_config",
    "load_config",
    "parse_set_flags",
    "profile_defaults",
    "read_config",
    "twin_profile",
]
