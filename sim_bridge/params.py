"""The vehicle's parameter table, as PX4 serves it over the parameter protocol.

Names are at most 16 characters; INT32 values travel bytewise in the float field (PX4's
``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``), REAL32 values as floats.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

INT32 = 6  # MAV_PARAM_TYPE_INT32
REAL32 = 9  # MAV_PARAM_TYPE_REAL32


@dataclass
class Param:
    name: str
    ptype: int
    value: float
    lo: float
    hi: float
    doc: str
    readonly: bool = False


def encode_value(p: Param) -> float:
    """The float that carries p's value in PARAM_VALUE."""
    if p.ptype == INT32:
        return float(struct.unpack("<f", struct.pack("<i", int(p.value)))[0])
    return float(p.value)


def decode_value(ptype: int, raw: float) -> float:
    """The value a PARAM_SET float carries for a parameter of type ``ptype``."""
    if ptype == INT32:
        return float(struct.unpack("<i", struct.pack("<f", raw))[0])
    return float(raw)


class ParamTable:
    """Ordered parameters with types, ranges and a change hook."""

    def __init__(self, on_change: Callable[[str, float], None] | None = None) -> None:
        self._by_name: dict[str, Param] = {}
        self._order: list[str] = []
        self.on_change = on_change

    def add(
        self,
        name: str,
        ptype: int,
        value: float,
        lo: float,
        hi: float,
        doc: str,
        readonly: bool = False,
    ) -> None:
        if len(name) > 16:
            raise ValueError(f"parameter name {name!r} is longer than 16 characters")
        self._by_name[name] = Param(name, ptype, value, lo, hi, doc, readonly)
        self._order.append(name)

    def __len__(self) -> int:
        return len(self._order)

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    def get(self, name: str) -> Param:
        return self._by_name[name]

    def value(self, name: str) -> float:
        return self._by_name[name].value

    def index(self, name: str) -> int:
        return self._order.index(name)

    def at(self, index: int) -> Param | None:
        return self._by_name[self._order[index]] if 0 <= index < len(self._order) else None

    def all(self) -> list[Param]:
        return [self._by_name[n] for n in self._order]

    def set(self, name: str, ptype: int, raw: float) -> str | None:
        """Apply a PARAM_SET; None on success, else why it was refused (value unchanged)."""
        p = self._by_name.get(name)
        if p is None:
            return f"unknown parameter {name}"
        if p.readonly:
            return f"{name} is read-only"
        if ptype != p.ptype:
            return f"{name}: type {ptype} sent, parameter is type {p.ptype}"
        v = decode_value(ptype, raw)
        if not math.isfinite(v):
            return f"{name}: value is not finite"
        if not p.lo <= v <= p.hi:
            return f"{name}: {v:g} outside [{p.lo:g}, {p.hi:g}]"
        p.value = v
        if self.on_change is not None:
            self.on_change(name, v)
        return None
