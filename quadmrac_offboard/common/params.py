"""A parameter table served over MAVLink's parameter protocol, as PX4 serves its own: the
simulated vehicle's (PX4's names) and the controller's (the MRAC's Γ, σ and law).

Names are at most 16 characters; INT32 values travel bytewise in the float field (PX4's
``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``), REAL32 values as floats.

PX4's own server (src/modules/mavlink/mavlink_parameters.cpp) ends a PARAM_REQUEST_LIST with
``_HASH_CHECK`` (INT32, index 0xFFFF on the wire, a CRC32 over the parameter set: QGC's
cache key) and answers an unknown name with nothing at all; ``ParamServer(px4=True)`` does
both. The controller's table keeps the default (no hash, a STATUSTEXT for an unknown name).
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

INT32 = 6  # MAV_PARAM_TYPE_INT32
REAL32 = 9  # MAV_PARAM_TYPE_REAL32
HASH_CHECK = "_HASH_CHECK"
HASH_INDEX = 0xFFFF  # PX4 sends index -1; PARAM_VALUE.param_index is a uint16
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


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
        return int_bits(int(p.value))
    return float(p.value)


def int_bits(v: int) -> float:
    """The float whose four bytes are the INT32 ``v`` (clamped to INT32's range, so no
    value a table holds can fail to pack)."""
    v = min(max(int(v), INT32_MIN), INT32_MAX)
    return float(struct.unpack("<f", struct.pack("<i", v))[0])


def decode_value(ptype: int, raw: float) -> float:
    """The value a PARAM_SET float carries for a parameter of type ``ptype``."""
    if ptype == INT32:
        return float(struct.unpack("<i", struct.pack("<f", raw))[0])
    return float(raw)


class ParamTable:
    """Ordered parameters with types, ranges and a change hook."""

    def __init__(
        self,
        on_change: Callable[[str, float], None] | None = None,
        check: Callable[[str, float], str | None] | None = None,
    ) -> None:
        self._by_name: dict[str, Param] = {}
        self._order: list[str] = []
        self.on_change = on_change
        self.check = check  # a cross-parameter rule: why (name, value) is refused, or None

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

    def hash(self) -> int:
        """CRC32 over every name, type and value, as a signed INT32 (PX4's
        ``param_hash_check`` folds the same into one 32-bit word)."""
        crc = 0
        for p in self.all():
            crc = zlib.crc32(p.name.encode(), crc)
            crc = zlib.crc32(struct.pack("<Bf", p.ptype, encode_value(p)), crc)
        return crc - (1 << 32) if crc >= 1 << 31 else crc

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
        if self.check is not None and (why := self.check(name, v)) is not None:
            return why
        p.value = v
        if self.on_change is not None:
            self.on_change(name, v)
        return None


def param_id(m: Any) -> str:
    pid = m.param_id
    return pid.decode(errors="replace") if isinstance(pid, bytes) else str(pid)


def printable(text: str) -> str:
    return "".join(c if c.isprintable() else "?" for c in text)[:16]


@dataclass
class ParamReply:
    """What answering one parameter-protocol message produced."""

    messages: list[Any]
    reject: str | None = None  # a counted reason, when the request was refused
    statustext: str | None = None  # a warning for the operator


class ParamServer:
    """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET against a table; no I/O."""

    def __init__(self, table: ParamTable, mav: Any, px4: bool = False) -> None:
        self.table = table
        self.mav = mav
        self.px4 = px4  # _HASH_CHECK, and silence for unknown names (PX4's server)

    def hash_msg(self) -> Any:
        return self.mav.param_value_encode(
            HASH_CHECK.encode(), int_bits(self.table.hash()), INT32, len(self.table), HASH_INDEX
        )

    def _unknown(self, pid: str) -> ParamReply:
        if self.px4:  # PX4 logs a warning on its console only: the client times out
            return ParamReply([], "unknown parameter")
        return ParamReply([], "unknown parameter", f"param {printable(pid)} unknown")

    def value_msg(self, name: str) -> Any:
        p = self.table.get(name)
        return self.mav.param_value_encode(
            name.encode(), encode_value(p), p.ptype, len(self.table), self.table.index(name)
        )

    def request_list(self) -> ParamReply:
        msgs = [self.value_msg(p.name) for p in self.table.all()]
        if self.px4:
            msgs.append(self.hash_msg())
        return ParamReply(msgs)

    def request_read(self, m: Any) -> ParamReply:
        pid = param_id(m)
        if m.param_index >= 0:
            p = self.table.at(int(m.param_index))
            if p is None:
                return ParamReply([], "param index out of range")
            pid = p.name
        if self.px4 and pid == HASH_CHECK:
            return ParamReply([self.hash_msg()])
        if pid not in self.table:
            return self._unknown(pid)
        return ParamReply([self.value_msg(pid)])

    def set(self, m: Any) -> ParamReply:
        pid = param_id(m)
        if pid not in self.table:
            return self._unknown(pid)
        why = self.table.set(pid, int(m.param_type), float(m.param_value))
        # The value now held is echoed, changed or not: that is how a GCS learns the outcome.
        reply = ParamReply([self.value_msg(pid)])
        if why is not None:
            reply.reject, reply.statustext = "param set refused", why
        return reply
