"""Every descriptor a study can score by name: the built-in ones, those installed packages
register, and those a configuration names by import path.

- built in: `raw`, `fourier`, `ringkey`, `fpfh`;
- a package registers a class under the entry-point group `spl.descriptors` of its own
  `pyproject.toml` (`[project.entry-points."spl.descriptors"] mine = "my_pkg.module:Mine"`);
- `evaluate.extra_descriptors` lists registered names or `module:Class` import paths; those are
  scored after `evaluate.baselines`, in every table.

The trained encoders (`sl`, `cl`, `random`) are not here: 05_train makes them (`Encoder`).
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import re
from importlib import metadata

from spl.descriptors.base import READS, Descriptor
from spl.descriptors.fourier import Fourier
from spl.descriptors.fpfh import Fpfh
from spl.descriptors.raw import Raw
from spl.descriptors.ringkey import Ringkey
from spl.errors import ConfigError

BUILT_IN: dict[str, type[Descriptor]] = {d.name: d for d in (Raw, Fourier, Ringkey, Fpfh)}
ENTRY_POINT_GROUP = "spl.descriptors"
NAME = re.compile(r"^[a-z][a-z0-9_]*$")
#: Names a descriptor may not take: 05_train's methods and the tables' own words.
RESERVED = frozenset({"sl", "cl", "random", "supcon", "all", "spl", "geometry"})


def registered() -> dict[str, metadata.EntryPoint]:
    """Entry points of the `spl.descriptors` group, by name."""
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def resolve(spec: str) -> type[Descriptor]:
    """The descriptor class a name or a `module:Class` path stands for, checked against the contract."""
    if spec in BUILT_IN:
        return BUILT_IN[spec]
    where = f"evaluate.extra_descriptors: '{spec}'"
    if ":" in spec:
        module_name, _, attribute = spec.partition(":")
        try:
            cls = getattr(importlib.import_module(module_name), attribute)
        except (ImportError, AttributeError) as err:
            raise ConfigError(f"{where} cannot be imported ({type(err).__name__}: {err})") from err
    else:
        entry = registered().get(spec)
        if entry is None:
            known = sorted({*BUILT_IN, *registered()})
            raise ConfigError(f"{where} is neither a registered descriptor ({', '.join(known)}) nor module:Class")
        try:
            cls = entry.load()
        except (ImportError, AttributeError) as err:
            raise ConfigError(f"{where}: entry point {entry.value} cannot be loaded ({err})") from err
    return check(cls, where)


def check(cls, where: str) -> type[Descriptor]:
    """`cls` if it implements the contract (a `Descriptor` with a valid name and `reads`)."""
    if not (inspect.isclass(cls) and issubclass(cls, Descriptor)):
        raise ConfigError(f"{where} is {cls!r}, not a subclass of spl.descriptors.Descriptor")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not NAME.match(name) or name in RESERVED:
        raise ConfigError(
            f"{where}: name {name!r} must be lower case letters, digits and _ and not one of {sorted(RESERVED)}"
        )
    if cls.reads not in READS[:2]:
        raise ConfigError(f"{where}: reads must be 'images' or 'points', got {cls.reads!r}")
    if cls.describe is Descriptor.describe:
        raise ConfigError(f"{where}: {cls.__name__} does not implement describe(batch)")
    return cls


def extra(config) -> list[type[Descriptor]]:
    """`evaluate.extra_descriptors`' classes in order; two of one name are an error."""
    classes = [resolve(spec) for spec in config.evaluate.extra_descriptors]
    names = [*config.evaluate.baselines, *(c.name for c in classes)]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ConfigError(f"evaluate.baselines and extra_descriptors name {twice} twice")
    return classes


def fingerprint(config) -> dict:
    """{"descriptors": {spec: digest of its module's source}} of the descriptors outside this
    package ({} without any), so that a change to a user's descriptor recomputes the stages that
    score it (their `input_fingerprint`)."""
    out = {}
    for spec, cls in zip(config.evaluate.extra_descriptors, extra(config)):
        if cls.__module__.startswith("spl."):
            continue
        try:
            source = inspect.getsource(inspect.getmodule(cls))
        except (OSError, TypeError):
            source = f"{cls.__module__}:{cls.__qualname__}"
        out[spec] = hashlib.sha256(source.encode()).hexdigest()
    return {"descriptors": out} if out else {}
