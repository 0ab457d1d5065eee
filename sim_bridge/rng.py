"""A tiny seeded generator usable inside compiled loops (splitmix64 + Box-Muller).

numba's own ``np.random`` keeps one hidden state per thread, which makes parallel batch
runs depend on scheduling; this one lives in a caller-owned array, one per run.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, uint64

_GOLDEN = uint64(0x9E3779B97F4A7C15)
_M1 = uint64(0xBF58476D1CE4E5B9)
_M2 = uint64(0x94D049BB133111EB)


def new_state(seed: int, stream: int = 0) -> np.ndarray:
    """Generator state for ``seed`` and an independent ``stream`` (e.g. a run index).

    Layout: [counter, has_spare (0/1 as bits), spare normal as float64 bits].
    """
    s = np.zeros(3, dtype=np.uint64)
    mixed = (int(seed) * 0x9E3779B97F4A7C15 + int(stream) * 0xD1B54A32D192ED03) % (1 << 64)
    s[0] = np.uint64(mixed)
    return s


@njit(cache=True)
def next_u64(s: np.ndarray) -> np.uint64:
    s[0] = s[0] + _GOLDEN
    z = s[0]
    z = (z ^ (z >> uint64(30))) * _M1
    z = (z ^ (z >> uint64(27))) * _M2
    return z ^ (z >> uint64(31))


@njit(cache=True)
def uniform(s: np.ndarray) -> float:
    """Uniform in (0, 1)."""
    return (float(next_u64(s) >> uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def normal(s: np.ndarray) -> float:
    """Standard normal (Box-Muller, both outputs used)."""
    if s[1] != uint64(0):
        s[1] = uint64(0)
        return s[2:3].view(np.float64)[0]
    u1 = uniform(s)
    u2 = uniform(s)
    r = math.sqrt(-2.0 * math.log(u1))
    a = 2.0 * math.pi * u2
    s[2:3].view(np.float64)[0] = r * math.sin(a)
    s[1] = uint64(1)
    return r * math.cos(a)
