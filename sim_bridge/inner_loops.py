"""PX4-like loops inside the simulated autopilot, compiled: attitude P -> rate PI -> torque,
and the vehicle's own hold and land controllers (used outside OFFBOARD).

Set-point kinds (``SP_*``) say what the autopilot was told; :func:`fly` advances the plant
one control period, re-running the inner loops every ``inner_every`` physics steps.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from quadmrac_offboard.common.kinematics import body_to_euler_rates
from sim_bridge.dynamics import X_PHI, X_PHI_D, X_PSI, X_Z, X_Z_D
from sim_bridge.position_control import N_TS, position_control
from sim_bridge.translation import HX_POS, HX_VEL, advance_xy

SP_OFF, SP_ACTUATOR, SP_ATTITUDE, SP_RATES, SP_HOLD, SP_LAND, SP_TRAJECTORY = range(7)
SP_NAMES = ("off", "actuator", "attitude", "rates", "hold", "land", "trajectory")
# Set-point vector: SP_ACTUATOR: [F, τx, τy, τz]; SP_ATTITUDE: [φ, θ, ψ, F];
# SP_RATES: [p, q, r, F] (body rates); SP_HOLD/SP_LAND: [z_sp, ψ_sp, 0, 0] (the plant
# tests' simple altitude hold); SP_TRAJECTORY: PX4's trajectory setpoint
# (sim_bridge.position_control TS_*), flown by the compiled position controller.
N_SP = N_TS

# Inner-loop parameter vector.
IL_ATT_P = 0  # 3
IL_RATE_P = 3  # 3
IL_RATE_I = 6  # 3
IL_RATE_MAX = 9  # 3
IL_LAMBDA = 12  # 3: control effectiveness (l/Jx, l/Jy, 1/Jz)
IL_TAU_MAX = 15  # 3
IL_F_MAX = 18
IL_MASS = 19
IL_G = 20
IL_LAND_V = 21
N_IL = 22
# Inner-loop state: rate integrators (3), altitude integrator, last u (4).
IS_RATE_I = 0
IS_ALT_I = 3
N_IS = 4


@njit(cache=True)
def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


@njit(cache=True)
def inner_u(
    kind: int,
    sp: np.ndarray,
    x: np.ndarray,
    il: np.ndarray,
    st: np.ndarray,
    h: float,
    u: np.ndarray,
) -> None:
    """u = [F, τx, τy, τz] for the set-point kind at the true state x (PX4 flies on its
    estimator; the simulator lets it see the truth). h: inner-loop period (s)."""
    if kind == SP_OFF:
        u[:] = 0.0
        return
    if kind == SP_ACTUATOR:
        u[:] = sp[:4]
        return
    wsp = np.zeros(3)
    f = 0.0
    if kind == SP_RATES:
        e = body_to_euler_rates(x[X_PHI], x[2], sp[0], sp[1], sp[2])
        for i in range(3):
            wsp[i] = e[i]
        f = sp[3]
    else:
        att = np.zeros(3)
        if kind == SP_ATTITUDE:
            att[0], att[1], att[2] = sp[0], sp[1], sp[2]
            f = sp[3]
        else:  # hold or land: level, keep yaw, fly the vertical loop
            att[2] = sp[1]
            vz_sp = _clip(1.0 * (sp[0] - x[X_Z]), -1.0, 1.0)
            if kind == SP_LAND:
                vz_sp = -il[IL_LAND_V]
            ev = vz_sp - x[X_Z_D]
            st[IS_ALT_I] = _clip(st[IS_ALT_I] + ev * h, -2.0, 2.0)
            az = 3.0 * ev + 1.0 * st[IS_ALT_I]
            tilt = max(math.cos(x[X_PHI]) * math.cos(x[2]), 0.5)
            f = il[IL_MASS] * (il[IL_G] + az) / tilt
        for i in range(3):
            err = att[i] - x[X_PHI + 2 * i]
            if i == 2:
                err = _wrap(err)
            wsp[i] = il[IL_ATT_P + i] * err
    for i in range(3):
        lim = il[IL_RATE_MAX + i]
        w = _clip(wsp[i], -lim, lim)
        ew = w - x[X_PHI_D + 2 * i]
        if il[IL_RATE_I + i] > 0.0:
            st[IS_RATE_I + i] = _clip(st[IS_RATE_I + i] + ew * h, -1.0, 1.0)
        alpha = il[IL_RATE_P + i] * ew + il[IL_RATE_I + i] * st[IS_RATE_I + i]
        tm = il[IL_TAU_MAX + i]
        u[1 + i] = _clip(alpha / il[IL_LAMBDA + i], -tm, tm)
    u[0] = _clip(f, 0.0, il[IL_F_MAX])


@njit(cache=True)
def load_setpoint(dst: np.ndarray, src: np.ndarray) -> None:
    """``src`` into the N_SP slots of ``dst``, the rest zero (a setpoint of any kind)."""
    m = min(len(src), len(dst))
    for i in range(m):
        dst[i] = src[i]
    for i in range(m, len(dst)):
        dst[i] = 0.0


@njit(cache=True)
def fly(
    kind: int,
    sp: np.ndarray,
    il: np.ndarray,
    ist: np.ndarray,
    inner_every: int,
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
    pc: np.ndarray,
    ps: np.ndarray,
    pos_every: int,
    att: np.ndarray,
) -> int:
    """n physics steps under a set-point kind; u (in/out) is what the motors last got.
    Direct kinds (off, actuator) set u once; the others re-run the inner loops every
    ``inner_every`` physics steps, and SP_TRAJECTORY the position controller every
    ``pos_every`` (its attitude output ``att`` then feeds the inner loops). The horizontal
    state ``hx`` moves beside the paper's equations (sim_bridge.translation). Returns the
    new step index, or -1 if the state became non-finite."""
    direct = kind in (SP_ACTUATOR, SP_OFF)
    traj = kind == SP_TRAJECTORY
    if direct:
        inner_u(kind, sp, x, il, ist, dt * inner_every, u)
    pos = np.zeros(3)
    vel = np.zeros(3)
    done = 0
    while done < n:
        if direct:
            m = n - done
        else:
            m = min(inner_every - (k % inner_every), n - done)
            if traj:
                m = min(m, pos_every - (k % pos_every))
                if k % pos_every == 0:
                    pos[0], pos[1], pos[2] = hx[HX_POS], hx[HX_POS + 1], -x[X_Z]
                    vel[0], vel[1], vel[2] = hx[HX_VEL], hx[HX_VEL + 1], -x[X_Z_D]
                    position_control(sp, pos, vel, x[X_PSI], pc, ps, dt * pos_every, att)
            if k % inner_every == 0:
                if traj:
                    inner_u(SP_ATTITUDE, att, x, il, ist, dt * inner_every, u)
                else:
                    inner_u(kind, sp, x, il, ist, dt * inner_every, u)
        k = advance_xy(pl, x, u, m, k, dt, work, rng, nm, dr, hx, hp, grng, ws)
        if k < 0:
            return k
        done += m
    return k
