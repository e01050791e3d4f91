"""Frozen dataclasses from and to plain mappings (YAML, JSON), checked field by field.

`from_mapping` refuses unknown keys (naming the allowed ones), checks every value against its
type hint (Literal, unions, tuples, dicts, nested dataclasses) and lets `__post_init__` check the
rest; `to_mapping` turns a (nested) dataclass back into plain data. Config sections and the
checkpoints that store them both use these.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, Literal, get_args, get_origin

from pipeline.errors import ConfigError, InputError


def describe(value: Any) -> str:
    """`value` with its type, for error messages."""
    return f"{value!r} ({type(value).__name__})"


def check_positive(obj: Any, names: tuple[str, ...]) -> None:
    """Refuse the first of the fields `names` of `obj` that is not positive, saying its value."""
    for name in names:
        if getattr(obj, name) <= 0:
            raise InputError(f"{name} must be positive, got {getattr(obj, name)}")


def _coerce(value: Any, hint: Any, where: str) -> Any:
    """Check `value` against the type `hint` and convert lists to tuples and nested mappings."""
    origin = get_origin(hint)
    if hint is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        errors = []
        for option in get_args(hint):
            if option is type(None) and value is None:
                return None
            try:
                return _coerce(value, option, where)
            except ConfigError as error:
                errors.append(str(error))
        raise ConfigError(f"{where}: {describe(value)} matches none of {hint}")
    if origin is Literal:
        allowed = get_args(hint)
        if value not in allowed:
            raise ConfigError(f"{where}: {describe(value)} is not one of {list(allowed)}")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {describe(value)}")
        args = get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} items, got {describe(value)}")
        return tuple(
            _coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {describe(value)}")
        key_type, value_type = get_args(hint)
        return {
            _coerce(k, key_type, where): _coerce(v, value_type, f"{where}.{k}")
            for k, v in value.items()
        }
    if dataclasses.is_dataclass(hint):
        return from_mapping(hint, value, where)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {describe(value)}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {describe(value)}")
        return value
    if hint in (str, bool):
        if not isinstance(value, hint):
            raise ConfigError(f"{where}: expected {hint.__name__}, got {describe(value)}")
        return value
    raise TypeError(f"{where}: unsupported config type {hint}")


def from_mapping[C](cls: type[C], data: Any, where: str = "") -> C:
    """Build the frozen dataclass `cls` from a YAML mapping, refusing unknown keys."""
    where = where or cls.__name__
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {describe(data)}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed keys: {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    kwargs = {name: _coerce(data[name], hints[name], f"{where}.{name}") for name in data}
    missing = [
        name
        for name, f in fields.items()
        if name not in kwargs
        and f.default is dataclasses.MISSING
        and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ConfigError(f"{where}: missing required key(s) {missing}")
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as error:
        if isinstance(error, ConfigError):
            raise
        raise ConfigError(f"{where}: {error}") from error


def to_mapping(obj: Any) -> Any:
    """A dataclass (possibly nested) as plain YAML/JSON-ready data."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_mapping(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_mapping(v) for k, v in obj.items()}
    return obj


def from_fields[C](cls: type[C], source: Any, **extra: Any) -> C:
    """The dataclass `cls` with each of its fields taken from the same-named attribute of `source`,
    except those given in `extra` (e.g. a model's config from a params section and the data's
    shapes), so no field is listed twice."""
    names = [f.name for f in dataclasses.fields(cls) if f.init and f.name not in extra]
    missing = [name for name in names if not hasattr(source, name)]
    if missing:
        raise TypeError(
            f"{cls.__name__} needs {missing}: {type(source).__name__} has none of them and they "
            "were not given"
        )
    return cls(**{name: getattr(source, name) for name in names}, **extra)
