"""The reference r(t) of the four channels (roll, pitch, yaw, altitude), from the shapes
of ``[command]``: constant, square, sine, step. Compiled: the batch kernel evaluates it
every control step, the flight and replay per sample, so all three fly the same r(t).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from quadmrac_offboard.common.jit import hot

if TYPE_CHECKING:
    from quadmrac_offboard.common.config import AxisCommand, CommandConfig

# Shape codes.
CMD_CONSTANT, CMD_SQUARE, CMD_SINE, CMD_STEP = range(4)
CMD_CODES = {"constant": CMD_CONSTANT, "square": CMD_SQUARE, "sine": CMD_SINE, "step": CMD_STEP}
# Columns of the (4, N_K) command matrix (rows: roll, pitch, yaw, altitude).
K_KIND, K_AMP, K_PERIOD, K_OFFSET, K_DELAY = range(5)
N_K = 5
# Rows of the command matrix and slots of r.
R_ROLL, R_PITCH, R_YAW, R_Z = range(4)
N_R = 4


@hot
def square_high(tau: float, period: float) -> bool:
    """sin(2π τ/period) >= 0, computed without the sine away from the edges.

    The sine was a tenth of a 1 kHz run's time. More than 1e-9 of a cycle from an edge
    its sign is certain; at an edge the sine itself decides, so the wave is the same."""
    cycles = tau / period
    ph = cycles - np.floor(cycles)  # a float floor: math.floor would go through an int
    if 1e-9 < ph < 0.5 - 1e-9:
        return True
    if 0.5 + 1e-9 < ph < 1.0 - 1e-9:
        return False
    return math.sin(2.0 * math.pi * tau / period) >= 0.0


@hot
def command_at(cp: np.ndarray, t: float, out: np.ndarray) -> None:
    """r(t) for the four channels from the (4, N_K) command parameters."""
    for c in range(N_R):
        kind = int(cp[c, K_KIND])
        v = cp[c, K_OFFSET]
        tau = t - cp[c, K_DELAY]
        if tau >= 0.0 and kind != CMD_CONSTANT:
            a = cp[c, K_AMP]
            if kind == CMD_SQUARE:
                v += a if square_high(tau, cp[c, K_PERIOD]) else -a
            elif kind == CMD_SINE:
                v += a * math.sin(2.0 * math.pi * tau / cp[c, K_PERIOD])
            else:  # CMD_STEP
                v += a
        out[c] = v


def _command_row(c: AxisCommand) -> np.ndarray:
    row = np.zeros(N_K)
    row[K_KIND] = CMD_CODES[c.kind]
    row[K_AMP] = c.amplitude
    row[K_PERIOD] = c.period_s
    row[K_OFFSET] = c.offset
    row[K_DELAY] = c.delay_s
    return row


def command_matrix(command: CommandConfig) -> np.ndarray:
    """The (4, N_K) command parameters (roll, pitch, yaw, altitude) of ``command_at``."""
    c = command
    return np.stack([_command_row(a) for a in (c.roll, c.pitch, c.yaw, c.altitude)])
