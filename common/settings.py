"""Typed settings: a service's frozen dataclass filled from a TOML table and from
`STAIR_<PREFIX>_<FIELD>` environment variables, each value converted to its field's type.

Every service keeps its own settings class, defaults and checks (`__post_init__`), and passes its
own error class in: a value that cannot be used is that service's SettingsError.
Types: bool (1/true/yes/on, 0/false/no/off), int, float, str, Path, tuples (from the environment:
comma-separated) and `X | None` (as X); a field that is itself a dataclass is a TOML section.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

_TRUE, _FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")


def convert(kind: Any, raw: Any) -> Any:
    """`raw` (a string from the environment or a TOML value) as a value of type `kind`;
    ValueError or TypeError if it is not one."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin in (types.UnionType, typing.Union):
        (kind,) = [a for a in args if a is not type(None)]  # X | None: the environment sets an X
        return convert(kind, raw)
    if origin is tuple or kind is tuple:
        items = [s.strip() for s in raw.split(",") if s.strip()] if isinstance(raw, str) else raw
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(convert(args[0], v) for v in items)
        if args and len(args) != len(items):
            raise ValueError(f"{len(args)} values needed, got {len(items)}")
        return tuple(items) if not args else tuple(map(convert, args, items))
    if dataclasses.is_dataclass(kind):
        raise TypeError("a section of settings, not one value")
    if kind is bool:
        if isinstance(raw, bool):
            return raw
        word = str(raw).strip().lower()
        if word not in _TRUE + _FALSE:
            raise ValueError(f"not one of {'/'.join(_TRUE)} or {'/'.join(_FALSE)}")
        return word in _TRUE
    if kind is int and (isinstance(raw, bool) or (isinstance(raw, float) and not raw.is_integer())):
        raise ValueError("not a whole number")
    return kind(raw)


def env_values(
    cls: type, prefix: str, env: Mapping[str, str], error: type[Exception]
) -> dict[str, Any]:
    """Typed values of `cls`'s fields from the `prefix + FIELD` variables set in `env`."""
    kinds = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        name = prefix + f.name.upper()
        raw = env.get(name)
        if raw is None:
            continue
        try:
            values[f.name] = convert(kinds[f.name], raw)
        except (TypeError, ValueError) as exc:
            raise error(f"{name}={raw!r}: {exc}") from None
    return values


def read_toml(path: str | Path, error: type[Exception]) -> dict[str, Any]:
    """The table of a TOML file."""
    try:
        return tomllib.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise error(f"cannot read settings {path}: {exc}") from None


def merged(obj: T, table: Mapping[str, Any], where: str, error: type[Exception]) -> T:
    """`obj` (a dataclass instance) with `table`'s values, a sub-table going into the nested
    dataclass of its field; unknown keys and values that do not convert are `error`s."""
    kinds = typing.get_type_hints(type(obj))
    names = {f.name for f in dataclasses.fields(obj)}  # type: ignore[arg-type]
    values: dict[str, Any] = {}
    for name, value in table.items():
        if name not in names:
            raise error(f"{where}: unknown setting {name!r}")
        current = getattr(obj, name)
        try:
            if isinstance(value, dict) and dataclasses.is_dataclass(current):
                values[name] = merged(current, value, f"{where}[{name}]", error)
            else:
                values[name] = convert(kinds[name], value)
        except (TypeError, ValueError) as exc:
            raise error(f"{where}: {name}={value!r}: {exc}") from None
    try:
        return dataclasses.replace(obj, **values)  # type: ignore[type-var]
    except (TypeError, ValueError) as exc:
        raise error(f"{where}: {exc}") from None
