"""The paper's quadrotor: equations (9)-(12), rotor mixing (8), rotor limits and lag.

``derivatives`` is the pure f(x, inputs, params) -> ẋ; ``rk4_step`` integrates it over
one fixed step with the inputs held. Parameters travel as a flat float64 vector
(``PL_*`` indices) so the same compiled code serves batch runs and the live simulator.

State (N_X = 12): φ, φ̇, θ, θ̇, ψ, ψ̇, z, ż (z up) and the four rotor speeds ϖ1..ϖ4 (rad/s).
Input: the controller's [F (N), τx, τy (differential thrust, N), τz (N·m)].
ζ (6 values): the process perturbation of (18), added to (angle, rate) derivatives per axis.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from quadmrac_offboard.common.jit import hot

X_PHI, X_PHI_D, X_THETA, X_THETA_D, X_PSI, X_PSI_D, X_Z, X_Z_D = range(8)
X_W = 8  # first rotor speed
N_X = 12

(
    PL_MASS,
    PL_ARM,
    PL_JX,
    PL_JY,
    PL_JZ,
    PL_G,
    PL_B,
    PL_KAPPA,
    PL_JR,
    PL_W_MIN,
    PL_W_MAX,
    PL_TAU_M,
    PL_MODEL,
    PL_GYRO,
    PL_GROUND,
    # Derived coefficients (filled by refresh_derived): saves divisions in the hot loop.
    PL_CX,  # (Jy - Jz)/Jx
    PL_CY,  # (Jz - Jx)/Jy
    PL_CZ,  # (Jx - Jy)/Jz
    PL_RX,  # Jr/Jx
    PL_RY,  # Jr/Jy
    PL_LX,  # l/Jx
    PL_LY,  # l/Jy
    PL_IZ,  # 1/Jz
    PL_IM,  # 1/m
    # Rotor efficiencies (1 = nominal): a damaged rotor makes η ϖ² of thrust and torque,
    # which the mixing (8) does not know (a fault, not a model change).
    PL_ETA1,
    PL_ETA2,
    PL_ETA3,
    PL_ETA4,
    PL_IB,  # 1/b (derived)
    PL_B_KAPPA,  # b/κ (derived)
) = range(30)
N_PL = 30

MODEL_FULL = 0  # (9)-(12) driven through the rotor mixing (8), limits and optional lag
MODEL_DECENTRALIZED = 1  # (18)-(20): u goes straight in, no gyroscopic term, no limits


@hot
def rotor_speed_command(p: np.ndarray, u: np.ndarray, w_out: np.ndarray) -> None:
    """Invert the mixing (8) for rotor speeds, each clipped to [ϖmin, ϖmax].

    With Fi = b ϖi²: F = ΣFi, τx = F4 - F2, τy = F3 - F1, τz = (κ/b)(F1 - F2 + F3 - F4).
    """
    ib = p[PL_IB]
    f = u[0]
    y = u[3] * p[PL_B_KAPPA]
    s13 = 0.5 * (f + y)
    s24 = 0.5 * (f - y)
    fi0 = 0.5 * (s13 - u[2])
    fi2 = 0.5 * (s13 + u[2])
    fi1 = 0.5 * (s24 - u[1])
    fi3 = 0.5 * (s24 + u[1])
    w2min = p[PL_W_MIN] * p[PL_W_MIN]
    w2max = p[PL_W_MAX] * p[PL_W_MAX]
    for i, fi in enumerate((fi0, fi1, fi2, fi3)):
        w2 = fi * ib
        if w2 < w2min:
            w2 = w2min
        elif w2 > w2max:
            w2 = w2max
        w_out[i] = math.sqrt(w2)


@hot
def refresh_derived(p: np.ndarray) -> None:
    """Recompute the derived coefficients after a change of m, l, J or Jr (e.g. mid-flight)."""
    jx = p[PL_JX]
    jy = p[PL_JY]
    jz = p[PL_JZ]
    p[PL_CX] = (jy - jz) / jx
    p[PL_CY] = (jz - jx) / jy
    p[PL_CZ] = (jx - jy) / jz
    p[PL_RX] = p[PL_JR] / jx
    p[PL_RY] = p[PL_JR] / jy
    p[PL_LX] = p[PL_ARM] / jx
    p[PL_LY] = p[PL_ARM] / jy
    p[PL_IZ] = 1.0 / jz
    p[PL_IM] = 1.0 / p[PL_MASS]
    p[PL_IB] = 1.0 / p[PL_B]
    p[PL_B_KAPPA] = p[PL_B] / p[PL_KAPPA]


@njit(cache=True, inline="always")
def rotor_forces(
    p: np.ndarray, w1: float, w2: float, w3: float, w4: float
) -> tuple[float, float, float, float, float]:
    """(F, τx, τy, τz, ϖr) of (8) from rotor speeds, each rotor at its efficiency η."""
    b = p[PL_B]
    q1 = p[PL_ETA1] * w1 * w1
    q2 = p[PL_ETA2] * w2 * w2
    q3 = p[PL_ETA3] * w3 * w3
    q4 = p[PL_ETA4] * w4 * w4
    wr = (-w1 + w2 - w3 + w4) if p[PL_GYRO] != 0.0 else 0.0
    return (
        b * (q1 + q2 + q3 + q4),
        b * (q4 - q2),
        b * (q3 - q1),
        p[PL_KAPPA] * (q1 - q2 + q3 - q4),
        wr,
    )


@njit(cache=True, inline="always")
def _rigid_rates(
    p: np.ndarray,
    f: float,
    tx: float,
    ty: float,
    tz: float,
    wr: float,
    zeta: np.ndarray,
    tilt: float,
    phi_d: float,
    theta_d: float,
    psi_d: float,
    z_d: float,
) -> tuple[float, float, float, float, float, float, float, float]:
    """The eight rigid-body rates of (9)-(12) / (18)-(20) plus ζ, for given forces and
    torques (scalars only); ``tilt`` is cos θ cos φ at that attitude. The one statement of
    the equations: :func:`derivatives` and the held-force RK4 both evaluate them here."""
    return (
        phi_d + zeta[0],
        p[PL_CX] * theta_d * psi_d - p[PL_RX] * wr * theta_d + p[PL_LX] * tx + zeta[1],
        theta_d + zeta[2],
        p[PL_CY] * phi_d * psi_d + p[PL_RY] * wr * phi_d + p[PL_LY] * ty + zeta[3],
        psi_d + zeta[4],
        p[PL_CZ] * theta_d * phi_d + p[PL_IZ] * tz + zeta[5],
        z_d,
        -p[PL_G] + tilt * f * p[PL_IM],
    )


@njit(cache=True, fastmath=True, inline="always")
def derivatives(
    p: np.ndarray,
    x: np.ndarray,
    w_cmd: np.ndarray,
    u: np.ndarray,
    zeta: np.ndarray,
    xdot: np.ndarray,
) -> None:
    """ẋ of (9)-(12) (full) or (18)-(20) (decentralized), plus ζ, written into ``xdot``."""
    if p[PL_MODEL] == MODEL_DECENTRALIZED:
        f = u[0]
        tx = u[1]
        ty = u[2]
        tz = u[3]
        wr = 0.0
        for i in range(4):
            xdot[X_W + i] = 0.0
    else:
        tau = p[PL_TAU_M]
        if tau > 0.0:
            for i in range(4):
                xdot[X_W + i] = (w_cmd[i] - x[X_W + i]) / tau
            w1 = x[X_W]
            w2 = x[X_W + 1]
            w3 = x[X_W + 2]
            w4 = x[X_W + 3]
        else:
            for i in range(4):
                xdot[X_W + i] = 0.0
            w1 = w_cmd[0]
            w2 = w_cmd[1]
            w3 = w_cmd[2]
            w4 = w_cmd[3]
        f, tx, ty, tz, wr = rotor_forces(p, w1, w2, w3, w4)
    tilt = math.cos(x[X_THETA]) * math.cos(x[X_PHI])
    (
        xdot[X_PHI],
        xdot[X_PHI_D],
        xdot[X_THETA],
        xdot[X_THETA_D],
        xdot[X_PSI],
        xdot[X_PSI_D],
        xdot[X_Z],
        xdot[X_Z_D],
    ) = _rigid_rates(
        p, f, tx, ty, tz, wr, zeta, tilt, x[X_PHI_D], x[X_THETA_D], x[X_PSI_D], x[X_Z_D]
    )


@njit(cache=True, inline="always")
def _cos_shifted(c: float, s: float, a: float, d: float) -> float:
    """cos(a + d) from c = cos a and s = sin a.

    An RK4 stage moves an angle by d = h·rate, a milliradian or so: the rotation by d,
    with d's sine and cosine as series (truncation below 1e-18 for |d| <= 0.02), costs a
    few multiplications instead of a libm call, and libm's cosine was the largest part
    of the plant's step. Larger d (above 40 rad/s at 1 kHz: a tumbling run) takes libm."""
    if abs(d) > 0.02:
        return math.cos(a + d)
    d2 = d * d
    cd = 1.0 + d2 * (-0.5 + d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)))
    sd = d * (1.0 + d2 * (-1.0 / 6.0 + d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))))
    return c * cd - s * sd


@hot
def _rk4_held_forces(
    p: np.ndarray, x: np.ndarray, u: np.ndarray, zeta: np.ndarray, dt: float, w_cmd: np.ndarray
) -> None:
    """RK4 of the eight rigid-body states when the forces are constant over the step.

    Without motor lag the rotor speeds are algebraic in u, so thrust, torques and the
    gyroscopic ϖr are the same at all four stages: computed once, and the stages carry only
    scalars (three times faster than the general path, which recomputes them per stage).
    Same equations as :func:`derivatives`; tests/test_plant.py checks the two agree.
    """
    if p[PL_MODEL] == MODEL_DECENTRALIZED:
        f = u[0]
        tx = u[1]
        ty = u[2]
        tz = u[3]
        wr = 0.0
    else:
        rotor_speed_command(p, u, w_cmd)
        f, tx, ty, tz, wr = rotor_forces(p, w_cmd[0], w_cmd[1], w_cmd[2], w_cmd[3])
    x0 = x[X_PHI]
    x1 = x[X_PHI_D]
    x2 = x[X_THETA]
    x3 = x[X_THETA_D]
    x4 = x[X_PSI]
    x5 = x[X_PSI_D]
    x6 = x[X_Z]
    x7 = x[X_Z_D]
    h = 0.5 * dt
    c_phi = math.cos(x0)
    s_phi = math.sin(x0)
    c_th = math.cos(x2)
    s_th = math.sin(x2)
    a0, a1, a2, a3, a4, a5, a6, a7 = _rigid_rates(
        p, f, tx, ty, tz, wr, zeta, c_th * c_phi, x1, x3, x5, x7
    )
    tilt = _cos_shifted(c_th, s_th, x2, h * a2) * _cos_shifted(c_phi, s_phi, x0, h * a0)
    b0, b1, b2, b3, b4, b5, b6, b7 = _rigid_rates(
        p, f, tx, ty, tz, wr, zeta, tilt, x1 + h * a1, x3 + h * a3, x5 + h * a5, x7 + h * a7
    )
    tilt = _cos_shifted(c_th, s_th, x2, h * b2) * _cos_shifted(c_phi, s_phi, x0, h * b0)
    c0, c1, c2, c3, c4, c5, c6, c7 = _rigid_rates(
        p, f, tx, ty, tz, wr, zeta, tilt, x1 + h * b1, x3 + h * b3, x5 + h * b5, x7 + h * b7
    )
    tilt = _cos_shifted(c_th, s_th, x2, dt * c2) * _cos_shifted(c_phi, s_phi, x0, dt * c0)
    d0, d1, d2, d3, d4, d5, d6, d7 = _rigid_rates(
        p, f, tx, ty, tz, wr, zeta, tilt, x1 + dt * c1, x3 + dt * c3, x5 + dt * c5, x7 + dt * c7
    )
    s = dt / 6.0
    x[X_PHI] = x0 + s * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
    x[X_PHI_D] = x1 + s * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
    x[X_THETA] = x2 + s * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
    x[X_THETA_D] = x3 + s * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
    x[X_PSI] = x4 + s * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
    x[X_PSI_D] = x5 + s * (a5 + 2.0 * b5 + 2.0 * c5 + d5)
    x[X_Z] = x6 + s * (a6 + 2.0 * b6 + 2.0 * c6 + d6)
    x[X_Z_D] = x7 + s * (a7 + 2.0 * b7 + 2.0 * c7 + d7)
    if p[PL_MODEL] != MODEL_DECENTRALIZED:  # (18)-(20) has no rotors: left as they are
        for i in range(4):
            x[X_W + i] = w_cmd[i]


@hot
def rk4_general(
    p: np.ndarray,
    x: np.ndarray,
    u: np.ndarray,
    zeta: np.ndarray,
    dt: float,
    work: np.ndarray,
) -> None:
    """RK4 over all N_X states through :func:`derivatives` (any model, lag or not)."""
    w_cmd = work[5, 0:4]
    if p[PL_MODEL] != MODEL_DECENTRALIZED:
        rotor_speed_command(p, u, w_cmd)
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    y = work[4]
    n = x.shape[0]
    derivatives(p, x, w_cmd, u, zeta, k1)
    for i in range(n):
        y[i] = x[i] + 0.5 * dt * k1[i]
    derivatives(p, y, w_cmd, u, zeta, k2)
    for i in range(n):
        y[i] = x[i] + 0.5 * dt * k2[i]
    derivatives(p, y, w_cmd, u, zeta, k3)
    for i in range(n):
        y[i] = x[i] + dt * k3[i]
    derivatives(p, y, w_cmd, u, zeta, k4)
    for i in range(n):
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    if p[PL_MODEL] != MODEL_DECENTRALIZED and p[PL_TAU_M] <= 0.0:
        for i in range(4):
            x[X_W + i] = w_cmd[i]


@hot
def rk4_step(
    p: np.ndarray,
    x: np.ndarray,
    u: np.ndarray,
    zeta: np.ndarray,
    dt: float,
    work: np.ndarray,
) -> None:
    """Advance ``x`` in place by ``dt`` with u and ζ held; ``work`` is (6, N_X) scratch.

    The rotor speed command is computed once per step from u (the motors' ESC input is
    sampled). Without motor lag the rotor speeds are algebraic and are stored as commanded.
    Ground: z is kept >= 0 with no downward speed on the ground.
    """
    if p[PL_MODEL] == MODEL_DECENTRALIZED or p[PL_TAU_M] <= 0.0:
        _rk4_held_forces(p, x, u, zeta, dt, work[5])
    else:
        rk4_general(p, x, u, zeta, dt, work)
    if p[PL_GROUND] != 0.0 and x[X_Z] < 0.0:
        x[X_Z] = 0.0
        if x[X_Z_D] < 0.0:
            x[X_Z_D] = 0.0


def ideal_theta(p: np.ndarray) -> np.ndarray:
    """Θ of the decentralized model (PAPER.md §2 table): ((Jy-Jz)/l, (Jz-Jx)/l, Jx-Jy)."""
    return np.array(
        [
            (p[PL_JY] - p[PL_JZ]) / p[PL_ARM],
            (p[PL_JZ] - p[PL_JX]) / p[PL_ARM],
            p[PL_JX] - p[PL_JY],
        ]
    )


def control_effectiveness(p: np.ndarray) -> np.ndarray:
    """Λ per axis: (l/Jx, l/Jy, 1/Jz)."""
    return np.array([p[PL_ARM] / p[PL_JX], p[PL_ARM] / p[PL_JY], 1.0 / p[PL_JZ]])


def plant_vector(
    *,
    mass_kg: float,
    arm_m: float,
    jx_kgm2: float,
    jy_kgm2: float,
    jz_kgm2: float,
    g_mps2: float,
    thrust_coeff: float,
    drag_coeff: float,
    rotor_inertia_kgm2: float,
    rotor_min_rad_s: float,
    rotor_max_rad_s: float,
    motor_tau_s: float,
    model: str,
    gyroscopic: bool,
    ground: bool,
) -> np.ndarray:
    """The flat parameter vector of :func:`derivatives` from named, unit-carrying values."""
    p = np.zeros(N_PL)
    p[PL_MASS] = mass_kg
    p[PL_ARM] = arm_m
    p[PL_JX] = jx_kgm2
    p[PL_JY] = jy_kgm2
    p[PL_JZ] = jz_kgm2
    p[PL_G] = g_mps2
    p[PL_B] = thrust_coeff
    p[PL_KAPPA] = drag_coeff
    p[PL_JR] = rotor_inertia_kgm2
    p[PL_W_MIN] = rotor_min_rad_s
    p[PL_W_MAX] = rotor_max_rad_s
    p[PL_TAU_M] = motor_tau_s
    if model not in ("full", "decentralized"):
        raise ValueError(f"plant model must be 'full' or 'decentralized', got {model!r}")
    p[PL_MODEL] = MODEL_FULL if model == "full" else MODEL_DECENTRALIZED
    p[PL_GYRO] = 1.0 if gyroscopic else 0.0
    p[PL_GROUND] = 1.0 if ground else 0.0
    p[PL_ETA1 : PL_ETA4 + 1] = 1.0
    refresh_derived(p)
    return p


def hover_rotor_speed(p: np.ndarray) -> float:
    """ϖ at which four rotors carry the weight."""
    return float(np.sqrt(p[PL_MASS] * p[PL_G] / (4.0 * p[PL_B])))
