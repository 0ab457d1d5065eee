"""Speed of the control core and the batch simulator, side by side with a naive loop.

Run: python benchmarks/bench_core.py  (writes nothing; paste into docs/performance.md)
Compares in one process: a naive per-step NumPy loop of the same closed loop (1 kHz), the
compiled single run (50 s at 1 kHz), a 1000-run parallel batch, the online step per call,
and the whole `quadmrac reproduce`. Medians of repeated runs.
"""

from __future__ import annotations

import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

import numpy as np

from quadmrac_offboard.common.config import ExperimentConfig, load_config
from quadmrac_offboard.control.build import build_controller
from quadmrac_offboard.control.controller import MracController
from quadmrac_offboard.experiments.simulate import simulate, simulate_batch


def naive_loop(cfg: ExperimentConfig, seconds: float) -> float:
    """The model written plainly: per-step NumPy arrays, Python control flow, RK4."""
    v = build_controller(cfg.plant, cfg.reference, cfg.mrac, cfg.altitude)
    p = cfg.plant
    lam = np.array([p.arm_m / p.jx_kgm2, p.arm_m / p.jy_kgm2, 1 / p.jz_kgm2])
    kx = np.array([d.kx for d in v.designs])
    kr = np.array([d.kr for d in v.designs])
    pb = np.array([d.pb for d in v.designs])
    am = v.designs[0].am
    bm = v.designs[0].bm
    gamma = np.array(cfg.mrac.gamma)
    sigma = cfg.mrac.sigma
    rng = np.random.default_rng(1)
    dt = 0.001
    x = np.zeros(8)
    xm = np.zeros((3, 2))
    th = np.zeros(3)

    def f(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        d = np.zeros(8)
        d[0], d[2], d[4], d[6] = x[1], x[3], x[5], x[7]
        d[1] = (p.jy_kgm2 - p.jz_kgm2) / p.jx_kgm2 * x[3] * x[5] + lam[0] * u[1]
        d[3] = (p.jz_kgm2 - p.jx_kgm2) / p.jy_kgm2 * x[1] * x[5] + lam[1] * u[2]
        d[5] = (p.jx_kgm2 - p.jy_kgm2) / p.jz_kgm2 * x[1] * x[3] + lam[2] * u[3]
        d[7] = -p.g_mps2 + math.cos(x[0]) * math.cos(x[2]) * u[0] / p.mass_kg
        return d

    t0 = time.perf_counter()
    for k in range(int(seconds / dt)):
        t = k * dt
        meas = x + np.concatenate([rng.normal(0, 0.06, 6) * [1, 0, 1, 0, 1, 0], [0, 0]])
        r = np.array([0.15 * np.sign(math.sin(2 * math.pi * t / 40)), 0.15, 0.0])
        xi = meas[:6].reshape(3, 2)
        phi = np.array([meas[3] * meas[5], meas[1] * meas[5], meas[1] * meas[3]])
        e = xi - xm
        epb = np.sum(e * pb, axis=1)
        u = np.zeros(4)
        u[1:] = np.sum(kx * xi, axis=1) + kr * r - th * phi
        u[0] = p.mass_kg * (p.g_mps2 + 4 * (1 - meas[6]) - 3 * meas[7])
        th = th + dt * gamma * (phi * epb - sigma * np.abs(epb) * th)
        xm = xm + dt * (xm @ am.T + np.outer(r, bm))
        k1 = f(x, u)
        k2 = f(x + dt / 2 * k1, u)
        k3 = f(x + dt / 2 * k2, u)
        k4 = f(x + dt * k3, u)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return time.perf_counter() - t0


def med(fn: Callable[[], object], n: int) -> float:
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main() -> None:
    cfg = load_config().replace(run__dt_s=0.001, run__control_period_s=0.001)
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}"
    )
    simulate(cfg, record=False)  # warm-up (JIT cache load)
    naive_s = min(naive_loop(cfg, 2.0) for _ in range(3)) * 25  # 2 s measured, scaled to 50 s
    single = med(lambda: simulate(cfg, record=False), 15)
    print(
        f"naive NumPy loop, 50 s at 1 kHz : {naive_s * 1e3:9.1f} ms  "
        f"({50 / naive_s:8.1f}x real time)"
    )
    print(
        f"compiled single run, 50 s 1 kHz : {single * 1e3:9.1f} ms  ({50 / single:8.1f}x real time)"
        f"  speed-up {naive_s / single:.0f}x"
    )
    batch_cfgs = [cfg.replace(run__seed=s) for s in range(1000)]
    simulate_batch(batch_cfgs[:4])
    b = med(lambda: simulate_batch(batch_cfgs), 3)
    print(f"batch 1000 runs x 50 s (1 kHz)  : {b:9.2f} s   ({1000 * 50 / b:8.0f} sim-s per wall-s)")
    # the same without the true-state norms (kernel.TM_TRUTH), as a sweep may run it
    b = med(lambda: simulate_batch(batch_cfgs, truth=False), 3)
    print(f"  the same, truth=False         : {b:9.2f} s   ({1000 * 50 / b:8.0f} sim-s per wall-s)")
    c = MracController(build_controller(cfg.plant, cfg.reference, cfg.mrac, cfg.altitude))
    meas = np.array([0.01, 0.1, 0.02, -0.1, 0.0, 0.05, 0.5, 0.0])
    cmd = np.array([0.1, 0.0, 0.0, 1.0])
    c.step(meas, cmd, 0.004)
    per = []
    for _ in range(20000):
        t0 = time.perf_counter_ns()
        c.step(meas, cmd, 0.004)
        per.append(time.perf_counter_ns() - t0)
    print(
        f"online step per call (Python)   : {statistics.median(per) / 1e3:9.2f} us median, "
        f"p99 {np.percentile(per, 99) / 1e3:.2f} us"
    )
    with tempfile.TemporaryDirectory() as d:
        ts = []
        for _ in range(3):
            start = time.perf_counter()
            subprocess.run(
                [sys.executable, "-m", "quadmrac_offboard.cli", "reproduce", "--out", d, "--quiet"],
                check=True,
                capture_output=True,
            )
            ts.append(time.perf_counter() - start)
    print(f"quadmrac reproduce (with figs)  : {statistics.median(ts):9.2f} s (process, warm cache)")


if __name__ == "__main__":
    main()
