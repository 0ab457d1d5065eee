"""Process perturbation ζ(t) of (18) and sensor noise: seeded, kept apart from each other.

ζ acts on the plant (it changes the true state); sensor noise only corrupts what the
controller is told. Both draw from a caller-owned :mod:`sim_bridge.rng` state.
"""

from __future__ import annotations

import math

import numpy as np

from quadmrac_offboard.common.jit import hot
from sim_bridge.rng import normal


@hot
def draw_zeta(rng: np.ndarray, std: np.ndarray, zeta_max: float, out: np.ndarray) -> None:
    """ζ per axis (angle row, rate row): Gaussian with ``std`` (6), each axis's 2-vector
    scaled back onto ‖ζi‖ ≤ ζmax when it falls outside (the bound Theorem 1 assumes)."""
    for i in range(3):
        a = std[2 * i] * normal(rng) if std[2 * i] > 0.0 else 0.0
        b = std[2 * i + 1] * normal(rng) if std[2 * i + 1] > 0.0 else 0.0
        n2 = a * a + b * b  # compared squared: no square root unless it clips
        if zeta_max > 0.0 and n2 > zeta_max * zeta_max:
            s = zeta_max / math.sqrt(n2)
            a *= s
            b *= s
        out[2 * i] = a
        out[2 * i + 1] = b


@hot
def draw_sensor_noise(rng: np.ndarray, std: np.ndarray, out: np.ndarray) -> None:
    """Independent Gaussian noise with ``std`` (8) for the 8 measured channels."""
    for k in range(8):
        out[k] = std[k] * normal(rng) if std[k] > 0.0 else 0.0


@hot
def measure(x: np.ndarray, noise: np.ndarray, out: np.ndarray) -> None:
    """Measurement = first 8 state entries + the current (held) noise sample."""
    for k in range(8):
        out[k] = x[k] + noise[k]
