"""Frozen-dataclass configuration loaded from TOML, with per-field units and checks.

A field is declared with :func:`param`, which records its unit, a one-line doc and its
range. :func:`from_mapping` builds a (nested) dataclass from a parsed TOML table and
raises :class:`ConfigError` naming the dotted field and the file on an unknown key, a wrong
type or a value out of range. Nothing here knows about the control maths or the plant.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from quadmrac_offboard.common.errors import ConfigError

T = TypeVar("T")


def param(
    default: Any,
    *,
    unit: str = "",
    doc: str = "",
    gt: float | None = None,
    ge: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: tuple[Any, ...] | None = None,
    length: int | None = None,
) -> Any:
    """A dataclass field with a unit, a doc string and range checks (applied per element)."""
    meta = {
        "unit": unit,
        "doc": doc,
        "gt": gt,
        "ge": ge,
        "le": le,
        "lt": lt,
        "choices": choices,
        "length": length,
    }
    if isinstance(default, list | dict):
        raise TypeError("use a tuple (immutable) default")
    return dataclasses.field(default=default, metadata=meta)


def _check_number(value: float, meta: Mapping[str, Any], path: str, name: str) -> None:
    if not math.isfinite(value):
        raise ConfigError(path, name, f"must be finite, got {value!r}")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if meta.get("gt") is not None and not value > meta["gt"]:
        raise ConfigError(path, name, f"must be > {meta['gt']}{unit}, got {value!r}")
    if meta.get("ge") is not None and not value >= meta["ge"]:
        raise ConfigError(path, name, f"must be >= {meta['ge']}{unit}, got {value!r}")
    if meta.get("lt") is not None and not value < meta["lt"]:
        raise ConfigError(path, name, f"must be < {meta['lt']}{unit}, got {value!r}")
    if meta.get("le") is not None and not value <= meta["le"]:
        raise ConfigError(path, name, f"must be <= {meta['le']}{unit}, got {value!r}")


def _coerce(value: Any, tp: Any, meta: Mapping[str, Any], path: str, name: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, Mapping):
            raise ConfigError(path, name, f"must be a table, got {type(value).__name__}")
        return from_mapping(tp, value, path, prefix=name)
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(path, name, f"must be one of {list(allowed)}, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(path, name, f"must be an array, got {type(value).__name__}")
        args = typing.get_args(tp)
        elem = args[0]
        n = meta.get("length")
        if n is not None and len(value) != n:
            raise ConfigError(path, name, f"must have {n} elements, got {len(value)}")
        return tuple(_coerce(v, elem, meta, path, f"{name}[{i}]") for i, v in enumerate(value))
    if origin in (types.UnionType, typing.Union):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _coerce(value, members[0], meta, path, name)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, name, f"must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, name, f"must be an integer, got {value!r}")
        _check_number(float(value), meta, path, name)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(path, name, f"must be a number, got {value!r}")
        _check_number(float(value), meta, path, name)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(path, name, f"must be a string, got {value!r}")
        choices = meta.get("choices")
        if choices is not None and value not in choices:
            raise ConfigError(path, name, f"must be one of {list(choices)}, got {value!r}")
        return value
    raise TypeError(f"unsupported config type {tp!r} for {name}")


def from_mapping(cls: type[T], table: Mapping[str, Any], path: str, prefix: str = "") -> T:
    """Build dataclass ``cls`` from ``table``; unknown keys and bad values raise ConfigError."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        name = f"{prefix}.{key}" if prefix else key
        if key not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(path, name, f"unknown key (known keys here: {known})")
        kwargs[key] = _coerce(value, hints[key], fields[key].metadata, path, name)
    # Defaults are validated too, so a bad default cannot hide behind a missing key.
    for key, f in fields.items():
        if key in kwargs:
            continue
        name = f"{prefix}.{key}" if prefix else key
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            raise ConfigError(path, name, "missing required key")
        if dataclasses.is_dataclass(default):
            kwargs[key] = default
        else:
            kwargs[key] = _coerce(default, hints[key], f.metadata, "<defaults>", name)
    obj = cls(**kwargs)
    post = getattr(obj, "validate", None)
    if callable(post):
        post(path)
    return obj


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; a syntax error becomes a ConfigError naming the file."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(str(p), "<file>", "no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(p), "<syntax>", str(exc)) from None


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Deep-merge two parsed TOML tables (override wins)."""
    out: dict[str, Any] = dict(base)
    for k, v in override.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


def to_mapping(obj: Any) -> dict[str, Any]:
    """A dataclass back to plain TOML-able data (tuples as lists)."""

    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple):
            return [conv(x) for x in v]
        return v

    result = conv(obj)
    assert isinstance(result, dict)
    return result


def describe(cls: type[Any], prefix: str = "") -> list[tuple[str, str, str, str]]:
    """(key, unit, default, doc) rows for documentation of a config dataclass."""
    rows: list[tuple[str, str, str, str]] = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        name = f"{prefix}.{f.name}" if prefix else f.name
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp) and isinstance(tp, type):
            rows.extend(describe(tp, name))
            continue
        default = f.default if f.default is not dataclasses.MISSING else ""
        rows.append((name, f.metadata.get("unit", ""), repr(default), f.metadata.get("doc", "")))
    return rows
