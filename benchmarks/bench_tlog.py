"""Reading the attitude stream of a tlog: ours against pymavlink's own loop, side by side.

    python benchmarks/bench_tlog.py [FILE.tlog]

Without a file, flies `quadmrac demo` (50 s) and uses its vehicle.tlog. Each reader runs
5 times, alternating; medians are printed. pymavlink: `mavutil.mavlink_connection(file)`
and `recv_match(type="ATTITUDE")` until the end, keeping (time_boot_ms, roll, pitch, yaw).
Ours: `read_tlog(file)` (every record framed and CRC-checked, compiled for a clean file)
and `Records.fields(buf, ATTITUDE)` (the payloads of one message type as a structured
array, one pass); and, for reference, the same records decoded one by one into pymavlink
messages by the flight's codec (`messages(..)`).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20.common import MAVLink_attitude_message

from quadmrac_offboard.logs.tlog_reader import TlogReport, messages, read_tlog


def pymavlink_attitude(path: Path) -> int:
    log = mavutil.mavlink_connection(str(path))
    n = 0
    while (m := log.recv_match(type="ATTITUDE")) is not None:
        _ = (m.time_boot_ms, m.roll, m.pitch, m.yaw)
        n += 1
    return n


def our_attitude(path: Path) -> tuple[int, TlogReport]:
    buf, recs, rep = read_tlog(path)
    _, att = recs.fields(buf, MAVLink_attitude_message)
    _ = (att["time_boot_ms"], att["roll"], att["pitch"], att["yaw"])
    return len(att), rep


def our_attitude_messages(path: Path) -> int:
    buf, recs, _ = read_tlog(path)
    return sum(1 for _ in messages(buf, recs, frozenset({30})))


def main() -> None:
    if len(sys.argv) > 1:
        path = Path(sys.argv[1])
    else:
        out = Path(tempfile.mkdtemp())
        subprocess.run(
            [sys.executable, "-m", "quadmrac_offboard.cli", "demo", "--out", str(out)]
            + ["--quiet", "--no-compare"],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        path = out / "vehicle.tlog"
    ours, theirs, one_by_one = [], [], []
    n_ours = n_theirs = 0
    for _ in range(5):
        t = time.perf_counter()
        our_attitude_messages(path)
        one_by_one.append(time.perf_counter() - t)
        t = time.perf_counter()
        n_theirs = pymavlink_attitude(path)
        theirs.append(time.perf_counter() - t)
        t = time.perf_counter()
        n_ours, rep = our_attitude(path)
        ours.append(time.perf_counter() - t)
    assert n_ours == n_theirs, (n_ours, n_theirs)
    mo, mt = statistics.median(ours), statistics.median(theirs)
    print(f"{path}: {rep.records} records, {n_ours} ATTITUDE")
    print(f"pymavlink recv_match loop: {mt:.3f} s = {n_theirs / mt:,.0f} ATTITUDE/s")
    print(f"read_tlog + Records.fields: {mo:.3f} s = {n_ours / mo:,.0f} ATTITUDE/s")
    mm = statistics.median(one_by_one)
    print(f"read_tlog + messages():     {mm:.3f} s = {n_ours / mm:,.0f} ATTITUDE/s")
    print(f"ratio: {mt / mo:.1f}x")


if __name__ == "__main__":
    main()
