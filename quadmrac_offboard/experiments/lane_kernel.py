"""The batch kernel across SIMD lanes: LANES runs stepped together (issue 23).

:func:`run_lane_group` is :func:`quadmrac_offboard.experiments.kernel.run_kernel` for
LANES runs at once, written so that LLVM vectorises it: every per-run quantity lives in
one flat float64 array ``g`` as struct-of-arrays (quantity q of lane j at ``q·LANES + j``;
one base pointer and constant offsets, so LLVM sees that the rows do not alias), and the
arithmetic runs in loops over the lane index with selects instead of branches. The
plant's sines and cosines (the first RK4 stage, the altitude PID's tilt) are
:func:`quadmrac_offboard.common.lane_math.sincos` instead of libm's: that is the only
change of arithmetic against the scalar kernel, whose operations are otherwise repeated
in the same order (no fastmath, no FMA contraction), so a run's metrics equal the scalar
kernel's within 1e-12 of their scale (experiments/lane_check.py; tests/test_lane_kernel.py
checks it over seeds, laws and noise). The lane functions use numpy's error model (see
``lane_hot``).

The random draws run across the lanes too (:mod:`.lane_draws`: each run's own stream,
equal to the bit to :func:`sim_bridge.stepping.draws_at`'s) when the group's noise models
share their structure; otherwise per run, in scalar code.

Kept per run, in scalar code between the vector loops:
- the command r(t) (computed once for the group when all runs share it);
- the rare cases: a yaw step of more than π (wrap_pi's modulo), an RK4 stage that turns
  an angle by more than 0.02 rad (a tumbling run: that lane's step is redone by the
  scalar :func:`sim_bridge.dynamics.rk4_step`, libm and all), a run that became
  non-finite (its metrics are final from then on, as the scalar kernel returns).

What runs here (:func:`lane_eligible`): the paper's controller structure on every axis
and a plant whose forces are held over a step (no motor lag, or the decentralized model),
no traces; in a group every run has the same update law per axis (the law picks a loop,
not a select). Anything else goes to the scalar kernel. In the batch the controller never
sees a bad sample (the run stops at the first non-finite state; the commands are
finite) and never freezes, so control_step_into's checks for those are not repeated.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np
from numba import njit, prange

from quadmrac_offboard.common.jit import OPTIONS
from quadmrac_offboard.common.lane_math import sincos
from quadmrac_offboard.control.laws import LAW_PROJECTION, law_rate, leak_coefficient
from quadmrac_offboard.control.layout import (
    A_F_MAX,
    A_F_MIN,
    A_G,
    A_I_MAX,
    A_I_MIN,
    A_KD,
    A_KI,
    A_KP,
    A_MASS,
    A_MIN_COS,
    D_ALT_E,
    D_ALT_I,
    D_E0,
    D_E1,
    D_ENORM,
    D_EPB,
    D_F_RAW,
    D_MU,
    D_PHI,
    D_RATE,
    D_THETA,
    D_UAD,
    D_UNOM,
    D_XM0,
    D_XM1,
    M_PHI,
    M_PSI,
    M_THETA,
    M_Z,
    M_Z_D,
    N_ALTP,
    N_AXP,
    N_DA,
    N_DIAG,
    N_EXT,
    N_MEAS,
    N_STATE,
    P_ACT_ON,
    P_ADAPT_DT_MAX,
    P_ANGLE_K,
    P_DELTA,
    P_E0,
    P_EPS,
    P_GAMMA,
    P_KR,
    P_KX0,
    P_KX1,
    P_LEAK_IMPLICIT,
    P_PB0,
    P_PB1,
    P_SIGMA,
    P_STRUCT,
    P_THETA_MAX,
    P_U_MAX,
    P_U_MIN,
    S_PID_I,
    S_RM,
    S_THETA,
    S_XM,
    S_YAW_RAW,
    S_YAW_UNWRAP,
    U_F,
    U_TX,
    U_TY,
    U_TZ,
)
from quadmrac_offboard.control.reference import N_R, R_Z, command_at
from quadmrac_offboard.control.scoring import (
    MT_ALT_SUM_E2,
    MT_DIVERGED,
    MT_EXT_MAX,
    MT_EXT_MIN,
    MT_MAX_THETA_ABS,
    MT_N,
    MT_N_MU_FULL,
    MT_N_MU_OFF,
    MT_N_TRUTH,
    MT_SUM_ABS_EPB,
    MT_SUM_E2,
    MT_SUM_ET2,
    MT_SUM_ET_ANG2,
    MT_SUM_MU,
    MT_SUM_N2,
    MT_SUM_PHI2,
    MT_SUM_TH2,
    MT_SUM_UAD2,
    MT_SUM_UNOM2,
    MT_SUP_E,
    MT_SUP_ET,
    MT_SUP_TH,
    MT_T_END,
    MT_THETA_FINAL,
    MT_Z_FINAL,
    N_MT,
)
from quadmrac_offboard.control.step import _ref_model_transition, reset_state, wrap_pi
from quadmrac_offboard.experiments.kernel import (
    SCRATCH_SHAPE,
    TM_CTRL_EVERY,
    TM_DT,
    TM_METRIC_EVERY,
    TM_N_STEPS,
    TM_SUP_START,
    TM_TRUTH,
    WORK_SHAPE,
)
from quadmrac_offboard.experiments.lane_draws import LANES as LANES
from quadmrac_offboard.experiments.lane_draws import draws_lanes, uniform_noise
from sim_bridge.disturbances import DR_NOISE, DR_ZETA, N_DR, N_NM
from sim_bridge.dynamics import (
    MODEL_DECENTRALIZED,
    N_PL,
    N_X,
    PL_B,
    PL_B_KAPPA,
    PL_CX,
    PL_CY,
    PL_CZ,
    PL_ETA1,
    PL_ETA2,
    PL_ETA3,
    PL_ETA4,
    PL_G,
    PL_GROUND,
    PL_GYRO,
    PL_IB,
    PL_IM,
    PL_IZ,
    PL_KAPPA,
    PL_LX,
    PL_LY,
    PL_MODEL,
    PL_RX,
    PL_RY,
    PL_TAU_M,
    PL_W_MAX,
    PL_W_MIN,
    X_W,
    X_Z,
    rk4_step,
)
from sim_bridge.stepping import draws_at

F = TypeVar("F", bound=Callable[..., Any])
# The hot kernels' options (common/jit.py) with numpy's error model: a float division
# then has no zero check raising ZeroDivisionError, a branch per division that keeps LLVM
# from vectorising the loop. A zero divisor gives inf/NaN here (the run then diverges)
# where the scalar kernel would raise; none of the divisors can be 0 in a valid config
# (1 + hΓσ|eᵀPB|, the clipped tilt, (1 - δ) e0 and ε θmax² of the laws).
_lane_jit = njit(**OPTIONS, error_model="numpy")


def lane_hot(fn: F) -> F:
    """Compile a lane kernel (typed for mypy as the function it wraps)."""
    return cast(F, _lane_jit(fn))


# Rows of g (each LANES wide).
G_PL = 0  # plant vector (sim_bridge.dynamics PL_*)
G_AXP = G_PL + N_PL  # controller, axis a's P_* at G_AXP + N_AXP a + P
G_ALT = G_AXP + 3 * N_AXP  # altitude PID (A_*)
G_TI = G_ALT + N_ALTP  # Θ ideal (3)
G_ST = G_TI + 3  # controller state (S_*)
G_X = G_ST + N_STATE  # plant state (N_X)
G_XP = G_X + N_X  # the plant state before this step's RK4 (for the scalar redo)
G_DR = G_XP + N_X  # draws in force (DR_*)
G_MEAS = G_DR + N_DR  # measurement (M_*)
G_R = G_MEAS + N_MEAS  # command r (4)
G_U = G_R + N_R  # setpoint (U_*)
G_DIAG = G_U + 4  # diagnostics (D_*)
G_MT = G_DIAG + N_DIAG  # metrics (MT_*)
G_DPSI = G_MT + N_MT  # raw yaw step of this sample
G_REDO = G_DPSI + 1  # > 0: an RK4 stage turned an angle by more than the series covers
G_NM = G_REDO + 1  # noise model (NM_*), for the draws across lanes
G_FIN = G_NM + N_NM  # 0 while the lane's state is finite
N_G = G_FIN + 1
G_SIZE = N_G * LANES

# Largest stage increment of an angle the plant's cosine series covers (dynamics._cos_shifted).
_SERIES_MAX = 0.02


def lane_eligible(pl: np.ndarray, axp: np.ndarray) -> bool:
    """Whether a run (plant vector, (3, N_AXP) controller) can run in a lane group: the
    paper's structure on every axis with the measured angles fed back (no gyro-aided
    estimate) and the law's torque sent (no actuator model), forces held over the step."""
    held = pl[PL_MODEL] == MODEL_DECENTRALIZED or pl[PL_TAU_M] <= 0.0
    paper = (
        np.all(axp[:, P_STRUCT] == 0.0)
        and np.all(axp[:, P_ANGLE_K] == 0.0)
        and np.all(axp[:, P_ACT_ON] == 0.0)
    )
    return bool(held and paper)


@njit(cache=True, inline="always")
def _cos_series(c: float, s: float, d: float) -> float:
    """cos(a + d) from c = cos a, s = sin a for |d| <= 0.02: dynamics._cos_shifted's
    series, the same operations."""
    d2 = d * d
    cd = 1.0 + d2 * (-0.5 + d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)))
    sd = d * (1.0 + d2 * (-1.0 / 6.0 + d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))))
    return c * cd - s * sd


@njit(cache=True, inline="always")
def _rates(
    g: np.ndarray,
    j: int,
    f: float,
    tx: float,
    ty: float,
    tz: float,
    wr: float,
    tilt: float,
    phi_d: float,
    theta_d: float,
    psi_d: float,
    z_d: float,
) -> tuple[float, float, float, float, float, float, float, float]:
    """dynamics._rigid_rates of lane j (the same operations in the same order)."""
    W = LANES
    return (
        phi_d + g[(G_DR + DR_ZETA) * W + j],
        g[(G_PL + PL_CX) * W + j] * theta_d * psi_d
        - g[(G_PL + PL_RX) * W + j] * wr * theta_d
        + g[(G_PL + PL_LX) * W + j] * tx
        + g[(G_DR + DR_ZETA + 1) * W + j],
        theta_d + g[(G_DR + DR_ZETA + 2) * W + j],
        g[(G_PL + PL_CY) * W + j] * phi_d * psi_d
        + g[(G_PL + PL_RY) * W + j] * wr * phi_d
        + g[(G_PL + PL_LY) * W + j] * ty
        + g[(G_DR + DR_ZETA + 3) * W + j],
        psi_d + g[(G_DR + DR_ZETA + 4) * W + j],
        g[(G_PL + PL_CZ) * W + j] * theta_d * phi_d
        + g[(G_PL + PL_IZ) * W + j] * tz
        + g[(G_DR + DR_ZETA + 5) * W + j],
        z_d,
        -g[(G_PL + PL_G) * W + j] + tilt * f * g[(G_PL + PL_IM) * W + j],
    )


@njit(cache=True, inline="always")
def _rotor_w(g: np.ndarray, j: int, fi: float) -> float:
    """One rotor's speed of dynamics.rotor_speed_command (clipped w², its root)."""
    W = LANES
    wmin = g[(G_PL + PL_W_MIN) * W + j]
    wmax = g[(G_PL + PL_W_MAX) * W + j]
    w2min = wmin * wmin
    w2max = wmax * wmax
    w2 = fi * g[(G_PL + PL_IB) * W + j]
    w2 = w2min if w2 < w2min else (w2max if w2 > w2max else w2)
    return math.sqrt(w2)


@lane_hot
def _plant_lanes(g: np.ndarray, dt: float) -> None:
    """dynamics._rk4_held_forces + rk4_step's ground for every lane; a lane whose stage
    increment leaves the series' range is flagged in G_REDO (redone by the caller)."""
    W = LANES
    for j in range(W):
        u0 = g[(G_U + U_F) * W + j]
        u1 = g[(G_U + U_TX) * W + j]
        u2 = g[(G_U + U_TY) * W + j]
        u3 = g[(G_U + U_TZ) * W + j]
        dec = g[(G_PL + PL_MODEL) * W + j] == MODEL_DECENTRALIZED
        # rotor_speed_command
        y = u3 * g[(G_PL + PL_B_KAPPA) * W + j]
        s13 = 0.5 * (u0 + y)
        s24 = 0.5 * (u0 - y)
        w1 = _rotor_w(g, j, 0.5 * (s13 - u2))
        w2 = _rotor_w(g, j, 0.5 * (s24 - u1))
        w3 = _rotor_w(g, j, 0.5 * (s13 + u2))
        w4 = _rotor_w(g, j, 0.5 * (s24 + u1))
        # rotor_forces
        b = g[(G_PL + PL_B) * W + j]
        q1 = g[(G_PL + PL_ETA1) * W + j] * w1 * w1
        q2 = g[(G_PL + PL_ETA2) * W + j] * w2 * w2
        q3 = g[(G_PL + PL_ETA3) * W + j] * w3 * w3
        q4 = g[(G_PL + PL_ETA4) * W + j] * w4 * w4
        wr_full = (-w1 + w2 - w3 + w4) if g[(G_PL + PL_GYRO) * W + j] != 0.0 else 0.0
        f_full = b * (q1 + q2 + q3 + q4)
        tx_full = b * (q4 - q2)
        ty_full = b * (q3 - q1)
        tz_full = g[(G_PL + PL_KAPPA) * W + j] * (q1 - q2 + q3 - q4)
        f = u0 if dec else f_full
        tx = u1 if dec else tx_full
        ty = u2 if dec else ty_full
        tz = u3 if dec else tz_full
        wr = 0.0 if dec else wr_full
        x0 = g[(G_X + 0) * W + j]
        x1 = g[(G_X + 1) * W + j]
        x2 = g[(G_X + 2) * W + j]
        x3 = g[(G_X + 3) * W + j]
        x4 = g[(G_X + 4) * W + j]
        x5 = g[(G_X + 5) * W + j]
        x6 = g[(G_X + 6) * W + j]
        x7 = g[(G_X + 7) * W + j]
        for q in range(N_X):
            g[(G_XP + q) * W + j] = g[(G_X + q) * W + j]
        h = 0.5 * dt
        s_phi, c_phi = sincos(x0)
        s_th, c_th = sincos(x2)
        a0, a1, a2, a3, a4, a5, a6, a7 = _rates(
            g, j, f, tx, ty, tz, wr, c_th * c_phi, x1, x3, x5, x7
        )
        da2 = h * a2
        da0 = h * a0
        tilt = _cos_series(c_th, s_th, da2) * _cos_series(c_phi, s_phi, da0)
        b0, b1, b2, b3, b4, b5, b6, b7 = _rates(
            g, j, f, tx, ty, tz, wr, tilt, x1 + h * a1, x3 + h * a3, x5 + h * a5, x7 + h * a7
        )
        db2 = h * b2
        db0 = h * b0
        tilt = _cos_series(c_th, s_th, db2) * _cos_series(c_phi, s_phi, db0)
        c0, c1, c2, c3, c4, c5, c6, c7 = _rates(
            g, j, f, tx, ty, tz, wr, tilt, x1 + h * b1, x3 + h * b3, x5 + h * b5, x7 + h * b7
        )
        dc2 = dt * c2
        dc0 = dt * c0
        tilt = _cos_series(c_th, s_th, dc2) * _cos_series(c_phi, s_phi, dc0)
        d0, d1, d2, d3, d4, d5, d6, d7 = _rates(
            g, j, f, tx, ty, tz, wr, tilt, x1 + dt * c1, x3 + dt * c3, x5 + dt * c5, x7 + dt * c7
        )
        big = max(abs(da0), abs(da2), abs(db0), abs(db2), abs(dc0), abs(dc2))
        g[G_REDO * W + j] = 1.0 if big > _SERIES_MAX else 0.0
        s = dt / 6.0
        g[(G_X + 0) * W + j] = x0 + s * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
        g[(G_X + 1) * W + j] = x1 + s * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        g[(G_X + 2) * W + j] = x2 + s * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        g[(G_X + 3) * W + j] = x3 + s * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
        g[(G_X + 4) * W + j] = x4 + s * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
        g[(G_X + 5) * W + j] = x5 + s * (a5 + 2.0 * b5 + 2.0 * c5 + d5)
        z = x6 + s * (a6 + 2.0 * b6 + 2.0 * c6 + d6)
        zd = x7 + s * (a7 + 2.0 * b7 + 2.0 * c7 + d7)
        # (18)-(20) has no rotors: their speeds are left as they are
        for q, w in enumerate((w1, w2, w3, w4)):
            o = (G_X + X_W + q) * W + j
            g[o] = g[o] if dec else w
        ground = g[(G_PL + PL_GROUND) * W + j] != 0.0 and z < 0.0
        g[(G_X + 6) * W + j] = 0.0 if ground else z
        g[(G_X + 7) * W + j] = 0.0 if (ground and zd < 0.0) else zd
        # 0 when the new state is finite, NaN otherwise (in the vector loop: the step's
        # check of the end of runs is then one compare per lane)
        fin = 0.0
        for q in range(N_X):
            v = g[(G_X + q) * W + j]
            fin += v - v
        g[G_FIN * W + j] = fin


@njit(cache=True, inline="always")
def _axis_front(g: np.ndarray, axis: int, mx: int, mxd: int, rc: int) -> None:
    """axis_step up to the law: e, eᵀPB, ‖e‖, u (clipped), into the axis's diag rows; Φ
    is already in diag. ``mx``, ``mxd``: rows of the angle and rate (the yaw's unwrapped
    angle is the state's S_YAW_UNWRAP row), ``rc`` the command's row of g."""
    W = LANES
    pa = G_AXP + N_AXP * axis
    db = G_DIAG + N_DA * axis
    for j in range(W):
        x0 = g[mx * W + j]
        x1 = g[mxd * W + j]
        r = g[rc * W + j]
        xm0 = g[(G_ST + S_XM + 2 * axis) * W + j]
        xm1 = g[(G_ST + S_XM + 2 * axis + 1) * W + j]
        e0 = x0 - xm0
        e1 = x1 - xm1
        epb = e0 * g[(pa + P_PB0) * W + j] + e1 * g[(pa + P_PB1) * W + j]
        e_norm = math.sqrt(e0 * e0 + e1 * e1)
        theta = g[(G_ST + S_THETA + axis) * W + j]
        u_nom = (
            g[(pa + P_KX0) * W + j] * x0 + g[(pa + P_KX1) * W + j] * x1 + g[(pa + P_KR) * W + j] * r
        )
        phi = g[(db + D_PHI) * W + j]
        u_ad = -theta * phi
        u = u_nom + u_ad
        u_min = g[(pa + P_U_MIN) * W + j]
        u_max = g[(pa + P_U_MAX) * W + j]
        u = u_min if u < u_min else (u_max if u > u_max else u)
        g[(G_U + 1 + axis) * W + j] = u
        g[(db + D_E0) * W + j] = e0
        g[(db + D_E1) * W + j] = e1
        g[(db + D_ENORM) * W + j] = e_norm
        g[(db + D_EPB) * W + j] = epb
        g[(db + D_UNOM) * W + j] = u_nom
        g[(db + D_UAD) * W + j] = u_ad
        g[(db + D_XM0) * W + j] = xm0
        g[(db + D_XM1) * W + j] = xm1


@njit(cache=True, inline="always")
def _axis_law(g: np.ndarray, axis: int, law: int, rc: int, dt: float) -> None:
    """axis_step from the law on, for a law the same on every lane (``law`` is a constant
    where this is inlined): Θ̂̇ and μ, the Euler or implicit step, the projection's clip,
    the reference model's step."""
    W = LANES
    pa = G_AXP + N_AXP * axis
    db = G_DIAG + N_DA * axis
    for j in range(W):
        theta = g[(G_ST + S_THETA + axis) * W + j]
        epb = g[(db + D_EPB) * W + j]
        gamma = g[(pa + P_GAMMA) * W + j]
        sigma = g[(pa + P_SIGMA) * W + j]
        rate, mu = law_rate(
            law,
            theta,
            g[(db + D_PHI) * W + j],
            epb,
            g[(db + D_ENORM) * W + j],
            gamma,
            sigma,
            g[(pa + P_E0) * W + j],
            g[(pa + P_DELTA) * W + j],
            g[(pa + P_THETA_MAX) * W + j],
            g[(pa + P_EPS) * W + j],
        )
        adt = g[(pa + P_ADAPT_DT_MAX) * W + j]
        h = adt if (adt > 0.0 and dt > adt) else dt
        k = leak_coefficient(law, epb, gamma, sigma)
        implicit = g[(pa + P_LEAK_IMPLICIT) * W + j] != 0.0 and k > 0.0
        th_imp = (theta + h * (rate + k * theta)) / (1.0 + h * k)
        th_exp = theta + h * rate
        theta = th_imp if implicit else th_exp
        if law == LAW_PROJECTION:
            tmax = g[(pa + P_THETA_MAX) * W + j]
            theta = tmax if theta > tmax else (-tmax if theta < -tmax else theta)
        g[(G_ST + S_THETA + axis) * W + j] = theta
        r = g[rc * W + j]
        xm0 = g[(db + D_XM0) * W + j]
        xm1 = g[(db + D_XM1) * W + j]
        o = G_ST + S_RM + 6 * axis
        ix = G_ST + S_XM + 2 * axis
        g[ix * W + j] = g[o * W + j] * xm0 + g[(o + 1) * W + j] * xm1 + g[(o + 4) * W + j] * r
        g[(ix + 1) * W + j] = (
            g[(o + 2) * W + j] * xm0 + g[(o + 3) * W + j] * xm1 + g[(o + 5) * W + j] * r
        )
        g[(db + D_RATE) * W + j] = rate
        g[(db + D_MU) * W + j] = mu
        g[(db + D_THETA) * W + j] = theta


@njit(cache=True, inline="always")
def _axis_law_of(g: np.ndarray, axis: int, law: int, rc: int, dt: float) -> None:
    """:func:`_axis_law` with the law as a constant in each branch (one loop per law)."""
    if law == 0:
        _axis_law(g, axis, 0, rc, dt)
    elif law == 1:
        _axis_law(g, axis, 1, rc, dt)
    elif law == 2:
        _axis_law(g, axis, 2, rc, dt)
    elif law == 3:
        _axis_law(g, axis, 3, rc, dt)
    elif law == 4:
        _axis_law(g, axis, 4, rc, dt)
    elif law == 5:
        _axis_law(g, axis, 5, rc, dt)
    else:
        _axis_law(g, axis, 6, rc, dt)


@lane_hot
def _roll_lanes(g: np.ndarray, law: int, dt: float) -> None:
    """The roll axis of every lane (one function per axis: its rows are constants)."""
    _axis_front(g, 0, G_MEAS + 0, G_MEAS + 1, G_R + 0)
    _axis_law_of(g, 0, law, G_R + 0, dt)


@lane_hot
def _pitch_lanes(g: np.ndarray, law: int, dt: float) -> None:
    """The pitch axis of every lane."""
    _axis_front(g, 1, G_MEAS + 2, G_MEAS + 3, G_R + 1)
    _axis_law_of(g, 1, law, G_R + 1, dt)


@lane_hot
def _yaw_lanes(g: np.ndarray, law: int, dt: float) -> None:
    """The yaw axis of every lane (its angle: the unwrapped yaw of the state)."""
    _axis_front(g, 2, G_ST + S_YAW_UNWRAP, G_MEAS + 5, G_R + 2)
    _axis_law_of(g, 2, law, G_R + 2, dt)


@lane_hot
def _control_lanes(g: np.ndarray, laws: np.ndarray, dt: float) -> None:
    """control_step_into for every lane (an adapting step on a good sample)."""
    W = LANES
    # yaw unwrap: the raw step, wrapped where it leaves [-π, π) (rare: scalar)
    for j in range(W):
        g[G_DPSI * W + j] = g[(G_MEAS + M_PSI) * W + j] - g[(G_ST + S_YAW_RAW) * W + j]
    for j in range(W):
        d = g[G_DPSI * W + j]
        if not (-math.pi <= d < math.pi):
            g[G_DPSI * W + j] = wrap_pi(d)
    for j in range(W):
        psi = g[(G_ST + S_YAW_UNWRAP) * W + j] + g[G_DPSI * W + j]
        g[(G_ST + S_YAW_RAW) * W + j] = g[(G_MEAS + M_PSI) * W + j]
        g[(G_ST + S_YAW_UNWRAP) * W + j] = psi
        phi_d = g[(G_MEAS + 1) * W + j]
        theta_d = g[(G_MEAS + 3) * W + j]
        psi_d = g[(G_MEAS + 5) * W + j]
        g[(G_DIAG + D_PHI) * W + j] = theta_d * psi_d
        g[(G_DIAG + N_DA + D_PHI) * W + j] = phi_d * psi_d
        g[(G_DIAG + 2 * N_DA + D_PHI) * W + j] = phi_d * theta_d
    _roll_lanes(g, int(laws[0]), dt)
    _pitch_lanes(g, int(laws[1]), dt)
    _yaw_lanes(g, int(laws[2]), dt)
    # altitude_pid
    for j in range(W):
        e = g[(G_R + R_Z) * W + j] - g[(G_MEAS + M_Z) * W + j]
        i_term = g[(G_ST + S_PID_I) * W + j]
        acc = (
            g[(G_ALT + A_KP) * W + j] * e
            + g[(G_ALT + A_KI) * W + j] * i_term
            - g[(G_ALT + A_KD) * W + j] * g[(G_MEAS + M_Z_D) * W + j]
        )
        _s, c_a = sincos(g[(G_MEAS + M_PHI) * W + j])
        _s, c_b = sincos(g[(G_MEAS + M_THETA) * W + j])
        tilt = c_a * c_b
        min_cos = g[(G_ALT + A_MIN_COS) * W + j]
        tilt = min_cos if tilt < min_cos else tilt
        f_raw = g[(G_ALT + A_MASS) * W + j] * (g[(G_ALT + A_G) * W + j] + acc) / tilt
        f_max = g[(G_ALT + A_F_MAX) * W + j]
        f_min = g[(G_ALT + A_F_MIN) * W + j]
        f = f_max if f_raw > f_max else (f_min if f_raw < f_min else f_raw)
        winding_up = (f_raw > f_max and e > 0.0) or (f_raw < f_min and e < 0.0)
        i_new = i_term + e * dt
        i_max = g[(G_ALT + A_I_MAX) * W + j]
        i_min = g[(G_ALT + A_I_MIN) * W + j]
        i_new = i_max if i_new > i_max else (i_min if i_new < i_min else i_new)
        i_term = i_term if winding_up else i_new
        g[(G_ST + S_PID_I) * W + j] = i_term
        g[(G_U + U_F) * W + j] = f
        g[(G_DIAG + D_ALT_E) * W + j] = e
        g[(G_DIAG + D_ALT_I) * W + j] = i_term
        g[(G_DIAG + D_F_RAW) * W + j] = f_raw


@njit(cache=True, inline="always")
def _track_axis(g: np.ndarray, i: int) -> None:
    """scoring.track_theta_peak and track_extended of axis i (a constant where inlined:
    the rows' offsets are then constants LLVM can tell apart)."""
    W = LANES
    for j in range(W):
        th = g[(G_DIAG + N_DA * i + D_THETA) * W + j]
        a = abs(th)
        mp = (G_MT + MT_MAX_THETA_ABS + i) * W + j
        g[mp] = a if a > g[mp] else g[mp]
        v = g[(G_ST + S_THETA + i) * W + j]
        lo = (G_MT + MT_EXT_MIN + N_EXT * i + 3) * W + j
        hi = (G_MT + MT_EXT_MAX + N_EXT * i + 3) * W + j
        g[lo] = v if v < g[lo] else g[lo]
        g[hi] = v if v > g[hi] else g[hi]


@lane_hot
def _track_lanes(g: np.ndarray) -> None:
    """scoring.track_theta_peak and track_extended (the paper's axes: only Θ̂ moves)."""
    _track_axis(g, 0)
    _track_axis(g, 1)
    _track_axis(g, 2)


@njit(cache=True, inline="always")
def _sample_axis(g: np.ndarray, i: int, past_sup: bool) -> None:
    """accumulate_sample's sums and sup norms of axis i."""
    W = LANES
    for j in range(W):
        en = g[(G_DIAG + N_DA * i + D_ENORM) * W + j]
        th = g[(G_DIAG + N_DA * i + D_THETA) * W + j] - g[(G_TI + i) * W + j]
        g[(G_MT + MT_SUM_E2 + i) * W + j] += en * en
        g[(G_MT + MT_SUM_TH2 + i) * W + j] += th * th
        se = (G_MT + MT_SUP_E + i) * W + j
        g[se] = en if (past_sup and en > g[se]) else g[se]
        st = (G_MT + MT_SUP_TH + i) * W + j
        a = abs(th)
        g[st] = a if (past_sup and a > g[st]) else g[st]


@njit(cache=True, inline="always")
def _truth_axis(g: np.ndarray, i: int, past_sup: bool) -> None:
    """accumulate_truth of axis i."""
    W = LANES
    b = G_DIAG + N_DA * i
    for j in range(W):
        t0 = g[(G_X + 2 * i) * W + j] - g[(b + D_XM0) * W + j]
        t1 = g[(G_X + 2 * i + 1) * W + j] - g[(b + D_XM1) * W + j]
        et2 = t0 * t0 + t1 * t1
        g[(G_MT + MT_SUM_ET2 + i) * W + j] += et2
        g[(G_MT + MT_SUM_ET_ANG2 + i) * W + j] += t0 * t0
        sp = (G_MT + MT_SUP_ET + i) * W + j
        g[sp] = et2 if (past_sup and et2 > g[sp]) else g[sp]
        n0 = g[(G_MEAS + 2 * i) * W + j] - g[(G_X + 2 * i) * W + j]
        n1 = g[(G_MEAS + 2 * i + 1) * W + j] - g[(G_X + 2 * i + 1) * W + j]
        g[(G_MT + MT_SUM_N2 + i) * W + j] += n0 * n0 + n1 * n1
        un = g[(b + D_UNOM) * W + j]
        ua = g[(b + D_UAD) * W + j]
        g[(G_MT + MT_SUM_UNOM2 + i) * W + j] += un * un
        g[(G_MT + MT_SUM_UAD2 + i) * W + j] += ua * ua
        g[(G_MT + MT_SUM_ABS_EPB + i) * W + j] += abs(g[(b + D_EPB) * W + j])
        ph = g[(b + D_PHI) * W + j]
        g[(G_MT + MT_SUM_PHI2 + i) * W + j] += ph * ph
        mu = g[(b + D_MU) * W + j]
        g[(G_MT + MT_SUM_MU + i) * W + j] += mu
        g[(G_MT + MT_N_MU_OFF + i) * W + j] += 1.0 if mu <= 0.0 else 0.0
        g[(G_MT + MT_N_MU_FULL + i) * W + j] += 1.0 if (mu > 0.0 and mu >= 1.0) else 0.0


@lane_hot
def _sample_lanes(g: np.ndarray, past_sup: bool, truth_on: bool) -> None:
    """scoring.accumulate_sample (and accumulate_truth when ``truth_on``) for every lane,
    in its order of accumulation (each sum sees the same additions)."""
    W = LANES
    for j in range(W):
        g[(G_MT + MT_N) * W + j] += 1.0
    _sample_axis(g, 0, past_sup)
    _sample_axis(g, 1, past_sup)
    _sample_axis(g, 2, past_sup)
    for j in range(W):
        ez = g[(G_R + R_Z) * W + j] - g[(G_X + X_Z) * W + j]
        g[(G_MT + MT_ALT_SUM_E2) * W + j] += ez * ez
    if not truth_on:
        return
    for j in range(W):
        g[(G_MT + MT_N_TRUTH) * W + j] += 1.0
    _truth_axis(g, 0, past_sup)
    _truth_axis(g, 1, past_sup)
    _truth_axis(g, 2, past_sup)


@lane_hot
def run_lane_group(
    pl: np.ndarray,
    axp: np.ndarray,
    alt: np.ndarray,
    theta0: np.ndarray,
    theta_ideal: np.ndarray,
    cp: np.ndarray,
    nm: np.ndarray,
    x0: np.ndarray,
    tm: np.ndarray,
    laws: np.ndarray,
    same_cp: bool,
    metrics: np.ndarray,
    rngs: np.ndarray,
    g: np.ndarray,
    drs: np.ndarray,
    work: np.ndarray,
    scratch: np.ndarray,
    ctr: np.ndarray,
    live: np.ndarray,
    left: np.ndarray,
) -> None:
    """LANES runs of :func:`~quadmrac_offboard.experiments.kernel.run_kernel` (no trace):
    per-run inputs with a leading lane axis of LANES, ``laws`` the update law of each axis
    (the same on every lane), ``same_cp`` whether every lane has the command of lane 0.
    ``metrics`` (LANES, N_MT) and the generators ``rngs`` are written. Buffers: ``g``
    (G_SIZE,), ``drs`` (LANES, N_DR), ``work`` WORK_SHAPE, ``scratch`` SCRATCH_SHAPE and
    ``ctr``, ``live`` (LANES,) uint64, ``left`` (2,) int64 (zeroed or not: everything is set
    here)."""
    W = LANES
    n_steps = int(tm[TM_N_STEPS])
    ctrl_every = int(tm[TM_CTRL_EVERY])
    dt = tm[TM_DT]
    metric_every = int(tm[TM_METRIC_EVERY])
    sup_start = int(tm[TM_SUP_START])
    truth_on = tm[TM_TRUTH] != 0.0
    ctrl_dt = dt * ctrl_every
    state = scratch[0, :N_STATE]
    xb = scratch[1, :N_X]
    ub = scratch[2, :4]
    zb = scratch[3, :6]
    r4 = scratch[4, :N_R]
    meas = scratch[5, :N_MEAS]
    for i in range(g.shape[0]):
        g[i] = 0.0
    for j in range(W):
        for q in range(N_PL):
            g[(G_PL + q) * W + j] = pl[j, q]
        for a in range(3):
            for q in range(N_AXP):
                g[(G_AXP + N_AXP * a + q) * W + j] = axp[j, a, q]
            g[(G_TI + a) * W + j] = theta_ideal[j, a]
        for q in range(N_ALTP):
            g[(G_ALT + q) * W + j] = alt[j, q]
        for q in range(N_X):
            g[(G_X + q) * W + j] = x0[j, q]
        for q in range(N_DR):
            drs[j, q] = 0.0
        # the start of run_kernel: reference models at the rest state (no noise yet);
        # the first control step's transition (control_step_into computes it there)
        for q in range(N_MEAS):
            meas[q] = x0[j, q] + 0.0  # run_kernel's first measure(): no noise drawn yet
        reset_state(state, meas, theta0[j])
        _ref_model_transition(axp[j], state, ctrl_dt)
        for q in range(N_STATE):
            g[(G_ST + q) * W + j] = state[q]
    alive = W  # lanes still running; live[j] = 1 for each of them
    vector_draws = uniform_noise(nm)
    left[0] = 0
    left[1] = 0
    for j in range(W):
        ctr[j] = rngs[j, 0]
        live[j] = 1
        for q in range(N_NM):
            g[(G_NM + q) * W + j] = nm[j, q]
    # countdowns to the next control step and sample: k % n == 0 without a division
    ctrl_left = 1
    metric_left = 1
    for k in range(n_steps):
        t = k * dt
        if vector_draws:
            draws_lanes(k, g, G_NM, G_DR, ctr, live, rngs, left)
        else:
            for j in range(W):
                if live[j]:
                    draws_at(k, rngs[j], nm[j], drs[j])
                for q in range(N_DR):
                    g[(G_DR + q) * W + j] = drs[j, q]
        ctrl_left -= 1
        if ctrl_left == 0:
            ctrl_left = ctrl_every
            for j in range(W):
                if j == 0 or not same_cp:
                    command_at(cp[j], t, r4)
                for c in range(N_R):
                    g[(G_R + c) * W + j] = r4[c]
            for q in range(N_MEAS):
                for j in range(W):
                    noise = g[(G_DR + DR_NOISE + q) * W + j]
                    g[(G_MEAS + q) * W + j] = g[(G_X + q) * W + j] + noise
            _control_lanes(g, laws, ctrl_dt)
            _track_lanes(g)
        metric_left -= 1
        if metric_left == 0:
            metric_left = metric_every
            _sample_lanes(g, k >= sup_start, truth_on)
        _plant_lanes(g, dt)
        # the lanes the vector step does not cover, and the end of runs: rare, so first
        # one pass over the flags
        rare = False
        for j in range(W):
            rare |= g[G_REDO * W + j] > 0.0 or (g[G_FIN * W + j] != 0.0 and live[j] != 0)
        if not rare:
            continue
        for j in range(W):
            if g[G_REDO * W + j] > 0.0:
                for q in range(N_X):
                    xb[q] = g[(G_XP + q) * W + j]
                for q in range(4):
                    ub[q] = g[(G_U + q) * W + j]
                for q in range(6):
                    zb[q] = g[(G_DR + DR_ZETA + q) * W + j]
                rk4_step(pl[j], xb, ub, zb, dt, work)
                fin = 0.0
                for q in range(N_X):
                    g[(G_X + q) * W + j] = xb[q]
                    fin += xb[q] - xb[q]  # 0 when finite, NaN otherwise
                g[G_FIN * W + j] = fin
        for j in range(W):
            if g[G_FIN * W + j] != 0.0 and live[j]:
                alive -= 1
                live[j] = 0
                for q in range(N_MT):
                    metrics[j, q] = g[(G_MT + q) * W + j]
                metrics[j, MT_DIVERGED] = 1.0
                metrics[j, MT_T_END] = (k + 1) * dt
        if alive == 0:
            break
    if vector_draws:
        for j in range(W):
            rngs[j, 0] = ctr[j]
    if alive == 0:
        return
    for j in range(W):
        if live[j]:
            for q in range(N_MT):
                metrics[j, q] = g[(G_MT + q) * W + j]
            for i in range(3):
                metrics[j, MT_THETA_FINAL + i] = g[(G_ST + S_THETA + i) * W + j]
            metrics[j, MT_Z_FINAL] = g[(G_X + X_Z) * W + j]
            metrics[j, MT_T_END] = n_steps * dt


@njit(cache=True, parallel=True)
def run_lanes(
    pl: np.ndarray,
    axp: np.ndarray,
    alt: np.ndarray,
    theta0: np.ndarray,
    theta_ideal: np.ndarray,
    cp: np.ndarray,
    nm: np.ndarray,
    x0: np.ndarray,
    tm: np.ndarray,
    laws: np.ndarray,
    same_cp: np.ndarray,
    metrics: np.ndarray,
    rngs: np.ndarray,
) -> None:
    """Lane groups in parallel: every per-run input has a leading run axis whose length
    is a multiple of LANES (group i = runs LANES i ... LANES i + LANES - 1); ``laws`` and
    ``same_cp`` have one row per group."""
    n_groups = metrics.shape[0] // LANES
    for i in prange(n_groups):
        a = i * LANES
        b = a + LANES
        run_lane_group(
            pl[a:b],
            axp[a:b],
            alt[a:b],
            theta0[a:b],
            theta_ideal[a:b],
            cp[a:b],
            nm[a:b],
            x0[a:b],
            tm,
            laws[i],
            same_cp[i],
            metrics[a:b],
            rngs[a:b],
            np.zeros(G_SIZE),
            np.zeros((LANES, N_DR)),
            np.zeros(WORK_SHAPE),
            np.zeros(SCRATCH_SHAPE),
            np.zeros(LANES, np.uint64),
            np.zeros(LANES, np.uint64),
            np.zeros(2, np.int64),
        )
