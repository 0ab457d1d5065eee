"""Flight logs (PX4 ULog, ArduPilot DataFlash) read into one in-memory shape.

    from quadmrac_offboard.logs import read_log
    log = read_log("flight.ulg")          # or .bin; the format is told by the bytes
    for s in log.sessions:                # continuous stretches of the log's clock
        s.t_s, s.roll, s.p, s.z_m, s.sp_roll, s.armed, s.modes

Self-contained: this package imports nothing else of quadmrac_offboard (numpy, pyulog and
pymavlink only), so that it can be tested and reused on its own.
"""

from __future__ import annotations

from pathlib import Path

from quadmrac_offboard.logs.dataflash import read_dataflash
from quadmrac_offboard.logs.detect import LogFormatError, detect_format, first_bytes
from quadmrac_offboard.logs.flightlog import FlightLog, Session, TopicStats, VehicleInfo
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
    "read_ulog",
]


def read_log(path: str | Path, gap_s: float = 1.0) -> FlightLog:
    """Read a ULog or DataFlash file, whichever its first bytes say it is.

    A tlog raises :class:`LogFormatError` pointing to the replay's own tlog reader
    (``quadmrac_offboard.logs.tlog_reader``), as does a file of no known format.
    """
    kind = detect_format(path)
    if kind == "ulog":
        return read_ulog(path, gap_s)
    if kind == "dataflash":
        return read_dataflash(path, gap_s)
    with Path(path).open("rb") as f:
        head = f.read(16)
    if kind == "tlog":
        raise LogFormatError(
            f"{path}: is a tlog; it is read by quadmrac_offboard.logs.tlog_reader "
            f"(first bytes: {first_bytes(head)})"
        )
    # A damaged log may have lost its magic to a zero-filled block: both readers take a
    # zero-filled start as damage (and raise on anything else). DataFlash messages all
    # start A3 95, so a run of those after the zeros tells which it was.
    with Path(path).open("rb") as f:
        start = f.read(65536)
    if start.lstrip(b"\x00").count(b"\xa3\x95") >= 8:
        return read_dataflash(path, gap_s)
    return read_ulog(path, gap_s)
