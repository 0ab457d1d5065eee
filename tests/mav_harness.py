"""In-memory MAVLink wiring for tests: frames go through real packing and decoding."""

from __future__ import annotations

import copy
from typing import Any

from quadmrac_offboard.common.codec import Frame, MavCodec


class Client:
    """A MAVLink peer that packs messages as a ground station or companion would."""

    def __init__(self, sysid: int = 255, compid: int = 190) -> None:
        self.codec = MavCodec(sysid, compid)
        self.rx = MavCodec(sysid, compid)

    @property
    def mav(self) -> Any:
        return self.codec.mav

    def frame(self, msg: Any) -> Frame:
        """``msg`` as the vehicle would decode it off the wire."""
        f = self.rx.feed(self.codec.pack(msg))
        assert len(f) == 1, self.rx.rejects
        return f[0]


def decode_all(msgs: list[Any], sysid: int = 1, compid: int = 1) -> list[Frame]:
    tx, rx = MavCodec(sysid, compid), MavCodec(255, 190)
    return rx.feed(b"".join(tx.pack(m) for m in msgs))


def tlog_frames(raw: bytes) -> list[tuple[int, bytes]]:
    """(stamp µs, frame) per record of a tlog whose records are one MAVLink 2 frame each
    (what both programs write)."""
    out: list[tuple[int, bytes]] = []
    i = 0
    while i < len(raw):
        ts = int.from_bytes(raw[i : i + 8], "big")
        i += 8
        n = 10 + raw[i + 1] + 2 + (13 if raw[i + 2] & 1 else 0)
        out.append((ts, raw[i : i + n]))
        i += n
    return out


def with_fields(msg: Any, **fields: Any) -> Any:
    """A copy of ``msg`` with ``fields`` changed: a pymavlink message or a light one (the
    codec's named tuples, which the vehicle builds its per-period streams as)."""
    if isinstance(msg, tuple):
        return msg._replace(**fields)  # type: ignore[attr-defined]
    out = copy.copy(msg)
    for name, value in fields.items():
        setattr(out, name, value)
    return out
