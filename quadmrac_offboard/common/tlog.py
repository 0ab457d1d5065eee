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

import contextlib
import logging
import os
import struct
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from quadmrac_offboard.common.codec import split_frames
from quadmrac_offboard.common.jit import entry_for, hot

_TS = struct.Struct(">Q")
_UNCOUNTED: Counter[str] = Counter()  # what is not a frame: the receiver counts it
LOG = logging.getLogger(__name__)


def wall_us() -> int:
    """The wall clock in µs since 1970 (a tlog stamp)."""
    return time.time_ns() // 1000


# The anchored clock's state (int64 µs): whether the source has given a time yet, the
# wall time at the source's zero, the source's last time and the last stamp given.
K_ANCHORED, K_BASE_US, K_LAST_SRC_US, K_LAST_US = range(4)


@hot
def anchored_stamp(st: np.ndarray, t_us: int, wall: int) -> int:
    """The stamp for the source's time ``t_us`` (``wall``: the wall clock, read only the
    first time). Compiled: the controller's in-flight path stamps its records with it."""
    if st[K_ANCHORED] == 0:
        st[K_BASE_US] = wall - t_us
        st[K_ANCHORED] = 1
    elif t_us < st[K_LAST_SRC_US]:  # the clock restarted: go on from the last stamp
        st[K_BASE_US] = st[K_LAST_US] - t_us
    st[K_LAST_SRC_US] = t_us
    stamp = st[K_BASE_US] + t_us
    if stamp > st[K_LAST_US]:
        st[K_LAST_US] = stamp
    return int(st[K_LAST_US])


@hot
def put_record(tl: np.ndarray, at: int, stamp: int, src: bytes | np.ndarray, a: int, b: int) -> int:
    """One record at ``tl[at]``: the 8-byte big-endian stamp, then ``src[a:b]``; the
    offset after it. Compiled: the in-flight paths write their records with it."""
    for k in range(8):
        tl[at + k] = (stamp >> (56 - 8 * k)) & 0xFF
    at += 8
    for k in range(a, b):
        tl[at] = src[k]
        at += 1
    return at


class AnchoredClock:
    """Stamps on another clock: the wall time when ``source`` first gives a time, plus
    that clock's advance since. ``source()`` returns seconds (a simulated clock, a
    vehicle's time since boot) or None while it is not known yet; until then the stamps are
    the wall clock's. They never go back: if the source restarts (a reboot), counting goes
    on from the last stamp. The state is an array (:attr:`st`, slots K_*), which the
    controller's in-flight path advances with the same compiled call."""

    def __init__(self, source: Callable[[], float | None], name: str) -> None:
        self.source = source
        self.name = name
        self.st = np.zeros(4, dtype=np.int64)
        self._stamp = entry_for(anchored_stamp, (self.st, 0, 0))

    def __call__(self) -> int:
        t = self.source()
        st = self.st
        if t is None:
            stamp = wall_us()
            if stamp > st[K_LAST_US]:
                st[K_LAST_US] = stamp
            return int(st[K_LAST_US])
        return int(self._stamp(st, round(t * 1e6), 0 if st[K_ANCHORED] else wall_us()))


FLUSH_S = 0.1  # records are handed to the OS at least this often (wall clock)
FLUSH_BYTES = 1 << 16  # ... or when this much is waiting


class TlogWriter:
    """Appends records, handed to the OS in blocks: when FLUSH_S of wall time has passed
    since the last block or FLUSH_BYTES are waiting, and at :meth:`close`. A crash loses
    at most the records of the last FLUSH_S it wrote (a ``write()`` per record cost the
    1 kHz loops more than the control step itself: about a fifth of the lockstep
    period on both sides).

    ``clock`` (µs since 1970) stamps the records whose time is not given; default: the
    wall clock."""

    def __init__(self, path: str | Path, clock: Callable[[], int] | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: BinaryIO | None = self.path.open("wb", buffering=0)
        self.records = 0
        self.clock = clock or wall_us
        # (stamp, monotonic s) of the first and the last record; the wall clock (µs) at the
        # first
        self._first: tuple[int, float] | None = None
        self._last: tuple[int, float] = (0, 0.0)
        self._first_wall_us = 0
        self._buf = bytearray()  # records not yet handed to the OS
        self._flush_at = time.monotonic() + FLUSH_S
        self._held = False  # between hold() and release(): no flush
        self._buffered = 0  # records in _buf
        # A failed write (a full disk): the tlog stops there, the flight does not.
        self.error: str | None = None
        self.records_lost = 0

    def _wrote(self, n: int, ts: int) -> None:
        """``n`` records stamped up to ``ts`` are in the buffer."""
        self.records += n
        self._buffered += n
        now = time.monotonic()
        self._last = (ts, now)
        if self._first is None:
            self._first = self._last
            self._first_wall_us = wall_us()
        if not self._held:
            self._flush_if_due(now)

    def _flush_if_due(self, now: float) -> None:
        if len(self._buf) >= FLUSH_BYTES or now >= self._flush_at:
            self.flush()

    def flush(self) -> None:
        """Hand the waiting records to the OS (one ``write()``, more if it writes part).
        If the OS refuses them (a full disk, a lost mount), the tlog ends with a warning
        and its ``error``: a program in flight must not stop over its log."""
        buf = self._buf
        if buf and self._fh is not None:
            try:
                done = 0
                while done < len(buf):
                    n = self._fh.write(buf if done == 0 else buf[done:])
                    if not n:
                        raise OSError("the file took no bytes")
                    done += n
            except OSError as exc:
                self._fail(exc)
            buf.clear()
            self._buffered = 0
        self._flush_at = time.monotonic() + FLUSH_S

    def _fail(self, exc: OSError) -> None:
        self.error = f"{self.path}: {exc.strerror or exc}"
        self.records_lost = self._buffered
        self.records -= self._buffered
        LOG.warning("tlog %s: no more records are written", self.error)
        fh, self._fh = self._fh, None
        if fh is not None:
            with contextlib.suppress(OSError):  # the file is given up on either way
                fh.close()

    def write(self, data: bytes, t_us: int | None = None) -> None:
        if self._fh is None:
            return
        ts = self.clock() if t_us is None else t_us
        self._buf += _TS.pack(ts)
        self._buf += data
        self._wrote(1, ts)

    def describe(self) -> dict[str, Any]:
        """For a run's report: the file, its records, what its stamps are, and the span
        of the stamps beside the wall time the run took."""
        first = self._first or (0, 0.0)
        name = getattr(self.clock, "name", None)
        return {
            "path": str(self.path),
            "records": self.records,
            "stamps": "wall clock" if self.clock is wall_us else f"wall clock at start + {name}",
            "stamp_span_s": (self._last[0] - first[0]) / 1e6,
            "wall_start_us": self._first_wall_us,
            "wall_s": self._last[1] - first[1],
            "error": self.error,
            "records_lost": self.records_lost,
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
        buf = self._buf
        n = 0
        for a, b in split_frames(data, _UNCOUNTED) if spans is None else spans:
            buf += stamp
            buf += data[a:b]
            n += 1
        if n:
            self._wrote(n, ts)

    def append_records(self, records: memoryview, n: int, last_ts: int) -> None:
        """``n`` whole records (stamp and frame each, the last stamped ``last_ts``): what
        the controller's in-flight path wrote for a datagram and its answer
        (offboard/period_kernel.py), as write_datagram() and write() would have."""
        if self._fh is None or not n:
            return
        self._buf += records
        self._wrote(n, last_ts)

    def hold(self) -> None:
        """No block goes to the OS until :meth:`release` (the records of one input and
        the answers to it stay together)."""
        self._held = True

    def release(self) -> None:
        self._held = False
        self._flush_if_due(time.monotonic())

    def close(self) -> None:
        self._held = False
        self.flush()
        if self._fh is not None:
            try:
                os.fsync(self._fh.fileno())
            except OSError as exc:
                self._fail(exc)
                return
            self._fh.close()
            self._fh = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
