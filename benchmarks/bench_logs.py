"""Reading and replaying a 10-minute PX4 log, side by side with pyulog reading it alone.

    python benchmarks/bench_logs.py [FILE.ulg]

Without a file, writes one (tests/log_writers.py) to a temporary directory: 600 s of
vehicle_attitude, vehicle_angular_velocity, vehicle_attitude_setpoint and
vehicle_rates_setpoint at 250 Hz, vehicle_local_position at 50 Hz and vehicle_status at
2 Hz (631 k messages). Each reader runs 5 times, alternating; medians are printed.
pyulog alone: ``ULog(path, TOPICS)`` (the topic list read_ulog gives it). read_ulog: the
same pyulog read plus the framing pass (damage, topic census), the conversions and the
sessions (zero-order holds at every attitude instant). replay: ``read_any`` +
``replay_log`` (demo.toml's controller through every attitude sample, scored and traced),
what ``quadmrac replay`` computes. The whole command (``run_replay``: that, plus the
70 MB trace CSV, the summary and three plots) is timed last, 3 runs.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from pyulog import ULog

from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.logs.ulog import TOPICS, read_ulog
from quadmrac_offboard.replay import read_any, replay_log, run_replay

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
    cfg = load_config(bundled_config_path("demo.toml"))
    replay_log(cfg, read_any(path))  # compile the kernels once, outside the timing
    ours, theirs, replays = [], [], []
    for _ in range(RUNS):
        t = time.perf_counter()
        u = ULog(str(path), list(TOPICS))
        theirs.append(time.perf_counter() - t)
        t = time.perf_counter()
        log = read_ulog(path)
        ours.append(time.perf_counter() - t)
        t = time.perf_counter()
        res = replay_log(cfg, read_any(path))
        replays.append(time.perf_counter() - t)
    n_att = len(u.get_dataset("vehicle_attitude").data["timestamp"])
    n_msgs = sum(ts.count for ts in log.topics.values())
    print(
        f"{path}: {n_msgs:,} data messages, {n_att:,} vehicle_attitude, "
        f"{len(log.sessions)} session(s), {log.duration_s:.0f} s, damage {log.damage}; "
        f"replayed {res.summary['samples']:,} samples"
    )

    def line(name: str, xs: list[float]) -> float:
        m = statistics.median(xs)
        runs = ", ".join(f"{x:.3f}" for x in xs)
        print(f"{name:<34} {m:.3f} s (median of {len(xs)}: {runs})")
        return m

    mt = line("pyulog ULog(path, topics):", theirs)
    mo = line("read_ulog:", ours)
    mr = line("replay (read_any + replay_log):", replays)
    with tempfile.TemporaryDirectory() as out:
        full = []
        for _ in range(3):
            t = time.perf_counter()
            run_replay(cfg, str(path), Path(out), None, False)
            full.append(time.perf_counter() - t)
    mf = line("quadmrac replay (CSV, plots too):", full)
    print(f"read_ulog / pyulog: {mo / mt:.2f}; replay / pyulog: {mr / mt:.2f}; ")
    print(f"the whole command / pyulog: {mf / mt:.2f}")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
