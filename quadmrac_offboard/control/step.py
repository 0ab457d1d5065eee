"""The one control step: (state, measurement, command, dt) -> (setpoint, new state, diag).

Three MRACs (roll, pitch, yaw: (28)-(29) with the configured update law, the reference
model (23) integrated inside) and the altitude PID. ``control_step_into`` is the single
implementation; ``control_step`` is its allocating, functional form. The batch simulator,
the online controller and tlog replay all end up here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from quadmrac_offboard.common.jit import hot
from quadmrac_offboard.control.actuator_model import (
    actuator_command,
    actuator_observe,
    actuator_resync,
)
from quadmrac_offboard.control.axis_out import advance_reference, write_diag
from quadmrac_offboard.control.extended_law import extended_axis_step
from quadmrac_offboard.control.laws import (
    LAW_PROJECTION,
    clip_to_ball,
    law_rate,
    leak_coefficient,
)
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
    AX_PITCH,
    AX_ROLL,
    AX_YAW,
    C_FREEZE,
    C_R_PITCH,
    C_R_ROLL,
    C_R_YAW,
    C_Z_REF,
    D_ALT_E,
    D_ALT_I,
    D_F_RAW,
    D_MEAS_BAD,
    M_PHI,
    M_PHI_D,
    M_PSI,
    M_PSI_D,
    M_THETA,
    M_THETA_D,
    M_Z,
    M_Z_D,
    N_DIAG,
    N_MEAS,
    N_STATE,
    N_U,
    P_ADAPT_DT_MAX,
    P_AM00,
    P_AM01,
    P_AM10,
    P_AM11,
    P_ANGLE_K,
    P_BM0,
    P_BM1,
    P_DELTA,
    P_E0,
    P_EPS,
    P_GAMMA,
    P_KR,
    P_KX0,
    P_KX1,
    P_LAW,
    P_LEAK_IMPLICIT,
    P_PB0,
    P_PB1,
    P_SIGMA,
    P_STRUCT,
    P_THETA_MAX,
    P_U_MAX,
    P_U_MIN,
    S_ANGLE_EST,
    S_INIT,
    S_PID_I,
    S_RM,
    S_RM_DT,
    S_THETA,
    S_U_LAST,
    S_XM,
    S_YAW_RAW,
    S_YAW_UNWRAP,
    U_F,
    U_TX,
    U_TY,
    U_TZ,
)

TWO_PI = 2.0 * math.pi


@hot
def wrap_pi(a: float) -> float:
    """Angle to [-π, π)."""
    if -math.pi <= a < math.pi:
        return a  # the usual case, and exact (the modulo form rounds)
    return (a + math.pi) % TWO_PI - math.pi


@njit(cache=True, inline="always")
def _ref_model_transition(axp: np.ndarray, state: np.ndarray, dt: float) -> None:
    """Each axis's RK4 step of ẋm = Am xm + Bm r (r held) as xm+ = T xm + s r, for dt.

    For a linear system RK4 is exactly x+ = x + P (A x + B r) with P = h φ(hA),
    φ(M) = I + M/2 + M²/6 + M³/24; so T = I + P A and s = P B. The step applies T and s
    (ten operations a step instead of four dependent stages) and recomputes them only
    when dt changes: never in a batch run, at each jittered sample online. Cached in the
    controller state, so the result does not depend on whether the cache was hit."""
    for axis in range(3):
        a00 = axp[axis, P_AM00]
        a01 = axp[axis, P_AM01]
        a10 = axp[axis, P_AM10]
        a11 = axp[axis, P_AM11]
        # M = hA; M², M³
        m00 = dt * a00
        m01 = dt * a01
        m10 = dt * a10
        m11 = dt * a11
        q00 = m00 * m00 + m01 * m10
        q01 = m00 * m01 + m01 * m11
        q10 = m10 * m00 + m11 * m10
        q11 = m10 * m01 + m11 * m11
        c00 = q00 * m00 + q01 * m10
        c01 = q00 * m01 + q01 * m11
        c10 = q10 * m00 + q11 * m10
        c11 = q10 * m01 + q11 * m11
        # P = h (I + M/2 + M²/6 + M³/24)
        p00 = dt * (1.0 + m00 / 2.0 + q00 / 6.0 + c00 / 24.0)
        p01 = dt * (m01 / 2.0 + q01 / 6.0 + c01 / 24.0)
        p10 = dt * (m10 / 2.0 + q10 / 6.0 + c10 / 24.0)
        p11 = dt * (1.0 + m11 / 2.0 + q11 / 6.0 + c11 / 24.0)
        o = S_RM + 6 * axis
        state[o] = 1.0 + p00 * a00 + p01 * a10
        state[o + 1] = p00 * a01 + p01 * a11
        state[o + 2] = p10 * a00 + p11 * a10
        state[o + 3] = 1.0 + p10 * a01 + p11 * a11
        state[o + 4] = p00 * axp[axis, P_BM0] + p01 * axp[axis, P_BM1]
        state[o + 5] = p10 * axp[axis, P_BM0] + p11 * axp[axis, P_BM1]
    state[S_RM_DT] = dt


@njit(cache=True, inline="always")
def gyro_aided_angle(
    axp: np.ndarray, state: np.ndarray, axis: int, angle: float, rate: float, dt: float
) -> float:
    """The angle the law of ``axis`` sees: the measured one, or with P_ANGLE_K = k > 0 the
    complementary filter x̂+ = x̂ + dt·rate, then x̂ += (1 - e^(-k dt)) (angle - x̂).

    The rate passes at every frequency and the angle only below k: with a clean gyro and a
    noisy angle (the demo's 0.08 rad on every sample) the law's feedback no longer carries
    the angle noise into the torque (docs/extended_mrac.md, "Noise"). The exponential gain
    keeps the blend in (0, 1) for any dt, a long interval after lost samples included."""
    k = axp[axis, P_ANGLE_K]
    if k <= 0.0:
        return angle
    i = S_ANGLE_EST + axis
    est = state[i] + dt * rate
    est += (1.0 - math.exp(-k * dt)) * (angle - est)
    state[i] = est
    return est


@njit(cache=True, inline="always")
def axis_step(
    axp: np.ndarray,
    state: np.ndarray,
    axis: int,
    x0: float,
    x1: float,
    r: float,
    phi: float,
    dt: float,
    adapt: bool,
    diag: np.ndarray,
) -> float:
    """One axis of (28)-(33): returns u and updates Θ̂ and xm of ``axis`` in ``state``.

    ``axp`` is the whole (3, N_AXP) matrix: a row view per call would cost reference
    counting in the hot loop. An axis configured with the extended structure runs
    control/extended_law.py instead (the paper's path below is untouched by it)."""
    if axp[axis, P_STRUCT] != 0.0:
        return extended_axis_step(axp, state, axis, x0, x1, r, phi, dt, adapt, diag)
    ix = S_XM + 2 * axis
    it = S_THETA + axis
    xm0 = state[ix]
    xm1 = state[ix + 1]
    e0 = x0 - xm0
    e1 = x1 - xm1
    epb = e0 * axp[axis, P_PB0] + e1 * axp[axis, P_PB1]
    e_norm = math.sqrt(e0 * e0 + e1 * e1)
    theta = state[it]
    u_nom = axp[axis, P_KX0] * x0 + axp[axis, P_KX1] * x1 + axp[axis, P_KR] * r
    u_ad = -theta * phi
    u = u_nom + u_ad
    if u < axp[axis, P_U_MIN]:
        u = axp[axis, P_U_MIN]
    elif u > axp[axis, P_U_MAX]:
        u = axp[axis, P_U_MAX]
    mu = 0.0
    rate = 0.0
    if adapt:
        law = int(axp[axis, P_LAW])
        rate, mu = law_rate(
            law,
            theta,
            phi,
            epb,
            e_norm,
            axp[axis, P_GAMMA],
            axp[axis, P_SIGMA],
            axp[axis, P_E0],
            axp[axis, P_DELTA],
            axp[axis, P_THETA_MAX],
            axp[axis, P_EPS],
        )
        # Explicit Euler: the digital form of the continuous law. After lost samples the
        # interval is longer, but an Euler step of a law with Γ ≈ 1e4 over several periods
        # overshoots (a 40 ms gap threw Θ̂ to 7): adaptation integrates at most
        # P_ADAPT_DT_MAX, the reference model the whole interval.
        h = dt
        if axp[axis, P_ADAPT_DT_MAX] > 0.0 and h > axp[axis, P_ADAPT_DT_MAX]:
            h = axp[axis, P_ADAPT_DT_MAX]
        k = leak_coefficient(law, epb, axp[axis, P_GAMMA], axp[axis, P_SIGMA])
        if axp[axis, P_LEAK_IMPLICIT] != 0.0 and k > 0.0:
            # Θ̂̇ = g - kΘ̂ with the leakage taken at the new Θ̂: stable for any kh (explicit
            # Euler needs kh < 2; e-mod's k = Γσ|eᵀPB| reaches that when e is large, and
            # a rotor failure then made Θ̂ oscillate to NaN at 250 Hz).
            theta = (theta + h * (rate + k * theta)) / (1.0 + h * k)
        else:
            theta += h * rate
        if law == LAW_PROJECTION:
            theta = clip_to_ball(theta, axp[axis, P_THETA_MAX])
        state[it] = theta
        advance_reference(state, axis, ix, xm0, xm1, r)
    write_diag(diag, axis, phi, rate, e0, e1, e_norm, epb, mu, u_nom, u_ad, theta, xm0, xm1)
    return u


@njit(cache=True, inline="always")
def altitude_pid(
    alt: np.ndarray,
    state: np.ndarray,
    meas: np.ndarray,
    z_ref: float,
    dt: float,
    adapt: bool,
    diag: np.ndarray,
) -> float:
    """Thrust (N) = m (g + PID) / (cosφ cosθ), clipped, with conditional-integration anti-windup."""
    e = z_ref - meas[M_Z]
    i_term = state[S_PID_I]
    acc = alt[A_KP] * e + alt[A_KI] * i_term - alt[A_KD] * meas[M_Z_D]  # D on measurement: no kick
    tilt = math.cos(meas[M_PHI]) * math.cos(meas[M_THETA])
    if tilt < alt[A_MIN_COS]:
        tilt = alt[A_MIN_COS]
    f_raw = alt[A_MASS] * (alt[A_G] + acc) / tilt
    f = f_raw
    if f > alt[A_F_MAX]:
        f = alt[A_F_MAX]
    elif f < alt[A_F_MIN]:
        f = alt[A_F_MIN]
    # Integrate only when that does not push further into saturation.
    winding_up = (f_raw > alt[A_F_MAX] and e > 0.0) or (f_raw < alt[A_F_MIN] and e < 0.0)
    if adapt and not winding_up:
        i_term += e * dt
        if i_term > alt[A_I_MAX]:
            i_term = alt[A_I_MAX]
        elif i_term < alt[A_I_MIN]:
            i_term = alt[A_I_MIN]
        state[S_PID_I] = i_term
    diag[D_ALT_E] = e
    diag[D_ALT_I] = i_term
    diag[D_F_RAW] = f_raw
    return f


@njit(cache=True, inline="always")
def _restart_angle_estimates(state: np.ndarray, meas: np.ndarray) -> None:
    """The gyro-aided estimates at the measured angles (yaw unwrapped, as the law sees it)."""
    state[S_ANGLE_EST + 0] = meas[M_PHI]
    state[S_ANGLE_EST + 1] = meas[M_THETA]
    state[S_ANGLE_EST + 2] = state[S_YAW_UNWRAP]


@hot
def reset_state(state: np.ndarray, meas: np.ndarray, theta0: np.ndarray) -> None:
    """Reference models start at the measured state; Θ̂ at ``theta0``; PID integrator at 0."""
    state[:] = 0.0
    state[S_XM + 0] = meas[M_PHI]
    state[S_XM + 1] = meas[M_PHI_D]
    state[S_XM + 2] = meas[M_THETA]
    state[S_XM + 3] = meas[M_THETA_D]
    state[S_XM + 4] = meas[M_PSI]
    state[S_XM + 5] = meas[M_PSI_D]
    for i in range(3):
        state[S_THETA + i] = theta0[i]
    state[S_YAW_RAW] = meas[M_PSI]
    state[S_YAW_UNWRAP] = meas[M_PSI]
    _restart_angle_estimates(state, meas)
    state[S_INIT] = 1.0


@hot
def resync_reference(state: np.ndarray, meas: np.ndarray) -> None:
    """Put every reference model at the measured state (recovery after a link loss), and
    restart the angle estimates there: one rate sample cannot integrate over the gap."""
    state[S_XM + 0] = meas[M_PHI]
    state[S_XM + 1] = meas[M_PHI_D]
    state[S_XM + 2] = meas[M_THETA]
    state[S_XM + 3] = meas[M_THETA_D]
    state[S_XM + 4] = state[S_YAW_UNWRAP]
    state[S_XM + 5] = meas[M_PSI_D]
    _restart_angle_estimates(state, meas)
    for axis in range(3):
        actuator_resync(state, axis)


@hot
def control_step_into(
    axp: np.ndarray,
    alt: np.ndarray,
    state: np.ndarray,
    meas: np.ndarray,
    cmd: np.ndarray,
    dt: float,
    u_out: np.ndarray,
    diag: np.ndarray,
) -> None:
    """In-place control step: updates ``state``, writes ``u_out`` (N_U) and ``diag`` (N_DIAG).

    A measurement with a NaN/Inf, or a dt that is not a positive finite number, changes
    nothing: the last setpoint is repeated and ``diag[D_MEAS_BAD]`` is set to 1.
    """
    bad = False
    for k in range(meas.shape[0]):
        if not math.isfinite(meas[k]):
            bad = True
    for k in range(cmd.shape[0]):
        if not math.isfinite(cmd[k]):
            bad = True
    if not (dt > 0.0 and math.isfinite(dt)):
        bad = True
    if bad:
        for k in range(N_U):
            u_out[k] = state[S_U_LAST + k]
        diag[D_MEAS_BAD] = 1.0
        return
    diag[D_MEAS_BAD] = 0.0
    adapt = cmd[C_FREEZE] == 0.0
    # Unwrap yaw so that a ±π crossing is not a 2π error step.
    raw = meas[M_PSI]
    psi = state[S_YAW_UNWRAP] + wrap_pi(raw - state[S_YAW_RAW])
    state[S_YAW_RAW] = raw
    state[S_YAW_UNWRAP] = psi
    phi_d = meas[M_PHI_D]
    theta_d = meas[M_THETA_D]
    psi_d = meas[M_PSI_D]
    if adapt and state[S_RM_DT] != dt:
        _ref_model_transition(axp, state, dt)
    # The filter runs while adaptation is frozen too: it is sensing, not learning.
    phi = gyro_aided_angle(axp, state, AX_ROLL, meas[M_PHI], phi_d, dt)
    theta = gyro_aided_angle(axp, state, AX_PITCH, meas[M_THETA], theta_d, dt)
    psi = gyro_aided_angle(axp, state, AX_YAW, psi, psi_d, dt)
    actuator_observe(axp, state, AX_ROLL, phi_d, dt, adapt)
    actuator_observe(axp, state, AX_PITCH, theta_d, dt, adapt)
    actuator_observe(axp, state, AX_YAW, psi_d, dt, adapt)
    # Regressors Φi of (18)-(20): the coupling terms.
    u_out[U_TX] = axis_step(
        axp, state, AX_ROLL, phi, phi_d, cmd[C_R_ROLL], theta_d * psi_d, dt, adapt, diag
    )
    u_out[U_TY] = axis_step(
        axp, state, AX_PITCH, theta, theta_d, cmd[C_R_PITCH], phi_d * psi_d, dt, adapt, diag
    )
    u_out[U_TZ] = axis_step(
        axp, state, AX_YAW, psi, psi_d, cmd[C_R_YAW], phi_d * theta_d, dt, adapt, diag
    )
    # What is sent: the law's torques through the identified actuators' inverse, if any.
    u_out[U_TX] = actuator_command(axp, state, AX_ROLL, u_out[U_TX], dt)
    u_out[U_TY] = actuator_command(axp, state, AX_PITCH, u_out[U_TY], dt)
    u_out[U_TZ] = actuator_command(axp, state, AX_YAW, u_out[U_TZ], dt)
    u_out[U_F] = altitude_pid(alt, state, meas, cmd[C_Z_REF], dt, adapt, diag)
    for k in range(N_U):
        state[S_U_LAST + k] = u_out[k]


@njit(cache=True)
def control_step(
    axp: np.ndarray,
    alt: np.ndarray,
    state: np.ndarray,
    meas: np.ndarray,
    cmd: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Functional form: returns (setpoint, new state, diagnostics); ``state`` is untouched."""
    new_state = state.copy()
    u = np.zeros(N_U)
    diag = np.zeros(N_DIAG)
    control_step_into(axp, alt, new_state, meas, cmd, dt, u, diag)
    return u, new_state, diag


__all__ = [
    "N_DIAG",
    "N_MEAS",
    "N_STATE",
    "altitude_pid",
    "axis_step",
    "control_step",
    "control_step_into",
    "gyro_aided_angle",
    "reset_state",
    "resync_reference",
    "wrap_pi",
]
