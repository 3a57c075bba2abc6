"""Load a configuration: profile defaults < YAML file < dotted overrides (`--set`, notebooks).

    cfg = load_config("quick", overrides={"decode.max_scans": 50})

Unknown keys and values of the wrong type are `ConfigError`s naming the key. A retired key
(`RETIRED`) is dropped with a warning, so the config.yaml of an older run still loads.
"""

from __future__ import annotations

import dataclasses
import os
import typing
import warnings
from pathlib import Path
from typing import Any

import yaml

from spl.config.checks import coerce
from spl.config.study import Config, profile_defaults
from spl.config.twin import session_lists, with_session_lists
from spl.errors import ConfigError


class _Loader(yaml.SafeLoader):
    """YAML without timestamps: no configuration value is a date, and a session name such as
    2012-01-15 must stay the string it is (YAML 1.1 would read it as a datetime.date)."""


_Loader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != "tag:yaml.org,2002:timestamp"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}


def _yaml(text: str) -> Any:
    return yaml.load(text, Loader=_Loader)  # noqa: S506  a SafeLoader


#: Keys that once existed and no longer do: what replaced them (their values are ignored).
RETIRED = {
    "image.chunk_size": "the Pole-Image stage writes images.npy through the file (spl.runs.artifacts.NpyRowWriter)",
}


def _build(cls: type, values: dict[str, Any], prefix: str = "", base: Any = None) -> Any:
    """A `cls` instance from `base` (or defaults) updated with `values`, type-checked."""
    for name in [n for n in values if f"{prefix}{n}" in RETIRED]:
        warnings.warn(
            f"configuration key '{prefix}{name}' is retired and ignored: {RETIRED[prefix + name]}", stacklevel=2
        )
        values = {k: v for k, v in values.items() if k != name}
    if prefix == "twin.":  # an older run's single-value twin fields, as today's per-session lists
        values = session_lists(values)
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(
            f"unknown configuration key '{prefix}{unknown[0]}' (known in this section: {', '.join(sorted(names))})"
        )
    obj = base if base is not None else cls()
    for name, value in values.items():
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            if not isinstance(value, dict):
                raise ConfigError(f"{prefix}{name}: expected a mapping of {tp.__name__} fields, got {value!r}")
            value = _build(tp, value, prefix=f"{prefix}{name}.", base=getattr(obj, name))
        else:
            value = coerce(f"{prefix}{name}", value, tp)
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
            out[key.strip()] = _yaml(raw) if raw.strip() else ""
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set {key}: cannot parse value '{raw}' ({exc})") from exc
    return out


def _read_file(path: Path) -> dict[str, Any]:
    try:
        values = _yaml(path.read_text()) or {}
    except FileNotFoundError:
        raise ConfigError(f"configuration file {path} does not exist") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})") from exc
    if not isinstance(values, dict):
        raise ConfigError(f"{path}: expected a mapping of configuration keys at the top level")
    return values


def load_config(
    profile: str | None = None,
    config_file: str | os.PathLike | None = None,
    overrides: dict[str, Any] | None = None,
) -> Config:
    """Profile defaults, then the YAML file, then dotted overrides; validated.

    The profile comes from the argument, else the overrides' or the file's `profile` key,
    else `quick`.
    """
    file_values = _read_file(Path(config_file)) if config_file is not None else {}
    overrides = dict(overrides or {})
    name = profile or overrides.pop("profile", None) or file_values.get("profile") or "quick"
    overrides.pop("profile", None)
    if not isinstance(name, str):
        raise ConfigError(f"profile: expected a profile name, got {name!r}")
    cfg = profile_defaults(name)
    _build(Config, {k: v for k, v in file_values.items() if k != "profile"}, base=cfg)
    _build(Config, _nest(overrides), base=cfg)
    cfg.validate()
    return cfg


def config_from_dict(values: dict[str, Any]) -> Config:
    """Rebuild a saved configuration (the `config.yaml` of a run; a twin field it lacks was added
    since, and the run's twin had that field's value of before)."""
    values = dict(values)
    if isinstance(values.get("twin"), dict):
        values["twin"] = with_session_lists(values["twin"])
    cfg = _build(Config, values, base=profile_defaults(values.pop("profile", "quick")))
    cfg.validate()
    return cfg


def read_config(path: str | os.PathLike) -> Config:
    """The configuration saved in a run folder's `config.yaml`."""
    return config_from_dict(_read_file(Path(path)))


def dump_config(cfg: Config) -> str:
    return yaml.safe_dump(cfg.to_dict(), sort_keys=False)
