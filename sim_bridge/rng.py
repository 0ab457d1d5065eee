"""A tiny seeded generator usable inside compiled loops (splitmix64 + ziggurat).

numba's own ``np.random`` keeps one hidden state per thread, which makes parallel batch
runs depend on scheduling; this one lives in a caller-owned array, one per run.

Normals come from the ziggurat method (Marsaglia and Tsang 2000, in the 128-layer form
of Doornik 2005): 98.8 % of draws cost one 64-bit output, a table look-up and a multiply.
Box-Muller (a logarithm, a square root and a sine per draw) was a fifth of a 1 kHz batch
run's time. tests/test_plant.py checks the distribution (moments, tails, KS).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np
from numba import njit, uint64

from quadmrac_offboard.common.jit import OPTIONS, hot

_GOLDEN = uint64(0x9E3779B97F4A7C15)
_M1 = uint64(0xBF58476D1CE4E5B9)
_M2 = uint64(0x94D049BB133111EB)
_TWO_M53 = 1.0 / 9007199254740992.0  # 2**-53: a 53-bit integer to [0, 1)

F = TypeVar("F", bound=Callable[..., Any])


def inline_hot(fn: F) -> F:
    """A hot kernel inlined into its callers in numba's IR (the lane kernel's loops need
    it unrolled in place)."""
    return cast(F, njit(**OPTIONS, inline="always")(fn))


def _mix64(z: int) -> int:
    """splitmix64's output function on a Python int (mod 2**64)."""
    m = (1 << 64) - 1
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & m
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & m
    return z ^ (z >> 31)


def new_state(seed: int, stream: int = 0) -> np.ndarray:
    """Generator state for ``seed`` and an independent ``stream`` (e.g. a run index).

    Layout: [counter, unused, unused] (the unused words keep the layout of older
    versions, which stored a spare Box-Muller normal there).

    The counter starts at a hash of (seed, stream). It used to start at seed·γ, and since
    each draw adds γ, seed s + 1 was seed s's stream one draw later: runs with seeds three
    apart (three normals per step) saw the same noise one step apart.
    """
    s = np.zeros(3, dtype=np.uint64)
    mixed = (int(seed) * 0x9E3779B97F4A7C15 + int(stream) * 0xD1B54A32D192ED03) % (1 << 64)
    s[0] = np.uint64(_mix64(mixed))
    return s


@inline_hot
def mix(z: np.uint64) -> np.uint64:
    """splitmix64's output function of counter value ``z`` (compiled; _mix64 is the
    same on a Python int)."""
    z = (z ^ (z >> uint64(30))) * _M1
    z = (z ^ (z >> uint64(27))) * _M2
    return z ^ (z >> uint64(31))


@hot
def next_u64(s: np.ndarray) -> np.uint64:
    s[0] = s[0] + _GOLDEN
    return mix(s[0])


@hot
def uniform(s: np.ndarray) -> float:
    """Uniform in (0, 1)."""
    return (float(next_u64(s) >> uint64(11)) + 0.5) * _TWO_M53


# Ziggurat tables: 128 layers of equal area V under f(x) = exp(-x²/2), the base layer
# holding the tail beyond R (constants from Doornik 2005).
_ZIG_N = 128
_ZIG_R = 3.442619855899
_ZIG_V = 9.91256303526217e-3


def _ziggurat_tables() -> tuple[np.ndarray, np.ndarray]:
    x = np.zeros(_ZIG_N + 1)
    f = math.exp(-0.5 * _ZIG_R * _ZIG_R)
    x[0] = _ZIG_V / f
    x[1] = _ZIG_R
    for i in range(2, _ZIG_N):
        x[i] = math.sqrt(-2.0 * math.log(_ZIG_V / x[i - 1] + f))
        f = math.exp(-0.5 * x[i] * x[i])
    x[_ZIG_N] = 0.0
    ratio = x[1:] / x[:-1]
    return x, ratio


_ZIG_X, _ZIG_RATIO = _ziggurat_tables()


@hot
def _normal_tail(s: np.ndarray, negative: bool) -> float:
    """A draw from the normal's tail beyond R (Marsaglia 1964)."""
    while True:
        x = -math.log(uniform(s)) / _ZIG_R
        y = -math.log(uniform(s))
        if y + y >= x * x:
            break
    return -(_ZIG_R + x) if negative else _ZIG_R + x


@inline_hot
def layer_and_u(bits: np.uint64) -> tuple[int, float]:
    """What the ziggurat reads from one 64-bit output: the layer (the low 7 bits) and u in
    [-1, 1) (the top 53). Disjoint bits, so the two are independent (Doornik's point
    against reusing one uniform for both)."""
    return int(bits & uint64(_ZIG_N - 1)), 2.0 * (float(bits >> uint64(11)) * _TWO_M53) - 1.0


@hot
def normal_from(s: np.ndarray, bits: np.uint64) -> float:
    """Standard normal (ziggurat) whose first 64-bit output is ``bits`` (``s`` is past
    it): :func:`normal`'s body, apart so that the lane kernel can run the first test
    across lanes and finish its rejected draws here (experiments/lane_draws.py)."""
    zx = _ZIG_X
    zr = _ZIG_RATIO
    while True:
        i, u = layer_and_u(bits)
        if abs(u) < zr[i]:
            return u * zx[i]  # inside the layer's core rectangle
        if i == 0:
            return _normal_tail(s, u < 0.0)
        x = u * zx[i]
        f0 = math.exp(-0.5 * (zx[i] * zx[i] - x * x))
        f1 = math.exp(-0.5 * (zx[i + 1] * zx[i + 1] - x * x))
        if f1 + uniform(s) * (f0 - f1) < 1.0:
            return x
        bits = next_u64(s)


@hot
def normal(s: np.ndarray) -> float:
    """Standard normal (ziggurat)."""
    return normal_from(s, next_u64(s))
