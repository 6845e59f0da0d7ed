"""Typed config from TOML-shaped dicts: frozen dataclasses, every key checked, one-line errors.

`from_dict(Cls, data, where)` builds a (nested) frozen dataclass, rejecting unknown keys and wrong
types with a message naming the file and the dotted key: `default.toml: robot.start: expected a list
of 3 numbers, got 'x'`.
"""

from __future__ import annotations

import dataclasses
import types
import typing

from zenav.common.errors import ConfigError


def from_dict(cls, data: dict, where: str, prefix: str = ""):
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: {prefix.rstrip('.') or 'top level'}: expected a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: {prefix}{unknown[0]}: unknown key; expected one of "
                          f"{', '.join(sorted(fields))}")
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}{name}"
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{where}: {key}: missing (required)")
            continue
        kwargs[name] = _convert(hints[name], data[name], where, key)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {prefix.rstrip('.') or 'top level'}: {exc}") from exc


def _convert(hint, value, where: str, key: str):
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        return from_dict(hint, value, where, key + ".")
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None:
            return None
        return _convert(args[0], value, where, key)
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            if not isinstance(value, list):
                raise ConfigError(f"{where}: {key}: expected a list, got {value!r}")
            return tuple(_convert(args[0], v, where, f"{key}[{i}]") for i, v in enumerate(value))
        if not isinstance(value, list) or len(value) != len(args):
            raise ConfigError(f"{where}: {key}: expected a list of {len(args)} "
                              f"{_type_name(args[0])}s, got {value!r}")
        return tuple(_convert(a, v, where, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: {key}: expected a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: {key}: expected an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: {key}: expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: {key}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{where}: {key}: unsupported config type {hint}")  # a bug in a dataclass


def _type_name(hint) -> str:
    return {float: "number", int: "integer", str: "string", bool: "boolean"}.get(hint, str(hint))


def with_overrides(obj, overrides: dict[str, object], where: str):
    """A copy of a frozen dataclass with dotted keys replaced: {"ekf.q_xy": 0.01}."""
    for dotted, value in overrides.items():
        obj = _replace_path(obj, dotted.split("."), value, where, dotted)
    return obj


def _replace_path(obj, parts: list[str], value, where: str, dotted: str):
    names = {f.name for f in dataclasses.fields(obj)}
    if parts[0] not in names:
        raise ConfigError(f"{where}: {dotted}: unknown key; expected one of {', '.join(sorted(names))}")
    current = getattr(obj, parts[0])
    if len(parts) == 1:
        hint = typing.get_type_hints(type(obj))[parts[0]]
        new = _convert(hint, value, where, dotted)
    else:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"{where}: {dotted}: {parts[0]} has no sub-keys")
        new = _replace_path(current, parts[1:], value, where, dotted)
    return dataclasses.replace(obj, **{parts[0]: new})


def to_dict(obj) -> dict:
    return dataclasses.asdict(obj)
