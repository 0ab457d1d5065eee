"""tlog files: each record is an 8-byte big-endian microsecond timestamp followed by the
raw bytes of one MAVLink frame (or datagram), as MAVProxy, QGroundControl and pymavlink
write and read them."""

from __future__ import annotations

import os
import struct
import time
from collections import Counter
from pathlib import Path
from typing import BinaryIO

from quadmrac_offboard.common.codec import split_frames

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

    def write_datagram(self, data: bytes, t_us: int | None = None) -> None:
        """One record per frame, as tlog readers expect: they parse one frame after each
        timestamp. Bytes that are not frame-shaped (junk, a truncated tail) are left out:
        a record of them desynchronises pymavlink's reader for the rest of the file. The
        receiver counts them in its report instead. A frame with a bad CRC is kept."""
        ts = int(time.time() * 1e6) if t_us is None else t_us
        for start, end in split_frames(data, Counter()):
            self.write(data[start:end], ts)

    def close(self) -> None:
        if self._fh is not None:
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
