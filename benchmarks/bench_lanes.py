"""The batch across SIMD lanes against the scalar batch, side by side (issue 23).

Run: python benchmarks/bench_lanes.py [--runs 1000] [--seconds 50] [--repeat 3]
(writes nothing; paste into docs/performance.md). In one process, alternating: the
1000-run batch of bench_core.py (the default config at 1 kHz, seeds 0..999) through the
scalar kernel (simulate_batch) and through the lane kernel (simulate_batch(lanes=True)),
medians of --repeat runs each, simulated s per wall s and their ratio; then the largest
difference of the two over the metrics (relative to each metric's scale, as
tests/test_lane_kernel.py measures it).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numba

from quadmrac_offboard.common.config import load_config
from quadmrac_offboard.experiments.lane_check import max_scaled_difference
from quadmrac_offboard.experiments.lane_kernel import LANES
from quadmrac_offboard.experiments.simulate import simulate_batch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--seconds", type=float, default=50.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    cfg = load_config().replace(
        run__dt_s=0.001, run__control_period_s=0.001, run__duration_s=a.seconds
    )
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}, numba {numba.__version__}, "
        f"{numba.config.NUMBA_NUM_THREADS} threads, LANES = {LANES}"  # type: ignore[attr-defined]
    )
    cfgs = [cfg.replace(run__seed=s) for s in range(a.runs)]
    simulate_batch(cfgs[:8])  # warm-up (JIT cache load)
    simulate_batch(cfgs[:8], lanes=True)
    times: dict[bool, list[float]] = {False: [], True: []}
    cpu: dict[bool, list[float]] = {False: [], True: []}
    results = {}
    print(f"load average at the start: {os.getloadavg()[0]:.2f}")
    for _ in range(a.repeat):
        for lanes in (False, True):
            t0 = time.perf_counter()
            c0 = time.process_time()
            results[lanes] = simulate_batch(cfgs, lanes=lanes)
            times[lanes].append(time.perf_counter() - t0)
            cpu[lanes].append(time.process_time() - c0)
    sim_s = a.runs * a.seconds
    med = {k: statistics.median(v) for k, v in times.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
    for lanes, name in ((False, "scalar kernel"), (True, "lane kernel  ")):
        ts = ", ".join(f"{t:.2f}" for t in times[lanes])
        print(
            f"{name} {a.runs} runs x {a.seconds:g} s at 1 kHz: median {med[lanes]:6.2f} s "
            f"({sim_s / med[lanes]:8.0f} sim-s per wall-s; runs {ts} s); "
            f"{med_cpu[lanes]:6.2f} CPU-s ({sim_s / med_cpu[lanes]:7.0f} sim-s per CPU-s)"
        )
    print(
        f"ratio (scalar / lane): {med[False] / med[True]:.2f}x wall, "
        f"{med_cpu[False] / med_cpu[True]:.2f}x CPU"
    )
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")
    worst, where = max_scaled_difference(results[False], results[True])
    print(f"largest difference over the metrics: {worst:.2e} of scale ({where})")


if __name__ == "__main__":
    main()
