"""In-memory MAVLink wiring for tests: frames go through real packing and decoding."""

from __future__ import annotations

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
