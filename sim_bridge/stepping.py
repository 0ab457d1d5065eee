"""The plant's time stepping shared by the batch kernel and the MAVLink vehicle.

Both call :func:`draws_at` at every physics step k and then RK4, so a lockstep flight over
UDP and a batch run with the same seed see the same ζ and sensor-noise samples in the same
order (bit for bit, up to MAVLink's float32 fields).
"""

from __future__ import annotations

import math

import numpy as np

from quadmrac_offboard.common.jit import hot
from sim_bridge.disturbances import (
    DR_ZETA,
    NM_SENS_HOLD,
    NM_ZETA_HOLD,
    draw_sensor_noise,
    draw_zeta,
)
from sim_bridge.dynamics import N_X, rk4_step


@hot
def draws_at(k: int, rng: np.ndarray, nm: np.ndarray, dr: np.ndarray) -> None:
    """Random draws due at physics step k (sample-and-hold of ζ and of sensor noise) under
    noise model ``nm``, into ``dr``. At k = 0 the noise is drawn before ζ; this order is
    part of the seeded stream."""
    if k == 0:
        draw_sensor_noise(rng, nm, dr)
    if k % int(nm[NM_ZETA_HOLD]) == 0:
        draw_zeta(rng, nm, dr)
    if k > 0 and k % int(nm[NM_SENS_HOLD]) == 0:
        draw_sensor_noise(rng, nm, dr)


@hot
def advance(
    pl: np.ndarray,
    x: np.ndarray,
    u: np.ndarray,
    n: int,
    k: int,
    dt: float,
    work: np.ndarray,
    rng: np.ndarray,
    nm: np.ndarray,
    dr: np.ndarray,
) -> int:
    """n physics steps from step k with setpoint u held; the draws of the step reached are
    made, so the noise is ready for the next measurement. Returns the new k, or -1 when the
    state became non-finite."""
    zeta = dr[DR_ZETA : DR_ZETA + 6]
    for _ in range(n):
        rk4_step(pl, x, u, zeta, dt, work)
        k += 1
        for q in range(N_X):
            if not math.isfinite(x[q]):
                return -1
        draws_at(k, rng, nm, dr)
    return k
