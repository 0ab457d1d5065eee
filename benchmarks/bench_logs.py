"""Reading a 10-minute PX4 log: ``read_ulog`` against pyulog alone, side by side.

    python benchmarks/bench_logs.py [FILE.ulg]

Without a file, writes one (tests/log_writers.py) to a temporary directory: 600 s of
vehicle_attitude, vehicle_angular_velocity, vehicle_attitude_setpoint and
vehicle_rates_setpoint at 250 Hz, vehicle_local_position at 50 Hz and vehicle_status at
2 Hz (631 k messages). Each reader runs 5 times, alternating; medians are printed.
pyulog alone: ``ULog(path, TOPICS)`` (the topic list read_ulog gives it). read_ulog: the
same pyulog read plus the framing pass (damage, topic census), the conversions and the
sessions (zero-order holds at every attitude instant).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from pyulog import ULog

from quadmrac_offboard.logs.ulog import TOPICS, read_ulog

REPO = Path(__file__).resolve().parent.parent
RUNS = 5
SECONDS = 600
ATT_HZ, POS_HZ, STATUS_HZ = 250, 50, 2


def write_flight(path: Path) -> Path:
    """A 10-minute flight (seeded) through the tests' ULog writer."""
    sys.path.insert(0, str(REPO))  # tests/ is not installed: the writer lives there
    from tests import log_writers as w

    rng = np.random.default_rng(0)
    n = SECONDS * ATT_HZ
    t = 10_000_000 + np.arange(n, dtype=np.int64) * (1_000_000 // ATT_HZ)
    s = np.arange(n) / ATT_HZ
    q = w.euler_to_quat(0.3 * np.sin(s), 0.2 * np.cos(0.7 * s), np.sin(0.05 * s) * 3)
    t_pos = t[:: ATT_HZ // POS_HZ]
    t_st = t[:: ATT_HZ // STATUS_HZ]
    topics = [
        w.vehicle_attitude(t, q),
        w.vehicle_angular_velocity(t + 500, rng.normal(0, 0.3, (n, 3))),
        w.vehicle_local_position(t_pos + 200, -np.sin(t_pos * 1e-7), np.zeros(t_pos.size)),
        w.vehicle_attitude_setpoint(t + 100, q, np.full(n, -0.55)),
        w.vehicle_rates_setpoint(t + 300, *rng.normal(0, 0.5, (3, n))),
        w.vehicle_status(t_st, 14, 2),
    ]
    w.write_ulog(path, topics, params={"MAV_TYPE": 2}, sync_every=1000)
    return path


def main() -> None:
    tmp = None
    if len(sys.argv) > 1:
        path = Path(sys.argv[1])
    else:
        tmp = tempfile.TemporaryDirectory()
        t = time.perf_counter()
        path = write_flight(Path(tmp.name) / "flight.ulg")
        print(f"wrote {path.stat().st_size / 1e6:.1f} MB in {time.perf_counter() - t:.2f} s")
    ours, theirs = [], []
    for _ in range(RUNS):
        t = time.perf_counter()
        u = ULog(str(path), list(TOPICS))
        theirs.append(time.perf_counter() - t)
        t = time.perf_counter()
        log = read_ulog(path)
        ours.append(time.perf_counter() - t)
    n_att = len(u.get_dataset("vehicle_attitude").data["timestamp"])
    n_msgs = sum(ts.count for ts in log.topics.values())
    mo, mt = statistics.median(ours), statistics.median(theirs)
    print(
        f"{path}: {n_msgs:,} data messages, {n_att:,} vehicle_attitude, "
        f"{len(log.sessions)} session(s), {log.duration_s:.0f} s, damage {log.damage}"
    )
    print(
        f"pyulog ULog(path, topics): {mt:.3f} s (median of {RUNS}: "
        + ", ".join(f"{x:.3f}" for x in theirs)
        + ")"
    )
    print(
        f"read_ulog:                 {mo:.3f} s (median of {RUNS}: "
        + ", ".join(f"{x:.3f}" for x in ours)
        + ")"
    )
    print(f"read_ulog / pyulog: {mo / mt:.2f}")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
