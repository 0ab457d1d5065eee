"""Fault injection costs, side by side in one run:

    python benchmarks/bench_faults.py

1. The link pipeline per datagram: a clean pipe, then every stage configured at once
   (loss, bursts, delay + jitter, reordering, duplication, corruption, bandwidth, an
   outage), 250 Hz traffic of 100-byte datagrams; push + pop per datagram, median of 5.
2. A virtual-clock flight (`quadmrac faults report`'s cell): 20 s of the fault-suite flight,
   clean and under burst loss, against real time; median of 3.
"""

from __future__ import annotations

import statistics
import time

from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.common.fault_profile import load_profile, profile_from_table
from quadmrac_offboard.faults.link import FaultPipe
from quadmrac_offboard.faults.virtual_flight import fly_virtual

N = 100_000


def pipe_cost(table: dict[str, object]) -> float:
    spec = profile_from_table({"down": table}, "<bench>").down
    runs = []
    for _ in range(5):
        pipe = FaultPipe(spec, 1, "down")
        data = bytes(100)
        t0 = time.perf_counter()
        for i in range(N):
            t = i * 0.004
            pipe.push(t, data)
            pipe.pop_due(t)
        runs.append((time.perf_counter() - t0) / N)
    return statistics.median(runs)


def flight_speed(name: str) -> float:
    cfg = load_config(bundled_config_path("fault_matrix.toml"))
    prof = load_profile(bundled_config_path("faults") / f"{name}.toml")
    fly_virtual(cfg, prof, 1.0)  # compile and load caches
    runs = []
    for _ in range(3):
        t0 = time.perf_counter()
        fly_virtual(cfg, prof, 20.0)
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs)


def main() -> None:
    clean = pipe_cost({})
    full = pipe_cost(
        {
            "loss": 0.05,
            "gilbert_elliott": {"p": 0.01, "r": 0.2, "loss_bad": 0.8, "loss_good": 0.001},
            "delay_s": 0.01,
            "jitter_s": 0.002,
            "reorder": 0.02,
            "duplicate": 0.02,
            "corrupt": 0.02,
            "bandwidth_bps": 1e6,
            "outages": [{"start_s": 100.0, "duration_s": 2.0}],
        }
    )
    print(
        f"link pipeline per datagram: clean {clean * 1e6:.2f} µs, all stages "
        f"{full * 1e6:.2f} µs ({full / clean:.1f}x); at 500 datagrams/s (both ways at "
        f"250 Hz) all stages cost {full * 500 * 100:.2f} % of one core"
    )
    for name in ("clean", "burst_loss"):
        wall = flight_speed(name)
        print(
            f"virtual flight {name}: 20 s of flight (+ about 3 s set-up and landing) in "
            f"{wall:.2f} s wall = {20.0 / wall:.1f}x real time"
        )


if __name__ == "__main__":
    main()
