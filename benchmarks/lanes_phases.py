"""Where a lane group's step goes: one group of the lane kernel on one thread, whole and
by phase (issue 23).

Run: python benchmarks/lanes_phases.py [--seconds 20] [--repeat 5]
     PYTHONPATH=DIR python benchmarks/lanes_phases.py --whole   (another checkout's kernel,
     e.g. ``git archive <commit> quadmrac_offboard sim_bridge configs | tar -x -C DIR``)

Whole: ``run_lane_group`` for LANES runs of bench_lanes.py's config (1 kHz, sensor noise,
seeds 0..LANES-1), CPU ns per run-step, each repeat. Phases (this tree only): each compiled
phase in a loop of 20 000 group steps on a group state left by a run (the plant with
dt = 0, so the state stays put), CPU ns per run-step: a phase alone sees warmer caches and
branch predictors than inside the step, so the phases add up to less than the whole.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numba import njit

from quadmrac_offboard.common.config import load_config
from quadmrac_offboard.experiments import lane_kernel as lk
from quadmrac_offboard.experiments.kernel import SCRATCH_SHAPE, WORK_SHAPE
from quadmrac_offboard.experiments.simulate import lane_arguments, prepare
from sim_bridge.disturbances import N_DR

if TYPE_CHECKING:
    from numba.core.dispatcher import Dispatcher

W = lk.LANES


def _group_args(seconds: float) -> tuple[Any, ...]:
    cfg = load_config().replace(
        run__dt_s=0.001, run__control_period_s=0.001, run__duration_s=seconds
    )
    ris = [prepare(cfg.replace(run__seed=s)) for s in range(W)]
    a = lane_arguments(ris, [tuple(ris[0].ctrl.axp[:, 7])], True)
    args: list[Any] = [*a[:9], a[9][0], bool(a[10][0]), a[11], a[12].copy()]
    args += [np.zeros(lk.G_SIZE), np.zeros((W, N_DR)), np.zeros(WORK_SHAPE)]
    args.append(np.zeros(SCRATCH_SHAPE))
    # lane_hot types the kernel as the function it compiles: the Dispatcher has py_func
    kernel = cast("Dispatcher[Any]", lk.run_lane_group)
    n_params = kernel.py_func.__code__.co_argcount
    if n_params > len(args):  # since the draws across lanes: counters, live mask, schedule
        args += [np.zeros(W, np.uint64), np.zeros(W, np.uint64), np.zeros(2, np.int64)]
    return tuple(args)


def whole(seconds: float, repeat: int) -> list[float]:
    """CPU ns per run-step of one group, each repeat (after a warm-up call)."""
    out = []
    steps = round(seconds / 0.001)
    for i in range(repeat + 1):
        args = _group_args(seconds)
        t0 = time.process_time()
        lk.run_lane_group(*args)
        if i:
            out.append(1e9 * (time.process_time() - t0) / (steps * W))
    return out


def phases(seconds: float) -> dict[str, float]:
    """CPU ns per run-step of each phase alone, on the state a group run left in g."""
    from quadmrac_offboard.experiments.lane_draws import draws_lanes

    args = _group_args(seconds)
    lk.run_lane_group(*args)
    g0 = args[13]
    laws = args[9]
    rngs = args[12]

    @njit
    def plant(g: np.ndarray, n: int) -> None:
        for _ in range(n):
            lk._plant_lanes(g, 0.0)

    @njit
    def control(g: np.ndarray, laws: np.ndarray, n: int) -> None:
        for _ in range(n):
            lk._control_lanes(g, laws, 0.001)

    @njit
    def sample(g: np.ndarray, n: int) -> None:
        for _ in range(n):
            lk._sample_lanes(g, True, True)
            lk._track_lanes(g)

    @njit
    def draws(g: np.ndarray, rngs: np.ndarray, n: int) -> None:
        ctr = np.zeros(W, np.uint64)
        live = np.ones(W, np.uint64)
        left = np.zeros(2, np.int64)
        for j in range(W):
            ctr[j] = rngs[j, 0]
        for k in range(n):
            draws_lanes(k, g, lk.G_NM, lk.G_DR, ctr, live, rngs, left)

    runs: dict[str, Callable[[np.ndarray, int], None]] = {
        "plant": lambda g, n: plant(g, n),
        "control": lambda g, n: control(g, laws, n),
        "scoring": lambda g, n: sample(g, n),
        "draws": lambda g, n: draws(g, rngs.copy(), n),
    }
    for f in runs.values():
        f(g0.copy(), 1)  # compile
    n = 20_000
    out = {}
    for name, f in runs.items():
        ts = []
        for _ in range(3):
            g = g0.copy()
            t0 = time.process_time()
            f(g, n)
            ts.append(1e9 * (time.process_time() - t0) / (n * W))
        out[name] = statistics.median(ts)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--whole", action="store_true", help="only the whole group (any tree)")
    a = ap.parse_args()
    ts = whole(a.seconds, a.repeat)
    print(
        f"{lk.__file__}: one group of {W} runs x {a.seconds:g} s at 1 kHz, one thread: "
        f"median {statistics.median(ts):.1f} ns per run-step (runs "
        + ", ".join(f"{t:.1f}" for t in ts)
        + ")"
    )
    if not a.whole:
        ph = phases(a.seconds)
        print("phases alone, ns per run-step: " + ", ".join(f"{k} {v:.1f}" for k, v in ph.items()))


if __name__ == "__main__":
    main()
