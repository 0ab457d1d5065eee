"""tlog files: each record is an 8-byte big-endian microsecond timestamp followed by the
raw bytes of one MAVLink frame (or datagram), as MAVProxy, QGroundControl and pymavlink
write and read them."""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path
from typing import BinaryIO

_TS = struct.Struct(">Q")


class TlogWriter:
    """Appends records and flushes each one to the OS, so a crash loses at most the last."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: BinaryIO | None = self.path.open("wb", buffering=0)
        self.records = 0

    def write(self, data: bytes, t_us: int | None = None) -> None:
        if self._fh is None:
            return
        ts = int(time.time() * 1e6) if t_us is None else t_us
        self._fh.write(_TS.pack(ts) + data)  # unbuffered: one write() per record
        self.records += 1

    def close(self) -> None:
        if self._fh is not None:
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
