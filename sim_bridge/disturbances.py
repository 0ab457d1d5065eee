"""Process perturbation ζ(t) of (18) and sensor noise: seeded, kept apart from each other.

ζ acts on the plant (it changes the true state); sensor noise only corrupts what the
controller is told. Both draw from a caller-owned :mod:`sim_bridge.rng` state.

The noise model is one vector (``NM_*``: the standard deviations, ζmax and the two hold
periods in physics steps) and the current draws another (``DR_*``: ζ and the sensor noise
held until the next draw), so the kernels that step the plant take two arrays, not eight
arguments.
"""

from __future__ import annotations

import math

import numpy as np

from quadmrac_offboard.common.jit import hot
from sim_bridge.rng import normal

# Noise model vector.
NM_ZETA_STD = 0  # 6: ζ std per axis, angle row then rate row (rad/s, rad/s²)
NM_ZETA_MAX = 6  # ζmax: bound of each axis's ‖ζi‖
NM_ZETA_HOLD = 7  # ζ is drawn every this many physics steps
NM_SENS_STD = 8  # 8: sensor noise std in measurement order
NM_SENS_HOLD = 16  # sensor noise is drawn every this many physics steps
N_NM = 17
# Draws vector: the samples in force now.
DR_ZETA = 0  # 6
DR_NOISE = 6  # 8
N_DR = 14


def noise_model(
    zeta_std: np.ndarray, zeta_max: float, zeta_hold: int, sens_std: np.ndarray, sens_hold: int
) -> np.ndarray:
    """The NM_* vector."""
    nm = np.zeros(N_NM)
    nm[NM_ZETA_STD : NM_ZETA_STD + 6] = zeta_std
    nm[NM_ZETA_MAX] = zeta_max
    nm[NM_ZETA_HOLD] = zeta_hold
    nm[NM_SENS_STD : NM_SENS_STD + 8] = sens_std
    nm[NM_SENS_HOLD] = sens_hold
    return nm


@hot
def draw_zeta(rng: np.ndarray, nm: np.ndarray, dr: np.ndarray) -> None:
    """ζ per axis (angle row, rate row): Gaussian, each axis's 2-vector scaled back onto
    ‖ζi‖ ≤ ζmax when it falls outside (the bound Theorem 1 assumes)."""
    zeta_max = nm[NM_ZETA_MAX]
    for i in range(3):
        sa = nm[NM_ZETA_STD + 2 * i]
        sb = nm[NM_ZETA_STD + 2 * i + 1]
        a = sa * normal(rng) if sa > 0.0 else 0.0
        b = sb * normal(rng) if sb > 0.0 else 0.0
        n2 = a * a + b * b  # compared squared: no square root unless it clips
        if zeta_max > 0.0 and n2 > zeta_max * zeta_max:
            s = zeta_max / math.sqrt(n2)
            a *= s
            b *= s
        dr[DR_ZETA + 2 * i] = a
        dr[DR_ZETA + 2 * i + 1] = b


@hot
def draw_sensor_noise(rng: np.ndarray, nm: np.ndarray, dr: np.ndarray) -> None:
    """Independent Gaussian noise for the 8 measured channels."""
    for k in range(8):
        s = nm[NM_SENS_STD + k]
        dr[DR_NOISE + k] = s * normal(rng) if s > 0.0 else 0.0


@hot
def measure(x: np.ndarray, dr: np.ndarray, out: np.ndarray) -> None:
    """Measurement = first 8 state entries + the current (held) noise sample."""
    for k in range(8):
        out[k] = x[k] + dr[DR_NOISE + k]
