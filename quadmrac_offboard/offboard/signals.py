"""Telemetry -> the step function's measurement vector, and setpoints -> MAVLink fields.

Pure functions; MAVLink reports body rates (p, q, r) and NED positions, the paper's model
works in Euler-angle rates with z up.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from quadmrac_offboard.common.jit import hot
from quadmrac_offboard.common.kinematics import (
    body_to_euler_rates,
    euler_to_body_rates,
    euler_to_quaternion,
)
from quadmrac_offboard.control.layout import (
    D_XM0,
    M_PHI,
    M_THETA,
    M_Z,
    N_DA,
    N_DIAG,
    N_MEAS,
    U_F,
    U_TX,
    U_TY,
    U_TZ,
)


def _values(att: Any, z_up: float, vz_up: float) -> tuple[float, ...]:
    """(φ, φ̇, θ, θ̇, ψ, ψ̇, z, ż) from an ATTITUDE message and the altitude (z up)."""
    phi, theta, psi = float(att.roll), float(att.pitch), float(att.yaw)
    dphi, dth, dpsi = body_to_euler_rates(
        phi,
        theta,
        float(att.rollspeed),
        float(att.pitchspeed),
        float(att.yawspeed),
    )
    return (phi, dphi, theta, dth, psi, dpsi, z_up, vz_up)


def measurement(att: Any, z_up: float, vz_up: float) -> np.ndarray:
    """[φ, φ̇, θ, θ̇, ψ, ψ̇, z, ż] from an ATTITUDE message and the altitude (z up)."""
    m = np.empty(N_MEAS)
    m[:] = _values(att, z_up, vz_up)
    return m


def checked_measurement(att: Any, z_up: float, vz_up: float) -> np.ndarray | None:
    """:func:`measurement`, or None if any of its values is not finite (checked on the
    Python floats: a NumPy ``isfinite`` + ``all`` per sample cost more than the step)."""
    v = _values(att, z_up, vz_up)
    fin = math.isfinite
    if not all(fin(x) for x in v):
        return None
    return np.array(v)


@njit(cache=True)
def _measurements_into(
    roll: np.ndarray,
    pitch: np.ndarray,
    yaw: np.ndarray,
    p: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    z_up: np.ndarray,
    vz_up: np.ndarray,
    out: np.ndarray,
) -> None:
    for k in range(out.shape[0]):
        dphi, dth, dpsi = body_to_euler_rates(roll[k], pitch[k], p[k], q[k], r[k])
        out[k, 0] = roll[k]
        out[k, 1] = dphi
        out[k, 2] = pitch[k]
        out[k, 3] = dth
        out[k, 4] = yaw[k]
        out[k, 5] = dpsi
        out[k, 6] = z_up[k]
        out[k, 7] = vz_up[k]


def measurements(
    roll: np.ndarray,
    pitch: np.ndarray,
    yaw: np.ndarray,
    p: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    z_up: np.ndarray,
    vz_up: np.ndarray,
) -> np.ndarray:
    """:func:`measurement` of a whole recorded stream at once (N x N_MEAS, the same
    numbers: the same compiled conversion per sample), for replaying a log."""
    c = [
        np.ascontiguousarray(a, dtype=np.float64) for a in (roll, pitch, yaw, p, q, r, z_up, vz_up)
    ]
    out = np.empty((c[0].size, N_MEAS))
    _measurements_into(c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], out)
    return out


def rest_state(rest_sum: np.ndarray, rest_n: int, first: np.ndarray) -> np.ndarray:
    """Where the reference models start: the vehicle at rest before arming, its noisy
    attitude averaged over the ``rest_n`` pre-arm samples summed in ``rest_sum`` (rates
    taken as 0, altitude the ``first`` sample's), not one noisy sample (a 0.08 rad noise
    sample would otherwise become a reference-model transient). The flight and replay of
    its log start the same way."""
    if rest_n == 0:
        return first
    rest = rest_sum / rest_n
    rest[1::2] = 0.0  # at rest: no angular rates, no climb
    rest[M_Z] = first[M_Z]
    return rest


# The setpoint kinds (SetpointEncoder.output) as the compiled encoder knows them.
OUT_ACTUATOR, OUT_RATES, OUT_ATTITUDE = 0, 1, 2
OUT_CODES = {"actuator": OUT_ACTUATOR, "rates": OUT_RATES, "attitude": OUT_ATTITUDE}
# The limits row of setpoint_fields: torque_max (3), thrust_max, rate_limit (3).
L_TORQUE, L_THRUST, L_RATE = 0, 3, 4
N_LIMITS = 7


def limits_row(
    torque_max: tuple[float, ...], thrust_max: float, rate_limit: tuple[float, ...]
) -> np.ndarray:
    return np.array([*torque_max[:3], thrust_max, *rate_limit[:3]], dtype=np.float64)


@hot
def _clip(v: float, lo: float, hi: float) -> float:
    """min(hi, max(lo, v)) as Python computes it, the same float to the bit (max keeps
    ``lo`` unless v is greater: -0.0 becomes 0.0 at lo = 0.0); NaN becomes 0."""
    if not math.isfinite(v):
        return 0.0
    m = v if v > lo else lo
    return m if m < hi else hi


@hot
def setpoint_fields(
    kind: int, u: np.ndarray, meas: np.ndarray, diag: np.ndarray, lim: np.ndarray, out: np.ndarray
) -> None:
    """The eight floats of a setpoint from the controller's output u = [F, τx, τy, τz],
    never NaN; the one definition the session's encoder and the in-flight path
    (offboard/period_kernel.py) both use.

    - actuator: SET_ACTUATOR_CONTROL_TARGET group 0's controls: roll, pitch, yaw torque
      in [-1, 1], thrust in [0, 1], four zeros.
    - rates: SET_ATTITUDE_TARGET's q (level), body rates, thrust: u's τ slots hold
      Euler-rate commands, turned into body rates (p, q, r) at the measured attitude,
      each within ±rate_limit (a NaN command counts as 0).
    - attitude: q of the reference models' attitude (diag; level if it is not finite),
      zero rates, thrust.
    """
    if kind == OUT_ACTUATOR:
        out[0] = _clip(u[U_TX] / lim[L_TORQUE], -1.0, 1.0)
        out[1] = _clip(u[U_TY] / lim[L_TORQUE + 1], -1.0, 1.0)
        out[2] = _clip(u[U_TZ] / lim[L_TORQUE + 2], -1.0, 1.0)
        out[3] = _clip(u[U_F] / lim[L_THRUST], 0.0, 1.0)
        out[4] = out[5] = out[6] = out[7] = 0.0
        return
    out[7] = _clip(u[U_F] / lim[L_THRUST], 0.0, 1.0)
    if kind == OUT_RATES:
        e0 = u[U_TX] if math.isfinite(u[U_TX]) else 0.0
        e1 = u[U_TY] if math.isfinite(u[U_TY]) else 0.0
        e2 = u[U_TZ] if math.isfinite(u[U_TZ]) else 0.0
        p, q, r = euler_to_body_rates(meas[M_PHI], meas[M_THETA], e0, e1, e2)
        out[0], out[1], out[2], out[3] = 1.0, 0.0, 0.0, 0.0
        out[4] = _clip(p, -lim[L_RATE], lim[L_RATE])
        out[5] = _clip(q, -lim[L_RATE + 1], lim[L_RATE + 1])
        out[6] = _clip(r, -lim[L_RATE + 2], lim[L_RATE + 2])
        return
    w, x, y, z = euler_to_quaternion(diag[D_XM0], diag[N_DA + D_XM0], diag[2 * N_DA + D_XM0])
    if not (math.isfinite(w) and math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        w, x, y, z = 1.0, 0.0, 0.0, 0.0  # a reference state gone bad: level, not NaN
    out[0], out[1], out[2], out[3] = w, x, y, z
    out[4] = out[5] = out[6] = 0.0


def actuator_controls(
    u: np.ndarray, torque_max: tuple[float, ...], thrust_max: float
) -> list[float]:
    """[F, τx, τy, τz] -> SET_ACTUATOR_CONTROL_TARGET group 0 controls (8 floats):
    roll, pitch, yaw torque in [-1, 1], thrust in [0, 1]; never NaN."""
    out = np.empty(8)
    lim = limits_row(torque_max, thrust_max, (1.0, 1.0, 1.0))
    setpoint_fields(OUT_ACTUATOR, np.asarray(u, dtype=np.float64), _NO_MEAS, _NO_DIAG, lim, out)
    return out.tolist()


def normalised_thrust(f_n: float, thrust_max: float) -> float:
    return float(_clip(f_n / thrust_max, 0.0, 1.0))


def body_rate_command(
    u: np.ndarray, phi: float, theta: float, limit: tuple[float, ...]
) -> tuple[float, float, float]:
    """The rates output's Euler-rate commands (u[τx..τz] slots) -> body rates (p, q, r) at
    the measured attitude, each within ±limit; never NaN (a NaN rate becomes 0)."""
    out = np.empty(8)
    meas = np.zeros(N_MEAS)
    meas[M_PHI], meas[M_THETA] = phi, theta
    lim = limits_row((1.0, 1.0, 1.0), 1.0, limit)
    setpoint_fields(OUT_RATES, np.asarray(u, dtype=np.float64), meas, _NO_DIAG, lim, out)
    return float(out[4]), float(out[5]), float(out[6])


_NO_MEAS = np.zeros(N_MEAS)
_NO_DIAG = np.zeros(N_DIAG)
