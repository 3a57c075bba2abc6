"""Type checks shared by every configuration section and the loader.

A value is checked against its field's annotation once, here: the loader uses `coerce` for
values read from YAML and `--set`; `Section.validate` uses `check_types` for sections built
in code (e.g. `TwinConfig(speed_mps="fast")`), so both report the same message.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, ClassVar

from spl.errors import ConfigError


def type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def coerce(key: str, value: Any, tp: Any) -> Any:
    """Check `value` against the annotated type `tp` and return it (ints widen to float).

    Dataclass-typed values must already be instances; the loader builds those itself.
    """
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        raise ConfigError(f"{key}: expected a mapping of {type_name(tp)} fields, got {value!r}")
    if origin in (list, tuple):
        (item_tp, *_) = typing.get_args(tp) or (Any,)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        return [coerce(f"{key}[{i}]", v, item_tp) for i, v in enumerate(value)]
    if origin in (typing.Union, types.UnionType):
        for option in typing.get_args(tp):
            try:
                return coerce(key, value, option)
            except ConfigError:
                continue
        raise ConfigError(f"{key}: {value!r} matches none of {tp}")
    if tp is type(None):
        if value is None:
            return None
    elif tp is bool:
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
    raise ConfigError(f"{key}: expected {type_name(tp)}, got {value!r} ({type(value).__name__})")


def check_types(section: Any, prefix: str) -> None:
    """Coerce every field of a dataclass instance in place; a wrong type names `prefix.field`."""
    hints = typing.get_type_hints(type(section))
    for f in dataclasses.fields(section):
        setattr(section, f.name, coerce(f"{prefix}.{f.name}", getattr(section, f.name), hints[f.name]))


class Section:
    """Base of the configuration sections: `validate()` = field types, then the section's rules."""

    NAME: ClassVar[str] = ""  # the section's key in the configuration (`twin`, `detect`, ...)

    def validate(self) -> None:
        check_types(self, self.NAME)
        self.check()

    def check(self) -> None:
        """Rules between values; raise ConfigError naming `NAME.field`."""

    def fail(self, name: str, rule: str) -> None:
        raise ConfigError(f"{self.NAME}.{name} must be {rule}, got {getattr(self, name)!r}")

    def require(self, names: tuple[str, ...] | list[str], test, rule: str) -> None:
        """`fail` for the first of `names` whose value does not pass `test`."""
        for name in names:
            if not test(getattr(self, name)):
                self.fail(name, rule)
