"""Field paths of a sweep spec, and how a value is set at one.

A path names one field in one of four spaces:

- a config field: ``section.field`` of :class:`ExperimentConfig` (``mrac.sigma``,
  ``sensor.angle_std_rad``); an element of a tuple field: ``mrac.gamma[0]``; a number given
  for a whole tuple field is set on every element (``mrac.gamma = 3000``);
- ``uncertainty.NAME``: how the true vehicle differs from the nominal one
  (:mod:`quadmrac_offboard.sweep.uncertainty`);
- ``faults.PATH``: a fault-profile field (``faults.link.loss`` sets both directions,
  ``faults.up.delay_s`` one; ``faults.seed``; ``faults.sensor.faults`` a whole list of
  tables); ``faults.profile`` picks the base profile (a file or a bundled name);
- ``tag.NAME``: a label stored with the point and nothing else (a report's row level).

A trailing ``*`` multiplies instead of setting: ``mrac.gamma* = 0.1`` is Γ/10 on every
axis, ``plant.jx_kgm2* = 1.2`` a 20 % heavier design inertia. Paths are checked against
the dataclasses' types when the spec is read, so a typo fails before anything runs.
"""

from __future__ import annotations

import dataclasses
import functools
import re
import typing
from dataclasses import dataclass
from typing import Any

from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.errors import ConfigError
from quadmrac_offboard.common.fault_profile import FaultProfile, LinkFaults
from quadmrac_offboard.sweep.uncertainty import Uncertainty

SPACES = ("config", "uncertainty", "faults", "tag")
CONFIG_SECTIONS = tuple(f.name for f in dataclasses.fields(ExperimentConfig))
_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")
_INDEX = re.compile(r"\[(\d+)\]")

Key = str | int


@dataclass(frozen=True)
class FieldPath:
    """One parsed path: its text (the dataset's column name), space, keys, and whether the
    value multiplies (``*``) instead of replacing."""

    text: str
    space: str
    keys: tuple[Key, ...]
    scale: bool

    @property
    def is_profile_choice(self) -> bool:
        return self.space == "faults" and self.keys == ("profile",)


@functools.cache
def _hints(cls: type[Any]) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _leaf_type(root: type[Any], keys: tuple[Key, ...]) -> Any:
    """The type at ``keys`` below dataclass ``root``; KeyError(message) if there is none."""
    tp: Any = root
    for k in keys:
        if isinstance(k, int):
            if typing.get_origin(tp) is not tuple:
                raise KeyError(f"[{k}]: not an array")
            tp = typing.get_args(tp)[0]
            continue
        if not (dataclasses.is_dataclass(tp) and isinstance(tp, type)):
            raise KeyError(f"{k!r}: not a table")
        hints = _hints(tp)
        if k not in hints:
            raise KeyError(f"no field {k!r} (known here: {', '.join(sorted(hints))})")
        tp = hints[k]
    return tp


def _numeric(tp: Any) -> bool:
    if tp in (int, float):
        return True
    if typing.get_origin(tp) is tuple:
        return all(a in (int, float) for a in typing.get_args(tp) if a is not Ellipsis)
    return False


def parse_field(text: str, spec: str, where: str) -> FieldPath:
    """Parse and check a path; a ConfigError names ``spec`` and ``where`` (the table key)."""
    raw = text.strip()
    scale = raw.endswith("*")
    body = raw[:-1] if scale else raw
    keys: list[Key] = []
    for part in body.split("."):
        m = _PART.fullmatch(part)
        if m is None:
            raise ConfigError(
                spec, where, f"{text!r} is not a field path (section.field, field[i], field*)"
            )
        keys.append(m.group(1))
        keys += [int(i) for i in _INDEX.findall(m.group(2))]
    head = keys[0]
    root: Any
    if head in CONFIG_SECTIONS:
        space, rest, root = "config", tuple(keys), ExperimentConfig
    elif head in ("uncertainty", "faults", "tag"):
        space, rest = str(head), tuple(keys[1:])
        root = {"uncertainty": Uncertainty, "faults": FaultProfile, "tag": object}[space]
    else:
        raise ConfigError(
            spec,
            where,
            f"unknown field {text!r}: a path starts with a config section "
            f"({', '.join(CONFIG_SECTIONS)}), uncertainty, faults or tag",
        )
    if not rest or (space == "config" and len(rest) < 2):
        raise ConfigError(spec, where, f"{text!r} names a whole section, not a field")
    if space == "tag":
        if len(rest) != 1 or scale:
            raise ConfigError(spec, where, f"{text!r}: a tag is tag.NAME (no index, no '*')")
        return FieldPath(raw, space, rest, scale)
    if space == "faults" and rest[0] == "profile":
        if len(rest) != 1 or scale:
            raise ConfigError(spec, where, f"{text!r}: faults.profile takes a profile name")
        return FieldPath(raw, space, rest, scale)
    check = rest
    if space == "faults" and rest[0] == "link":
        root, check = LinkFaults, rest[1:]
        if not check:
            raise ConfigError(spec, where, f"{text!r} names a whole section, not a field")
    try:
        leaf = _leaf_type(root, check)
    except KeyError as exc:
        raise ConfigError(spec, where, f"unknown field {text!r}: {exc.args[0]}") from None
    if dataclasses.is_dataclass(leaf):
        raise ConfigError(spec, where, f"{text!r} names a table; name one of its fields")
    if scale and not _numeric(leaf):
        raise ConfigError(spec, where, f"{text!r}: '*' multiplies a number or array of numbers")
    return FieldPath(raw, space, rest, scale)


def _scaled(current: Any, factor: Any, field: FieldPath) -> Any:
    if isinstance(factor, bool) or not isinstance(factor, int | float):
        raise ValueError(f"{field.text}: a '*' factor must be a number, got {factor!r}")
    if isinstance(current, list):
        return [x * factor for x in current]
    return current * factor


def set_value(mapping: dict[str, Any], keys: tuple[Key, ...], value: Any, field: FieldPath) -> None:
    """Set (or multiply, for a ``*`` path) the value at ``keys`` in a plain mapping (lists
    for tuples); ValueError naming the field when the path does not exist there."""
    node: Any = mapping
    for i, k in enumerate(keys[:-1]):
        try:
            node = node[k]
        except (KeyError, IndexError, TypeError):
            at = "".join(f"[{x}]" if isinstance(x, int) else f".{x}" for x in keys[: i + 1])
            raise ValueError(f"{field.text}: nothing at {at.lstrip('.')} here") from None
    last = keys[-1]
    try:
        current = node[last]
    except (KeyError, IndexError, TypeError):
        raise ValueError(f"{field.text}: index out of range or no such key here") from None
    if field.scale:
        node[last] = _scaled(current, value, field)
    elif (
        isinstance(current, list)
        and isinstance(value, int | float)
        and not isinstance(value, bool)
        and current
    ):
        node[last] = [value] * len(current)  # one number for every element of a tuple field
    else:
        node[last] = value
