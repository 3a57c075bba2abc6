"""One typed configuration for the whole study, with named profiles and overrides.

Precedence (later wins): profile defaults < YAML file < `--set key=value` flags / notebook
parameters. Unknown keys and values of the wrong type are `ConfigError`s naming the key.

    cfg = load_config("quick", overrides={"decode.max_scans": 50})
"""

from __future__ import annotations

import dataclasses
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from spl.errors import ConfigError

PROFILES = ("quick", "paper", "nclt")
DEFAULT_SESSIONS = ["2012-05-26", "2012-08-04"]  # the paper's train and test sessions


@dataclass
class DataConfig:
    """Where the sessions come from."""

    source: str = "twin"  # "twin": sessions written by `spl synth`; "nclt": NCLT download
    root: str = ""  # folder holding <date>/velodyne_sync; "" = data/twin/<profile> for the twin
    sessions: list[str] = field(default_factory=lambda: list(DEFAULT_SESSIONS))  # train, test


@dataclass
class DecodeConfig:
    """01_decode: which scans to use and what to do with unreadable ones."""

    scan_stride: int = 1  # keep every n-th scan of a session
    max_scans: int = 0  # per session after the stride; 0 = all
    on_bad_scan: str = "skip"  # "skip": count it in the manifest and go on; "raise": stop


@dataclass
class DetectConfig:
    """02_detect: local maps and the pole extractor's geometry (m); see spl/detect/extractor.py."""

    window_m: float = 1.5  # travel accumulated into one local map (Polex: ~1.5 m)
    max_window_scans: int = 12  # a stopped robot still closes its window after this many scans
    min_return_range: float = 2.5  # returns closer to their sensor are the robot itself
    max_range: float = 30.0  # poles farther from the map's reference sensor are not reported
    voxel: float = 0.1  # horizontal grid of the core / free-ring test
    ground_cell: float = 0.5  # terrain height = lowest return per cell of this size
    band_low: float = 0.3  # height band (above ground) in which cores are found
    band_high: float = 2.2
    max_core_width: float = 0.8  # widest core accepted (bounding box)
    ring_gap: float = 0.1  # gap between the core's box and its free ring
    free_ring: float = 0.5  # width of the ring that must be free in the band
    max_ring_cells: int = 1  # occupied cells tolerated in the free ring
    min_run: float = 0.8  # vertical extent of returns in the band
    min_height: float = 1.95  # the core must reach this height (pedestrians do not)
    canopy_low: float = 1.6  # a cell whose lowest return is this high overhangs open ground
    canopy_high: float = 8.0  # returns above this are ignored
    canopy_inner: float = 0.6  # annulus about the core searched for overhanging returns (crowns)
    canopy_ring: float = 2.5
    canopy_sectors: int = 16  # azimuth sectors of that annulus
    max_canopy_sectors: int = 5  # more occupied sectors: a crown around a trunk, not a pole
    max_crown_cells: int = 40  # more overhanging cells: a crown (a lamp arm or head is ~10-30)
    max_canopied_share: float = 0.5  # a pole canopied in more of its local maps is a tree
    min_points: int = 3  # returns in the band
    fit_high: float = 1.5  # centre and radius from returns up to this height (below attachments)
    radius_min: float = 0.02  # radius estimates are clipped to this range
    radius_max: float = 0.5
    score_threshold: float = 0.3  # detections below this score are dropped
    map_merge_radius: float = 0.5  # merged session map: detections this close are one pole
    map_min_support: int = 2  # ... seen in at least this many local maps
    map_min_score: float = 0.4  # ... with at least this mean score
    reference_map: str = ""  # pole map to score against; "" = the twin's poles_gt.csv (or the public NCLT map)

    def validate(self) -> None:
        positive = ("window_m", "voxel", "ground_cell", "free_ring", "max_range", "radius_min", "radius_max",
                    "max_core_width", "canopy_ring")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigError(f"detect.{name} must be > 0, got {getattr(self, name)}")
        if self.free_ring < self.voxel:
            raise ConfigError(
                f"detect.free_ring ({self.free_ring}) must be at least one voxel (detect.voxel = {self.voxel})"
            )
        if self.ground_cell < self.voxel:
            raise ConfigError(f"detect.ground_cell ({self.ground_cell}) must be >= detect.voxel ({self.voxel})")
        if not self.band_low < self.fit_high <= self.band_high:
            raise ConfigError(f"detect.fit_high ({self.fit_high}) must be in (detect.band_low, detect.band_high]")
        if not self.band_low < self.band_high:
            raise ConfigError(f"detect.band_low ({self.band_low}) must be below detect.band_high ({self.band_high})")
        if not self.radius_min < self.radius_max:
            raise ConfigError(f"detect.radius_min ({self.radius_min}) must be below detect.radius_max ({self.radius_max})")
        if self.max_window_scans < 1 or self.min_points < 1 or self.max_ring_cells < 0:
            raise ConfigError("detect.max_window_scans and detect.min_points must be >= 1, "
                              "detect.max_ring_cells >= 0")
        if not 0 <= self.max_canopy_sectors <= self.canopy_sectors:
            raise ConfigError(f"detect.max_canopy_sectors must be in 0..detect.canopy_sectors ({self.canopy_sectors})")
        if self.max_crown_cells < 0:
            raise ConfigError(f"detect.max_crown_cells must be >= 0, got {self.max_crown_cells}")
        if not 0 < self.canopy_inner < self.canopy_ring:
            raise ConfigError("detect.canopy_inner must be in (0, detect.canopy_ring)")
        if not 0 <= self.max_canopied_share <= 1:
            raise ConfigError(f"detect.max_canopied_share must be in [0, 1], got {self.max_canopied_share}")
        if not 0 <= self.score_threshold <= 1:
            raise ConfigError("detect.score_threshold must be in [0, 1]")


@dataclass
class Config:
    """The resolved configuration of one run; saved as `runs/<run_id>/config.yaml`."""

    profile: str = "quick"
    seed: int = 0  # drives every random choice: twin, sampling, initialisation
    workers: int = 2  # processes for per-scan stages; 1 = in-process
    output_root: str = "runs"
    run_id: str = ""  # "" = the profile name, so re-running a profile reuses its stages
    data: DataConfig = field(default_factory=DataConfig)
    decode: DecodeConfig = field(default_factory=DecodeConfig)
    detect: DetectConfig = field(default_factory=DetectConfig)
    track: TrackConfig = field(default_factory=lambda: TrackConfig())
    image: PoleImageConfig = field(default_factory=lambda: PoleImageConfig())
    train: TrainConfig = field(default_factory=lambda: TrainConfig())
    evaluate: EvaluateConfig = field(default_factory=lambda: EvaluateConfig())
    twin: TwinConfig = field(default_factory=lambda: TwinConfig())

    # ----------------------------------------------------------------- derived values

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
    def train_session(self) -> str:
        return self.data.sessions[0]

    @property
    def test_session(self) -> str:
        return self.data.sessions[1]

    def validate(self) -> Config:
        if self.profile not in PROFILES:
            raise ConfigError(f"profile: unknown profile '{self.profile}' (known: {', '.join(PROFILES)})")
        if self.data.source not in ("twin", "nclt"):
            raise ConfigError(f"data.source must be 'twin' or 'nclt', got '{self.data.source}'")
        if len(self.data.sessions) != 2 or len(set(self.data.sessions)) != 2:
            raise ConfigError(
                f"data.sessions must name two different sessions (train, test), got {self.data.sessions}"
            )
        if self.workers < 1:
            raise ConfigError(f"workers must be >= 1, got {self.workers}")
        if self.decode.scan_stride < 1:
            raise ConfigError(f"decode.scan_stride must be >= 1, got {self.decode.scan_stride}")
        if self.decode.max_scans < 0:
            raise ConfigError(f"decode.max_scans must be >= 0 (0 = all), got {self.decode.max_scans}")
        if self.decode.on_bad_scan not in ("skip", "raise"):
            raise ConfigError(f"decode.on_bad_scan must be 'skip' or 'raise', got '{self.decode.on_bad_scan}'")
        self.detect.validate()
        self.track.validate()
        self.image.validate()
        self.train.validate()
        self.evaluate.validate()
        self.twin.validate()
        return self

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def section(self, name: str) -> dict[str, Any]:
        """One stage's parameters as a plain dict (what its cache key is built from)."""
        return dataclasses.asdict(getattr(self, name))


def profile_defaults(name: str) -> Config:
    """The named profile's configuration before any override."""
    if name not in PROFILES:
        raise ConfigError(f"profile: unknown profile '{name}' (known: {', '.join(PROFILES)})")
    if name == "nclt":
        # Real data: every scan, no twin; data.root must be given.
        return Config(profile=name, data=DataConfig(source="nclt"), twin=twin_profile("paper"))
    return Config(profile=name, twin=twin_profile(name))


# --------------------------------------------------------------------------- overrides


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _coerce(key: str, value: Any, tp: Any) -> Any:
    """Check `value` against the annotated type `tp`; return it (ints widen to float)."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a mapping of {_type_name(tp)} fields, got {value!r}")
        return _build(tp, value, prefix=f"{key}.")
    if origin in (list, tuple):
        (item_tp, *_) = typing.get_args(tp) or (Any,)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        return [_coerce(f"{key}[{i}]", v, item_tp) for i, v in enumerate(value)]
    if origin in (typing.Union, types.UnionType):
        for option in typing.get_args(tp):
            try:
                return _coerce(key, value, option)
            except ConfigError:
                continue
        raise ConfigError(f"{key}: {value!r} matches none of {tp}")
    if tp is type(None):
        if value is None:
            return None
        raise ConfigError(f"{key}: expected null, got {value!r}")
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    elif tp is Any:
        return value
    raise ConfigError(f"{key}: expected {_type_name(tp)}, got {value!r} ({type(value).__name__})")


def _build(cls: type, values: dict[str, Any], prefix: str = "", base: Any = None) -> Any:
    """A `cls` instance from `base` (or defaults) updated with `values`, type-checked."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(
            f"unknown configuration key '{prefix}{unknown[0]}' (known in this section: "
            f"{', '.join(sorted(names))})"
        )
    obj = base if base is not None else cls()
    for name, value in values.items():
        tp = hints[name]
        current = getattr(obj, name)
        if dataclasses.is_dataclass(tp) and isinstance(value, dict):
            value = _build(tp, value, prefix=f"{prefix}{name}.", base=current)
        else:
            value = _coerce(f"{prefix}{name}", value, tp)
        setattr(obj, name, value)
    return obj


def _nest(dotted: dict[str, Any]) -> dict[str, Any]:
    """{'decode.max_scans': 5} -> {'decode': {'max_scans': 5}}."""
    nested: dict[str, Any] = {}
    for key, value in dotted.items():
        parts = key.split(".")
        if not all(parts):
            raise ConfigError(f"malformed configuration key '{key}'")
        node = nested
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"configuration key '{key}' conflicts with a value set for '{part}'")
        node[parts[-1]] = value
    return nested


def parse_set_flags(flags: list[str]) -> dict[str, Any]:
    """`["decode.max_scans=5", "data.root=/x"]` -> dotted dict, values parsed as YAML scalars."""
    out: dict[str, Any] = {}
    for flag in flags:
        key, sep, raw = flag.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set expects key=value, got '{flag}'")
        try:
            out[key.strip()] = yaml.safe_load(raw) if raw.strip() else ""
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set {key}: cannot parse value '{raw}' ({exc})") from exc
    return out


def load_config(
    profile: str | None = None,
    config_file: str | os.PathLike | None = None,
    overrides: dict[str, Any] | None = None,
) -> Config:
    """Profile defaults, then the YAML file, then dotted overrides; validated.

    The profile comes from the argument, else the file's `profile` key, else `quick`.
    """
    file_values: dict[str, Any] = {}
    if config_file is not None:
        path = Path(config_file)
        try:
            file_values = yaml.safe_load(path.read_text()) or {}
        except FileNotFoundError:
            raise ConfigError(f"configuration file {path} does not exist") from None
        except yaml.YAMLError as exc:
            raise ConfigError(f"{path}: not valid YAML ({exc})") from exc
        if not isinstance(file_values, dict):
            raise ConfigError(f"{path}: expected a mapping of configuration keys at the top level")
    overrides = dict(overrides or {})
    name = profile or overrides.pop("profile", None) or file_values.get("profile") or "quick"
    overrides.pop("profile", None)
    if not isinstance(name, str):
        raise ConfigError(f"profile: expected a profile name, got {name!r}")
    cfg = profile_defaults(name)
    file_values = {k: v for k, v in file_values.items() if k != "profile"}
    _build(Config, file_values, base=cfg)
    _build(Config, _nest(overrides), base=cfg)
    return cfg.validate()


def config_from_dict(values: dict[str, Any]) -> Config:
    """Rebuild a saved configuration (`config.yaml` of a run)."""
    values = dict(values)
    cfg = profile_defaults(values.pop("profile", "quick"))
    return _build(Config, values, base=cfg).validate()


def dump_config(cfg: Config) -> str:
    return yaml.safe_dump(cfg.to_dict(), sort_keys=False)


# The stage sections live beside their stages. They are imported last because those stage
# packages import this module; by now everything they need from it is defined.
from spl.pole_image.config import PoleImageConfig  # noqa: E402
from spl.evaluate.config import EvaluateConfig  # noqa: E402
from spl.track.config import TrackConfig  # noqa: E402
from spl.train.config import TrainConfig  # noqa: E402
from spl.twin.config import TwinConfig, twin_profile  # noqa: E402
