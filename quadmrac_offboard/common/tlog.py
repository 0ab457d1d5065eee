"""tlog files: each record is an 8-byte big-endian microsecond timestamp followed by the
raw bytes of one MAVLink frame (or datagram), as MAVProxy, QGroundControl and pymavlink
write and read them.

The stamps are what those tools take for the flight's time (durations, message rates,
``replay --stream``'s pacing). By default they are the wall clock. A writer given a
``clock`` stamps by it instead: :class:`AnchoredClock` puts a simulated clock, or a
vehicle's time since boot, on the wall clock's scale, so a lockstep flight that ran 55 s
of simulated time in 16 s of wall time shows as 55 s; the wall time is in
:meth:`TlogWriter.describe`.
"""

from __future__ import annotations

import os
import struct
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

from quadmrac_offboard.common.codec import split_frames

_TS = struct.Struct(">Q")


def wall_us() -> int:
    """The wall clock in µs since 1970 (a tlog stamp)."""
    return time.time_ns() // 1000


class AnchoredClock:
    """Stamps on another clock: the wall time when ``source`` first gives a time, plus
    that clock's advance since. ``source()`` returns seconds (a simulated clock, a
    vehicle's time since boot) or None while it is not known yet; until then the stamps are
    the wall clock's. They never go back: if the source restarts (a reboot), counting goes
    on from the last stamp."""

    def __init__(self, source: Callable[[], float | None], name: str) -> None:
        self.source = source
        self.name = name
        self._base_us: int | None = None
        self._last_src_us = 0
        self._last_us = 0

    def __call__(self) -> int:
        t = self.source()
        if t is None:
            stamp = wall_us()
        else:
            t_us = round(t * 1e6)
            if self._base_us is None:
                self._base_us = wall_us() - t_us
            elif t_us < self._last_src_us:  # the clock restarted: go on from the last stamp
                self._base_us = self._last_us - t_us
            self._last_src_us = t_us
            stamp = self._base_us + t_us
        self._last_us = max(stamp, self._last_us)
        return self._last_us


class TlogWriter:
    """Appends records and flushes each one to the OS, so a crash loses at most the last
    (between :meth:`hold` and :meth:`release`, the records of one input: a controller
    writes what it received and what it answered with one ``write()``, not four).

    ``clock`` (µs since 1970) stamps the records whose time is not given; default: the
    wall clock."""

    def __init__(self, path: str | Path, clock: Callable[[], int] | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: BinaryIO | None = self.path.open("wb", buffering=0)
        self.records = 0
        self.clock = clock or wall_us
        self._first: tuple[int, int] | None = None  # (stamp, wall) of the first record
        self._last = (0, 0)
        self._held: list[bytes] | None = None  # records waiting for release()

    def write(self, data: bytes, t_us: int | None = None) -> None:
        if self._fh is None:
            return
        ts = self.clock() if t_us is None else t_us
        if self._held is not None:
            self._held.append(_TS.pack(ts) + data)
        else:
            self._fh.write(_TS.pack(ts) + data)  # unbuffered: one write() per record
        self.records += 1
        self._last = (ts, wall_us())
        if self._first is None:
            self._first = self._last

    def describe(self) -> dict[str, Any]:
        """For a run's report: the file, its records, what its stamps are, and the span
        of the stamps beside the wall time the run took."""
        first = self._first or (0, 0)
        name = getattr(self.clock, "name", None)
        return {
            "path": str(self.path),
            "records": self.records,
            "stamps": "wall clock" if self.clock is wall_us else f"wall clock at start + {name}",
            "stamp_span_s": (self._last[0] - first[0]) / 1e6,
            "wall_start_us": first[1],
            "wall_s": (self._last[1] - first[1]) / 1e6,
        }

    def write_datagram(
        self,
        data: bytes,
        t_us: int | None = None,
        spans: list[tuple[int, int]] | None = None,
    ) -> None:
        """One record per frame, as tlog readers expect: they parse one frame after each
        timestamp. Bytes that are not frame-shaped (junk, a truncated tail) are left out:
        a record of them desynchronises pymavlink's reader for the rest of the file. The
        receiver counts them in its report instead. A frame with a bad CRC is kept.
        ``spans``: the frames' (start, end), when the caller has split the datagram."""
        ts = self.clock() if t_us is None else t_us
        if self._fh is None:
            return
        stamp = _TS.pack(ts)
        recs = [
            stamp + data[a:b]
            for a, b in (split_frames(data, Counter()) if spans is None else spans)
        ]
        if not recs:
            return
        if self._held is not None:
            self._held.extend(recs)
        else:
            self._fh.write(b"".join(recs))  # one write() per datagram
        self.records += len(recs)
        self._last = (ts, wall_us())
        if self._first is None:
            self._first = self._last

    def hold(self) -> None:
        """Keep the records written from now on until :meth:`release` (the same bytes,
        stamped as they are written; one system call for all of them)."""
        if self._held is None:
            self._held = []

    def release(self) -> None:
        held, self._held = self._held, None
        if held and self._fh is not None:
            self._fh.write(b"".join(held))

    def close(self) -> None:
        self.release()
        if self._fh is not None:
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
