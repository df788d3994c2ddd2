"""Typed dataclasses from plain nested data, rejecting what does not fit.

``from_dict(cls, data, where)`` builds ``cls`` from a mapping; ``replace(obj, data, where)`` returns a copy of
the instance ``obj`` with the (nested) keys of ``data`` replaced. Both walk the field types:

- nested dataclass: a mapping (built recursively), an instance (kept), or -- when ``presets`` has a table for
  the type -- a preset name (``"lidar32"``) or a mapping ``{"preset": NAME, **fields to replace}``;
- ``X | None`` / ``Optional[X]`` / unions: None where allowed, else the first alternative that accepts the value;
- ``tuple[X, ...]``, ``tuple[X, Y]``, ``list[X]`` from lists or tuples; ``dict[K, V]`` / ``Mapping`` from mappings;
- ``Literal[...]``: one of the listed values; ``int``, ``float`` (an int is widened), ``str``, ``bool``: that type
  exactly (a bool is no int); anything else (``Any``, ``Path``, ...) passes unchanged.

An unknown key raises :class:`UnknownKeyError` (a ValueError) naming the full dotted path and the known keys; a
value of the wrong type raises :class:`ConfigTypeError` (a TypeError). ``strict=False`` converts only containers
(lists to tuples, mappings to dataclasses) and leaves scalar values to the dataclass's own ``__post_init__``
checks. The values themselves are validated by each dataclass's ``__post_init__`` (see :mod:`cfg.validate`).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any

#: Per dataclass type, its presets by name (e.g. ``{LidarConfig: {"lidar32": LidarConfig(...)}}``).
Presets = Mapping[type, Mapping[str, object]]


class ConfigError(ValueError):
    """A configuration that does not fit its dataclass; ``path`` is the dotted path of the offending key."""

    def __init__(self, path: str, message: str):
        self.path = path
        super().__init__(f"{path}: {message}" if path else message)


class UnknownKeyError(ConfigError):
    """Keys that the dataclass at ``path`` does not have (``unknown``), with the ones it does (``known``)."""

    def __init__(self, path: str, unknown: list[str], known: list[str]):
        self.unknown, self.known = unknown, known
        super().__init__(path, f"unknown key(s) {unknown}; known: {known}")


class ConfigTypeError(TypeError):
    """A value of the wrong type at ``path`` (``expected``: what the field takes; ``value``: what was given)."""

    def __init__(self, path: str, expected: str, value: object):
        self.path, self.expected, self.value = path, expected, value
        super().__init__(
            f"{path}: expected {expected}, got {value!r}" if path else f"expected {expected}, got {value!r}"
        )


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _check_keys(cls: type, keys, where: str) -> dict[str, Any]:
    """The type hints of dataclass ``cls`` after checking that every key is one of its fields."""
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(keys) - set(names))
    if unknown:
        raise UnknownKeyError(where, unknown, sorted(names))
    return typing.get_type_hints(cls)


def from_dict(
    cls: type, data: Mapping[str, Any], where: str = "config", *, presets: Presets | None = None, strict: bool = True
):
    """Dataclass ``cls`` built from ``data`` (fields left out take their defaults); ``where`` names the root in
    errors. Raises UnknownKeyError, ConfigTypeError, and whatever ``cls.__post_init__`` raises."""
    if not isinstance(data, Mapping):
        raise ConfigTypeError(where, "a mapping", data)
    hints = _check_keys(cls, data, where)
    return cls(**{k: convert(hints[k], v, _join(where, k), presets, strict) for k, v in data.items()})


def replace(
    obj,
    data: Mapping[str, Any],
    where: str = "",
    *,
    presets: Presets | None = None,
    strict: bool = True,
    deep: bool = True,
):
    """A copy of dataclass instance ``obj`` with ``data``'s keys replaced. ``deep``: a mapping given for a field
    that holds a dataclass replaces inside it (recursively); else it builds that field anew from its defaults."""
    if not isinstance(data, Mapping):
        raise ConfigTypeError(where, "a mapping", data)
    hints = _check_keys(type(obj), data, where)
    changes = {}
    for k, v in data.items():
        current, sub = getattr(obj, k), _join(where, k)
        if deep and dataclasses.is_dataclass(current) and isinstance(v, Mapping) and "preset" not in v:
            changes[k] = replace(current, v, sub, presets=presets, strict=strict)
        else:
            changes[k] = convert(hints[k], v, sub, presets, strict)
    return dataclasses.replace(obj, **changes)


def _preset(tp: type, name: object, where: str, presets: Presets):
    table = presets[tp]
    if not isinstance(name, str) or name not in table:
        raise ConfigError(where, f"unknown preset {name!r}; known: {sorted(table)}")
    return table[name]


def _sequence(v, where: str, strict: bool) -> bool:
    ok = isinstance(v, (list, tuple))
    if not ok and strict:
        raise ConfigTypeError(where, "a list", v)
    return ok


def convert(tp, v, where: str, presets: Presets | None = None, strict: bool = True):
    """``v`` as a value of type ``tp`` (see the module docstring); ``where`` is its dotted path."""
    presets = presets or {}
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if isinstance(v, tp):
            return v
        if tp in presets and isinstance(v, str):
            return _preset(tp, v, where, presets)
        if tp in presets and isinstance(v, Mapping) and "preset" in v:
            base = _preset(tp, v["preset"], _join(where, "preset"), presets)
            rest = {k: x for k, x in v.items() if k != "preset"}  # fields replaced whole, nested ones from defaults
            return replace(base, rest, where, presets=presets, strict=strict, deep=False)
        return from_dict(tp, v, where, presets=presets, strict=strict)
    if origin in (typing.Union, types.UnionType):
        if v is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        for i, a in enumerate(inner):
            try:
                return convert(a, v, where, presets, strict)
            except (ConfigTypeError, ConfigError):
                if i == len(inner) - 1:
                    raise
    if origin is typing.Literal:
        if v not in args or (isinstance(v, bool) and not any(isinstance(a, bool) for a in args)):
            raise ConfigError(where, f"must be one of {list(args)}, got {v!r}")
        return v
    if origin is tuple:
        if not _sequence(v, where, strict):
            return v
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(convert(args[0], x, f"{where}[{i}]", presets, strict) for i, x in enumerate(v))
        if not args:
            return tuple(v)
        if len(v) != len(args):
            if not strict:
                return tuple(v)
            raise ConfigError(where, f"expected {len(args)} items, got {len(v)}")
        return tuple(convert(a, x, f"{where}[{i}]", presets, strict) for i, (a, x) in enumerate(zip(args, v)))
    if origin is list:
        if not _sequence(v, where, strict):
            return v
        return [convert(args[0], x, f"{where}[{i}]", presets, strict) if args else x for i, x in enumerate(v)]
    if origin in (dict, Mapping):
        if not isinstance(v, Mapping):
            if strict:
                raise ConfigTypeError(where, "a mapping", v)
            return v
        kt, vt = args or (Any, Any)
        return {
            convert(kt, k, f"{where}[{k!r}]", presets, strict): convert(vt, x, f"{where}[{k!r}]", presets, strict)
            for k, x in v.items()
        }
    if tp is float and isinstance(v, int) and not isinstance(v, bool):
        return float(v)
    if strict and tp in (int, float, str, bool) and not (isinstance(v, tp) and (tp is bool or not isinstance(v, bool))):
        raise ConfigTypeError(where, tp.__name__, v)
    return v
