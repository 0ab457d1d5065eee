"""Horizontal translation of the paper's plant: north and east position and velocity from
the same thrust vector as the attitude and altitude equations, compiled.

The paper's model (9)-(12) has attitude and altitude only; the full rigid body adds
    m ẍ = -F (cφ sθ cψ + sφ sψ) - D (ẋ - w_n),   m ÿ = -F (cφ sθ sψ - sφ cψ) - D (ẏ - w_e)
in NED (x north, y east), F the collective rotor thrust, D a linear drag on the airspeed,
w the wind (steady plus first-order Gauss-Markov gusts). Nothing here feeds back into
(9)-(12): :func:`advance_xy` steps exactly what :func:`sim_bridge.stepping.advance` steps
(the same RK4 and the same random draws in the same order) and integrates x, y beside it
(trapezoidal on the acceleration at the step's two ends), so the attitude and altitude path
is bit for bit the paper's. On the ground (z = 0 with the floor on) the vehicle does not
slide.
"""

from __future__ import annotations

import math

import numpy as np

from quadmrac_offboard.common.jit import hot
from sim_bridge.disturbances import DR_ZETA
from sim_bridge.dynamics import (
    MODEL_DECENTRALIZED,
    N_X,
    PL_B,
    PL_ETA1,
    PL_GROUND,
    PL_IM,
    PL_MODEL,
    PL_TAU_M,
    X_PHI,
    X_PSI,
    X_THETA,
    X_W,
    X_Z,
    rk4_step,
    rotor_speed_command,
)
from sim_bridge.rng import normal
from sim_bridge.stepping import draws_at

# Horizontal parameters.
HP_DRAG = 0  # D / m (1/s)
HP_WIND = 1  # 2: steady wind north, east (m/s)
HP_GUST_STD = 3  # gust std per axis (m/s)
HP_GUST_A = 4  # exp(-dt / τ): the gusts' one-step correlation
N_HP = 5
# Horizontal state: position, velocity, gust (north, east each).
HX_POS, HX_VEL, HX_GUST = 0, 2, 4
N_HX = 6


@hot
def collective_thrust(pl: np.ndarray, x: np.ndarray, u: np.ndarray, ws: np.ndarray) -> float:
    """The rotors' total thrust (N) acting now: u[0] for the decentralized model, the
    lagged rotor speeds with motor lag, the commanded ones without."""
    if pl[PL_MODEL] == MODEL_DECENTRALIZED:
        return float(u[0])
    if pl[PL_TAU_M] > 0.0:
        for i in range(4):
            ws[i] = x[X_W + i]
    else:
        rotor_speed_command(pl, u, ws)
    f = 0.0
    for i in range(4):
        f += pl[PL_ETA1 + i] * ws[i] * ws[i]
    return float(pl[PL_B] * f)


@hot
def _accel(
    pl: np.ndarray, x: np.ndarray, f: float, hx: np.ndarray, hp: np.ndarray
) -> tuple[float, float]:
    cf, sf = math.cos(x[X_PHI]), math.sin(x[X_PHI])
    st = math.sin(x[X_THETA])
    cp, sp = math.cos(x[X_PSI]), math.sin(x[X_PSI])
    a = f * pl[PL_IM]
    d = hp[HP_DRAG]
    wn = hp[HP_WIND] + hx[HX_GUST]
    we = hp[HP_WIND + 1] + hx[HX_GUST + 1]
    ax = -a * (cf * st * cp + sf * sp) - d * (hx[HX_VEL] - wn)
    ay = -a * (cf * st * sp - sf * cp) - d * (hx[HX_VEL + 1] - we)
    return ax, ay


@hot
def advance_xy(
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
    hx: np.ndarray,
    hp: np.ndarray,
    grng: np.ndarray,
    ws: np.ndarray,
) -> int:
    """:func:`sim_bridge.stepping.advance` plus the horizontal state ``hx``; the gusts
    draw from their own generator ``grng``. Returns the new k, or -1 on a blow-up."""
    zeta = dr[DR_ZETA : DR_ZETA + 6]
    for _ in range(n):
        ax0, ay0 = _accel(pl, x, collective_thrust(pl, x, u, ws), hx, hp)
        rk4_step(pl, x, u, zeta, dt, work)
        k += 1
        for q in range(N_X):
            if not math.isfinite(x[q]):
                return -1
        ax1, ay1 = _accel(pl, x, collective_thrust(pl, x, u, ws), hx, hp)
        vx0, vy0 = hx[HX_VEL], hx[HX_VEL + 1]
        vx1 = vx0 + 0.5 * dt * (ax0 + ax1)
        vy1 = vy0 + 0.5 * dt * (ay0 + ay1)
        if pl[PL_GROUND] != 0.0 and x[X_Z] <= 0.0:
            vx1 = 0.0  # standing on the ground: no sliding
            vy1 = 0.0
        hx[HX_POS] += 0.5 * dt * (vx0 + vx1)
        hx[HX_POS + 1] += 0.5 * dt * (vy0 + vy1)
        hx[HX_VEL] = vx1
        hx[HX_VEL + 1] = vy1
        s = hp[HP_GUST_STD]
        if s > 0.0:
            a = hp[HP_GUST_A]
            b = s * math.sqrt(1.0 - a * a)
            hx[HX_GUST] = a * hx[HX_GUST] + b * normal(grng)
            hx[HX_GUST + 1] = a * hx[HX_GUST + 1] + b * normal(grng)
        draws_at(k, rng, nm, dr)
    return k
