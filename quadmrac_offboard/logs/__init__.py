"""Flight logs (PX4 ULog, ArduPilot DataFlash, MAVLink tlogs) read into one in-memory shape.

    from quadmrac_offboard.logs import read_log
    log = read_log("flight.ulg")          # or .bin, .tlog; the format is told by the bytes
    for s in log.sessions:                # continuous stretches of the log's clock
        s.t_s, s.roll, s.p, s.z_m, s.sp_roll, s.armed, s.modes

Beside numpy, pyulog and pymavlink this package imports only ``quadmrac_offboard.common``
(the tlog side: the MAVLink framing constants and PX4's heartbeat questions, which the
flight asks the same way), so that it can be tested and reused on its own.
"""

from __future__ import annotations

from pathlib import Path

from quadmrac_offboard.logs.dataflash import read_dataflash
from quadmrac_offboard.logs.detect import LogFormatError, detect_format
from quadmrac_offboard.logs.flightlog import FlightLog, Session, TopicStats, VehicleInfo
from quadmrac_offboard.logs.tlog import read_tlog_log
from quadmrac_offboard.logs.ulog import read_ulog

__all__ = [
    "FlightLog",
    "LogFormatError",
    "Session",
    "TopicStats",
    "VehicleInfo",
    "detect_format",
    "read_dataflash",
    "read_log",
    "read_tlog_log",
    "read_ulog",
]


def read_log(path: str | Path, gap_s: float = 1.0, sysid: int | None = None) -> FlightLog:
    """Read a ULog, DataFlash or tlog file, whichever its first bytes say it is.

    ``sysid`` picks the vehicle of a tlog (which may hold several systems); the other
    formats are one vehicle's own log. A file of no known format raises
    :class:`LogFormatError` naming it and its first bytes.
    """
    kind = detect_format(path)
    if kind == "ulog":
        return read_ulog(path, gap_s)
    if kind == "dataflash":
        return read_dataflash(path, gap_s)
    if kind == "tlog":
        return read_tlog_log(path, sysid, gap_s)
    # A damaged log may have lost its magic to a zero-filled block: both readers take a
    # zero-filled start as damage (and raise on anything else). DataFlash messages all
    # start A3 95, so a run of those after the zeros tells which it was; a tlog is told by
    # records that chain after them (its reader counts the zeros as a gap).
    with Path(path).open("rb") as f:
        start = f.read(65536)
    rest = start.lstrip(b"\x00")
    if rest.count(b"\xa3\x95") >= 8:
        return read_dataflash(path, gap_s)
    if len(rest) < len(start) and _tlog_after_zeros(rest):
        return read_tlog_log(path, sysid, gap_s)
    return read_ulog(path, gap_s)


def _tlog_after_zeros(rest: bytes) -> bool:
    from quadmrac_offboard.logs.detect import detect_bytes
    from quadmrac_offboard.logs.tlog_reader import _next_record

    j = _next_record(rest, 0, len(rest))
    return j >= 0 and detect_bytes(rest[j : j + 4096], len(rest) - j) == "tlog"
