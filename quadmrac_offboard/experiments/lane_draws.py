"""The random draws of a lane group, lane by lane in one loop (issue 23).

Each run keeps its own generator (:mod:`sim_bridge.rng`: a splitmix64 counter), so the
LANES counters of a group advance side by side, in one contiguous row: one 64-bit output
per lane per draw and the ziggurat's fast path (a table look-up and one compare: 98.8 %
of draws) in one loop over the lanes. A lane whose draw is rejected is a bit of a mask,
and finishes that draw in scalar code, continuing its own stream exactly as
:func:`sim_bridge.rng.normal` would (:func:`sim_bridge.rng.normal_from`). So every lane
draws the same numbers, in the same order, as the scalar kernel's
:func:`sim_bridge.stepping.draws_at` does for that run: equal to the bit, not within a
tolerance.

LLVM does not put the mixer in SIMD registers (AVX2 has no 64-bit multiply; written as
32-bit halves, it recombines them into scalar ``imulq``): the loop runs unrolled, scalar.
What this saves against per-run ``draws_at`` is the glue: one schedule per group as
countdowns instead of two divisions per run and step, no copy of the draws into the
group's rows, no writes of rows without noise (docs/performance.md, "Batch across lanes").

This path needs the group's noise models to agree in their structure (the same hold
periods, the same channels with a non-zero deviation): :func:`uniform_noise` tells; the
deviations themselves may differ per lane. Otherwise the lane kernel draws per run.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np
from numba import njit, uint64

from quadmrac_offboard.common.jit import OPTIONS, hot
from sim_bridge.disturbances import (
    DR_NOISE,
    DR_ZETA,
    N_NM,
    NM_SENS_HOLD,
    NM_SENS_STD,
    NM_ZETA_HOLD,
    NM_ZETA_MAX,
    NM_ZETA_STD,
)
from sim_bridge.rng import _GOLDEN, _ZIG_RATIO, _ZIG_X, layer_and_u, mix, normal_from

# Runs per lane group: two AVX2 registers of float64 per quantity, so each loop of the
# lane kernel has two independent dependency chains (its step is a long chain). 4 lanes
# measured 143 ns per run-step against 8's 110 (one thread; LANES = 4 in a copy of the
# tree, timed as benchmarks/lanes_phases.py --whole does).
LANES = 8

# Inlined into the lane kernel (so its row offsets are constants), numpy's error model
# as the kernel's (lane_kernel.lane_hot).
_draw_jit = njit(**OPTIONS, error_model="numpy", inline="always")
F = TypeVar("F", bound=Callable[..., Any])


def _draw(fn: F) -> F:
    """Compile an inlined draw function (typed for mypy as the function it wraps)."""
    return cast(F, _draw_jit(fn))


@hot
def uniform_noise(nm: np.ndarray) -> bool:
    """Whether the noise models ``nm`` (LANES, N_NM) share their structure: the hold
    periods, ζmax's sign and which deviations are zero."""
    for j in range(1, nm.shape[0]):
        for q in (NM_ZETA_HOLD, NM_SENS_HOLD):
            if nm[j, q] != nm[0, q]:
                return False
        if (nm[j, NM_ZETA_MAX] > 0.0) != (nm[0, NM_ZETA_MAX] > 0.0):
            return False
        for q in range(N_NM):
            std = (NM_ZETA_STD <= q < NM_ZETA_STD + 6) or (NM_SENS_STD <= q < NM_SENS_STD + 8)
            if std and (nm[j, q] > 0.0) != (nm[0, q] > 0.0):
                return False
    return True


@_draw
def _normal_lanes(
    g: np.ndarray, out: int, std: int, ctr: np.ndarray, live: np.ndarray, rngs: np.ndarray
) -> None:
    """Row ``out`` of g = row ``std`` · N(0, 1), lane j from its own generator, for the
    lanes with live[j] = 1 (the others neither draw nor change). ``ctr`` (uint64, one per
    lane) holds the lanes' counters (rngs[j, 0], kept apart so the loop reads them
    contiguously); ``rngs`` the generator rows, for a rejected draw's scalar end."""
    W = LANES
    zx = _ZIG_X
    zr = _ZIG_RATIO
    # A dead lane adds 0 to its counter (and keeps its row); the lanes whose draw the
    # core rectangle rejects are bits of ``rejected``, finished below (1.2 % of draws).
    rejected = 0
    for j in range(W):
        c = ctr[j] + _GOLDEN * live[j]
        ctr[j] = c
        i, u = layer_and_u(mix(c))
        o = out * W + j
        dead = live[j] == uint64(0)
        g[o] = g[o] if dead else g[std * W + j] * (u * zx[i])
        rejected |= (0 if dead or abs(u) < zr[i] else 1) << j
    if rejected == 0:
        return
    for j in range(W):
        if rejected & (1 << j):
            s = rngs[j]
            s[0] = ctr[j]
            g[out * W + j] = g[std * W + j] * normal_from(s, mix(ctr[j]))
            ctr[j] = s[0]


@_draw
def _sensor_lanes(
    g: np.ndarray, nm: int, dr: int, ctr: np.ndarray, live: np.ndarray, rngs: np.ndarray
) -> None:
    """disturbances.draw_sensor_noise for every lane (a channel without noise keeps
    its row at 0)."""
    W = LANES
    for q in range(8):
        if g[(nm + NM_SENS_STD + q) * W] > 0.0:
            _normal_lanes(g, dr + DR_NOISE + q, nm + NM_SENS_STD + q, ctr, live, rngs)


@_draw
def _zeta_lanes(
    g: np.ndarray, nm: int, dr: int, ctr: np.ndarray, live: np.ndarray, rngs: np.ndarray
) -> None:
    """disturbances.draw_zeta for every lane: each axis's angle row, then its rate row,
    scaled back onto ‖ζi‖ ≤ ζmax (a select: the same product where it clips)."""
    W = LANES
    for i in range(3):
        drawn = False
        for r in range(2):
            q = 2 * i + r
            if g[(nm + NM_ZETA_STD + q) * W] > 0.0:
                _normal_lanes(g, dr + DR_ZETA + q, nm + NM_ZETA_STD + q, ctr, live, rngs)
                drawn = True
        if not drawn:
            continue  # ζi = 0: nothing to clip
        ra = (dr + DR_ZETA + 2 * i) * W
        rb = ra + W
        for j in range(W):
            a = g[ra + j]
            b = g[rb + j]
            zmax = g[(nm + NM_ZETA_MAX) * W + j]
            n2 = a * a + b * b
            clip = zmax > 0.0 and n2 > zmax * zmax
            s = zmax / math.sqrt(n2 if clip else 1.0)  # no zero divisor in any error model
            g[ra + j] = a * s if clip else a
            g[rb + j] = b * s if clip else b


@_draw
def draws_lanes(
    k: int,
    g: np.ndarray,
    nm: int,
    dr: int,
    ctr: np.ndarray,
    live: np.ndarray,
    rngs: np.ndarray,
    left: np.ndarray,
) -> None:
    """sim_bridge.stepping.draws_at at physics step k (0, 1, 2, ... in turn) for every
    lane. The noise models are rows ``nm`` ... of g and the draws rows ``dr`` ..., which
    start at 0 (rows without noise are not written). The schedule is lane 0's (the
    group's models share it: :func:`uniform_noise`), kept as countdowns in ``left``
    (int64 (2,): steps to the next ζ and sensor draw, 0 at k = 0) instead of a division
    per step."""
    W = LANES
    if k == 0:
        _sensor_lanes(g, nm, dr, ctr, live, rngs)
    if left[0] == 0:
        _zeta_lanes(g, nm, dr, ctr, live, rngs)
        left[0] = int(g[(nm + NM_ZETA_HOLD) * W])
    if left[1] == 0:
        if k > 0:
            _sensor_lanes(g, nm, dr, ctr, live, rngs)
        left[1] = int(g[(nm + NM_SENS_HOLD) * W])
    left[0] -= 1
    left[1] -= 1
