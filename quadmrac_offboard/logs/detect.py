"""Which kind of log a file is, from its first bytes (never from its name).

- ULog (PX4): the 7-byte magic ``b"ULog" 01 12 35``.
- DataFlash (ArduPilot ``.bin``): a message head ``A3 95`` then type 128, the FMT message
  every such log starts with.
- tlog (MAVLink telemetry log): records of an 8-byte big-endian microsecond Unix
  timestamp and one MAVLink frame (STX ``FD`` or ``FE``); the first few records must have
  plausible timestamps and chain by the frames' own length fields, which random bytes
  almost never do.
"""

from __future__ import annotations

from pathlib import Path

ULOG_MAGIC = b"ULog\x01\x12\x35"
DATAFLASH_HEAD = b"\xa3\x95\x80"
_STX_V1, _STX_V2 = 0xFE, 0xFD
_TLOG_RECORDS_CHECKED = 3
_HEAD_BYTES = 4096  # enough for three records of the longest MAVLink 2 frames
# a tlog record's timestamp is Unix time in µs: 2000-01-01 .. 2100-01-01
_TS_MIN_US = 946_684_800_000_000
_TS_MAX_US = 4_102_444_800_000_000


class LogFormatError(ValueError):
    """A file is not a log the called reader can read; the message names the file and
    what its first bytes are."""


def first_bytes(head: bytes, n: int = 16) -> str:
    """The first ``n`` bytes as hex, for an error message."""
    return head[:n].hex(" ") if head else "(empty file)"


def _tlog_frame_len(head: bytes, pos: int) -> int | None:
    """Length of the MAVLink frame at ``pos`` (after a record's timestamp), or None."""
    if pos + 3 > len(head):
        return None
    stx, plen = head[pos], head[pos + 1]
    if stx == _STX_V1:
        return 6 + plen + 2
    if stx == _STX_V2:
        signed = head[pos + 2] & 0x01
        return 10 + plen + 2 + (13 if signed else 0)
    return None


def _looks_like_tlog(head: bytes, file_size: int) -> bool:
    pos, seen = 0, 0
    while seen < _TLOG_RECORDS_CHECKED:
        if pos == file_size and seen > 0:
            return True  # a short file whose records chain exactly to its end
        if pos + 8 > len(head):
            return False
        ts = int.from_bytes(head[pos : pos + 8], "big")
        frame = _tlog_frame_len(head, pos + 8)
        if frame is None or not _TS_MIN_US <= ts <= _TS_MAX_US:
            return False
        pos += 8 + frame
        seen += 1
        if pos > file_size:
            return False
        if pos >= len(head) and pos < file_size:
            return True  # chained beyond what was read: good enough
    return True


def detect_bytes(head: bytes, file_size: int) -> str:
    """``"ulog"``, ``"dataflash"``, ``"tlog"`` or ``"unknown"`` from a file's head."""
    if head.startswith(ULOG_MAGIC):
        return "ulog"
    if head.startswith(DATAFLASH_HEAD):
        return "dataflash"
    if len(head) >= 11 and _looks_like_tlog(head, file_size):
        return "tlog"
    return "unknown"


def detect_format(path: str | Path) -> str:
    """The format of the file at ``path`` from its magic bytes, whatever its name:
    ``"ulog"``, ``"dataflash"``, ``"tlog"`` or ``"unknown"``."""
    p = Path(path)
    with p.open("rb") as f:
        head = f.read(_HEAD_BYTES)
    return detect_bytes(head, p.stat().st_size)


def wrong_format(path: str | Path, head: bytes, expected: str, found: str) -> LogFormatError:
    """The one-line error a reader raises for a file that is not its format."""
    what = {"ulog": "a ULog", "dataflash": "a DataFlash log", "tlog": "a tlog"}
    if found == "unknown":
        return LogFormatError(
            f"{path}: not a ULog, DataFlash or tlog file (first bytes: {first_bytes(head)})"
        )
    return LogFormatError(
        f"{path}: is {what[found]}, not {what[expected]} (first bytes: {first_bytes(head)})"
    )
