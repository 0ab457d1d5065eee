"""Reading tlogs as real files come: damaged, spliced, truncated.

A tlog is a sequence of records, each an 8-byte big-endian microsecond timestamp followed
by one raw MAVLink 1 or 2 frame. Real files contain junk between records, zero-filled gaps
(a logger that pre-allocated), frames with bad CRCs, message ids this dialect lacks, signed
frames, wall-clock jumps backwards and a torn last record. The reader walks the bytes
itself (one pass, frames sliced by their length fields, CRC checked once) and resynchronises
on the next plausible record after damage; everything it skips is counted under a reason
in :attr:`TlogReport.skipped`, nothing is raised. Decoding to pymavlink messages is left
to the caller (:class:`~quadmrac_offboard.common.codec.MavCodec`), frame by frame: replay
decodes only the messages it reads.
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from pymavlink.dialects.v20 import all as dialect

from quadmrac_offboard.common.codec import (
    HEADER_V1,
    HEADER_V2,
    IFLAG_SIGNED,
    SIGNATURE_LEN,
    STX_V1,
    STX_V2,
    MavCodec,
    x25,
)

TS_MIN_US = 946_684_800_000_000  # 2000-01-01: older is not a tlog timestamp
TS_MAX_US = 4_102_444_800_000_000  # 2100-01-01
_TS = struct.Struct(">Q")
# message id -> CRC_EXTRA of every message the fullest dialect knows (a superset of
# common's, with the same values: checked in tests/test_replay.py)
CRC_EXTRA: dict[int, int] = {mid: cls.crc_extra for mid, cls in dialect.mavlink_map.items()}


@dataclass
class TlogReport:
    """What a pass over a file found: counts by reason, never an exception."""

    path: str = ""
    bytes: int = 0
    records: int = 0  # frames yielded
    skipped: Counter[str] = field(default_factory=Counter)
    skipped_bytes: int = 0
    time_backwards: int = 0  # records whose timestamp is older than the previous one
    signed_unverified: int = 0  # signed frames (no key given: passed on, not verified)
    shared_timestamp: int = 0  # frames that followed another inside one record
    systems: Counter[tuple[int, int]] = field(default_factory=Counter)  # (sysid, compid)

    def as_dict(self) -> dict[str, object]:
        return {
            "path": self.path,
            "bytes": self.bytes,
            "records": self.records,
            "skipped": dict(self.skipped),
            "skipped_bytes": self.skipped_bytes,
            "time_backwards": self.time_backwards,
            "signed_unverified": self.signed_unverified,
            "shared_timestamp": self.shared_timestamp,
            "systems": {f"{s}/{c}": n for (s, c), n in sorted(self.systems.items())},
        }


class Record(NamedTuple):
    """One frame of a tlog: its timestamp and where its bytes are in the file's buffer (a
    tuple: a 10-minute log has about a million of them)."""

    t_us: int
    start: int
    end: int
    msgid: int
    sysid: int
    compid: int
    version: int


def _frame_at(buf: bytes, i: int, n: int) -> tuple[int, int, int, int, int] | str:
    """(end, msgid, sysid, compid, version) of a frame starting at buf[i], or why not."""
    stx = buf[i]
    if stx == STX_V2:
        if i + HEADER_V2 > n:
            return "truncated record at end"
        mlen = buf[i + 1]
        if buf[i + 2] & ~IFLAG_SIGNED:
            return "unknown incompat flag"
        end = i + HEADER_V2 + mlen + 2 + (SIGNATURE_LEN if buf[i + 2] & IFLAG_SIGNED else 0)
        msgid = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
        sysid, compid, hl, ver = buf[i + 5], buf[i + 6], HEADER_V2, 2
    elif stx == STX_V1:
        if i + HEADER_V1 > n:
            return "truncated record at end"
        mlen = buf[i + 1]
        end = i + HEADER_V1 + mlen + 2
        msgid, sysid, compid, hl, ver = buf[i + 5], buf[i + 3], buf[i + 4], HEADER_V1, 1
    else:
        return "no frame after timestamp"
    if end > n:
        return "truncated record at end"
    extra = CRC_EXTRA.get(msgid)
    if extra is None:
        return f"unknown message id {msgid}"
    crc = x25(bytes((extra,)), x25(buf[i + 1 : i + hl + mlen]))
    if crc != buf[i + hl + mlen] | (buf[i + hl + mlen + 1] << 8):
        return "bad CRC"
    return end, msgid, sysid, compid, ver


def _plausible(t_us: int) -> bool:
    return TS_MIN_US <= t_us <= TS_MAX_US


def iter_records(buf: bytes, report: TlogReport) -> Iterator[Record]:
    """Every good record of a tlog held in ``buf``, in file order."""
    n = len(buf)
    report.bytes = n
    i = 0
    last_t = -1
    while i + 8 < n:
        t_us = _TS.unpack_from(buf, i)[0]
        why: str
        if _plausible(t_us):
            got = _frame_at(buf, i + 8, n)
            if isinstance(got, tuple):
                end, msgid, sysid, compid, ver = got
                if t_us < last_t:
                    report.time_backwards += 1
                last_t = t_us
                if ver == 2 and buf[i + 10] & IFLAG_SIGNED:
                    report.signed_unverified += 1
                report.records += 1
                report.systems[(sysid, compid)] += 1
                yield Record(t_us, i + 8, end, msgid, sysid, compid, ver)
                # Some writers put a whole datagram in one record: further good frames
                # straight after a frame (no timestamp of their own; a plausible timestamp
                # cannot start with an STX byte) share its timestamp.
                while end < n and buf[end] in (STX_V1, STX_V2):
                    more = _frame_at(buf, end, n)
                    if not isinstance(more, tuple):
                        break
                    start = end
                    end, msgid, sysid, compid, ver = more
                    report.records += 1
                    report.shared_timestamp += 1
                    report.systems[(sysid, compid)] += 1
                    yield Record(t_us, start, end, msgid, sysid, compid, ver)
                i = end
                continue
            why = got
            if why == "truncated record at end" and _next_record(buf, i + 9, n) < 0:
                report.skipped[why] += 1
                report.skipped_bytes += n - i
                return
        else:
            why = "zero-filled gap" if buf[i : i + 8] == bytes(8) else "junk between records"
        # Damage: count it once, skip to the next position where a plausible timestamp is
        # followed by a frame with a good CRC (or, for an unknown id, a well-formed one).
        nxt = _next_record(buf, i + 1, n)
        skip_to = n if nxt < 0 else nxt
        if why.startswith("unknown message id") or why == "bad CRC":
            # The frame's own length is trustworthy when a record follows right after it.
            frame_end = _length_end(buf, i + 8, n)
            if frame_end is not None and (frame_end == n or _is_record(buf, frame_end, n)):
                skip_to = frame_end
        report.skipped[why] += 1
        report.skipped_bytes += skip_to - i
        i = skip_to
    if n - i > 0:
        report.skipped["truncated record at end"] += 1
        report.skipped_bytes += n - i


def _length_end(buf: bytes, j: int, n: int) -> int | None:
    if j >= n:
        return None
    if buf[j] == STX_V2 and j + HEADER_V2 <= n:
        sig = SIGNATURE_LEN if buf[j + 2] & IFLAG_SIGNED else 0
        e = j + HEADER_V2 + buf[j + 1] + 2 + sig
    elif buf[j] == STX_V1 and j + HEADER_V1 <= n:
        e = j + HEADER_V1 + buf[j + 1] + 2
    else:
        return None
    return e if e <= n else None


def _is_record(buf: bytes, i: int, n: int) -> bool:
    if i + 8 >= n:
        return False
    return _plausible(_TS.unpack_from(buf, i)[0]) and isinstance(_frame_at(buf, i + 8, n), tuple)


def _is_boundary(buf: bytes, i: int, n: int, depth: int = 3) -> bool:
    """A record starts at i: a plausible timestamp, then a good frame, or a frame-shaped one
    (bad CRC, unknown id) that ends at the end of the file or where a good record starts.
    So damage is reported record by record, not swallowed by the run before it."""
    if _is_record(buf, i, n):
        return True
    if i + 8 >= n or not _plausible(_TS.unpack_from(buf, i)[0]):
        return False
    e = _length_end(buf, i + 8, n)
    if e is None:
        return False
    # Damaged records come in runs: follow the chain a few records deep.
    return e == n or _is_record(buf, e, n) or (depth > 0 and _is_boundary(buf, e, n, depth - 1))


def _next_record(buf: bytes, start: int, n: int) -> int:
    """The first position >= start where a record begins (see _is_boundary), or -1."""
    j = start + 8  # candidate STX positions; the record starts 8 bytes earlier
    while True:
        a = buf.find(b"\xfd", j)
        b = buf.find(b"\xfe", j)
        cands = [c for c in (a, b) if c >= 0]
        if not cands:
            return -1
        c = min(cands)
        if c - 8 >= start and _is_boundary(buf, c - 8, n):
            return c - 8
        j = c + 1


class Records:
    """A tlog's good records: one int64 row each (logs/tlog_scan.py's SC_* columns), read
    as :class:`Record` tuples; ``of(ids)`` picks one set of message ids without building a
    tuple for every other record (a PX4 log's dozen streams, of which replay reads few)."""

    def __init__(self, table: np.ndarray) -> None:
        self.table = table

    @classmethod
    def from_list(cls, recs: list[Record]) -> Records:
        return cls(np.array(recs, dtype=np.int64).reshape(-1, 7))

    def __len__(self) -> int:
        return len(self.table)

    def __iter__(self) -> Iterator[Record]:
        return (Record(*row) for row in self.table.tolist())

    def __getitem__(self, i: int) -> Record:
        return Record(*self.table[i].tolist())

    def of(self, ids: frozenset[int] | set[int] | None) -> list[Record]:
        """The records whose message id is in ``ids`` (all when None), in file order."""
        t = self.table if ids is None else self.table[np.isin(self.table[:, 3], list(ids))]
        return [Record(*row) for row in t.tolist()]

    def fields(self, buf: bytes, msg_cls: Any) -> tuple[np.ndarray, np.ndarray]:
        """(records, payloads) of every frame of one message class: the records' rows
        and a structured array of its fields in wire order, decoded in one pass."""
        from quadmrac_offboard.logs.tlog_scan import copy_payloads

        rows = self.table[self.table[:, 3] == msg_cls.id]
        dtype = wire_dtype(msg_cls)
        raw = np.zeros((len(rows), dtype.itemsize), dtype=np.uint8)
        data = np.frombuffer(buf, dtype=np.uint8)
        copy_payloads(data, np.ascontiguousarray(rows[:, 1]), np.ascontiguousarray(rows[:, 6]), raw)
        return rows, raw.view(dtype).reshape(-1)


_NP_TYPES = {
    "I": "<u4",
    "i": "<i4",
    "H": "<u2",
    "h": "<i2",
    "B": "u1",
    "b": "i1",
    "Q": "<u8",
    "q": "<i8",
    "f": "<f4",
    "d": "<f8",
    "c": "S1",
}


def wire_dtype(msg_cls: Any) -> np.dtype[Any]:
    """A numpy dtype of a pymavlink message class's payload, fields in wire order."""
    import re

    parts = re.findall(r"(\d*)([a-zA-Z])", msg_cls.unpacker.format[1:])
    fields: list[tuple[Any, ...]] = []
    for name, (count, code) in zip(msg_cls.ordered_fieldnames, parts, strict=True):
        n = int(count) if count else 1
        if code == "s":
            fields.append((name, f"S{n}"))
        elif n > 1:
            fields.append((name, _NP_TYPES[code], (n,)))
        else:
            fields.append((name, _NP_TYPES[code]))
    return np.dtype(fields)


def read_tlog(path: str | Path) -> tuple[bytes, Records, TlogReport]:
    """The file's bytes, its good records and the report of what was skipped: a clean file
    through the compiled pass (logs/tlog_scan.py), anything else through the careful
    reader above."""
    buf = Path(path).read_bytes()
    fast = _scan(buf, str(path))
    if fast is not None:
        return buf, fast[0], fast[1]
    report = TlogReport(path=str(path))
    return buf, Records.from_list(list(iter_records(buf, report))), report


_EXTRA_TABLE: np.ndarray | None = None


def _scan(buf: bytes, path: str) -> tuple[Records, TlogReport] | None:
    global _EXTRA_TABLE
    from quadmrac_offboard.logs.tlog_scan import N_SC, scan_records

    if _EXTRA_TABLE is None:
        _EXTRA_TABLE = np.full(max(CRC_EXTRA) + 1, -1, dtype=np.int64)
        for mid, extra in CRC_EXTRA.items():
            _EXTRA_TABLE[mid] = extra
    data = np.frombuffer(buf, dtype=np.uint8)
    out = np.empty((len(buf) // 16 + 1, N_SC), dtype=np.int64)
    n, signed, backwards, ok = scan_records(data, _EXTRA_TABLE, TS_MIN_US, TS_MAX_US, out)
    if not ok:
        return None
    recs = Records(out[:n].copy())
    report = TlogReport(path=path, bytes=len(buf), records=n)
    report.signed_unverified = int(signed)
    report.time_backwards = int(backwards)
    ids, counts = np.unique(recs.table[:, 4] * 256 + recs.table[:, 5], return_counts=True)
    report.systems.update(
        {(int(i) >> 8, int(i) & 0xFF): int(c) for i, c in zip(ids, counts, strict=True)}
    )
    return recs, report


def messages(
    buf: bytes, recs: Records, wanted: frozenset[int] | None = None
) -> Iterator[tuple[Record, Any]]:
    """(record, decoded message) for the records whose id is in ``wanted`` (all if None),
    decoded by the flight's codec; a frame it cannot decode is left out (the reader has
    checked every CRC already, so that is a payload pymavlink rejects)."""
    codec = MavCodec(255, 190)  # decodes only: its ids are never sent
    for r in recs.of(wanted):
        f = codec.decode_frame(buf[r.start : r.end], crc_checked=True)
        if f is not None:
            yield r, f.msg
