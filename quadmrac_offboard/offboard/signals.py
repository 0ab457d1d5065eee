"""Telemetry -> the step function's measurement vector, and setpoints -> MAVLink fields.

Pure functions; MAVLink reports body rates (p, q, r) and NED positions, the paper's model
works in Euler-angle rates with z up.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from quadmrac_offboard.common.kinematics import body_to_euler_rates, euler_to_body_rates
from quadmrac_offboard.control.layout import M_Z, N_MEAS, U_F, U_TX, U_TY, U_TZ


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


def actuator_controls(
    u: np.ndarray, torque_max: tuple[float, ...], thrust_max: float
) -> list[float]:
    """[F, τx, τy, τz] -> SET_ACTUATOR_CONTROL_TARGET group 0 controls (8 floats):
    roll, pitch, yaw torque in [-1, 1], thrust in [0, 1]; never NaN. (Written out: it
    runs every period, and the loop with min/max calls cost twice as much.)"""
    fin = math.isfinite
    x = float(u[U_TX]) / torque_max[0]
    y = float(u[U_TY]) / torque_max[1]
    z = float(u[U_TZ]) / torque_max[2]
    f = float(u[U_F]) / thrust_max
    return [
        _clip(x, -1.0, 1.0) if fin(x) else 0.0,
        _clip(y, -1.0, 1.0) if fin(y) else 0.0,
        _clip(z, -1.0, 1.0) if fin(z) else 0.0,
        _clip(f, 0.0, 1.0) if fin(f) else 0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ]


def _clip(v: float, lo: float, hi: float) -> float:
    """min(hi, max(lo, v)), the same float to the bit (max keeps ``lo`` unless v is
    greater: -0.0 becomes 0.0 at lo = 0.0, as before)."""
    m = v if v > lo else lo
    return m if m < hi else hi


def normalised_thrust(f_n: float, thrust_max: float) -> float:
    v = f_n / thrust_max
    return min(1.0, max(0.0, v)) if math.isfinite(v) else 0.0


def body_rate_command(
    u: np.ndarray, phi: float, theta: float, limit: tuple[float, ...]
) -> tuple[float, float, float]:
    """The rates output's Euler-rate commands (u[τx..τz] slots) -> body rates (p, q, r) at
    the measured attitude, each within ±limit; never NaN (a NaN rate becomes 0)."""
    e = [float(u[k]) for k in (U_TX, U_TY, U_TZ)]
    e = [v if math.isfinite(v) else 0.0 for v in e]
    p, q, r = euler_to_body_rates(phi, theta, e[0], e[1], e[2])
    out = []
    for v, lim in zip((p, q, r), limit, strict=True):
        v = float(v)
        out.append(min(lim, max(-lim, v)) if math.isfinite(v) else 0.0)
    return out[0], out[1], out[2]
