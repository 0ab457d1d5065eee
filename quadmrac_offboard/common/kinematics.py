"""Attitude kinematics shared by the vehicle and the controller: Euler-angle rates <-> body
rates, ZYX Euler angles <-> quaternion. Pure maths, compiled where a kernel calls it."""

from __future__ import annotations

import math

from numba import njit

COS_FLOOR = 1e-3  # |cos θ| floor near θ = ±90° (keeps the sign, so inverted flight works)


@njit(cache=True)
def body_to_euler_rates(phi: float, theta: float, p: float, q: float, r: float) -> tuple:  # type: ignore[type-arg]
    """(φ̇, θ̇, ψ̇) from body rates (p, q, r) at attitude (φ, θ)."""
    sp, cp = math.sin(phi), math.cos(phi)
    ct = math.cos(theta)
    if abs(ct) < COS_FLOOR:
        ct = math.copysign(COS_FLOOR, ct)
    tt = math.sin(theta) / ct
    return (p + q * sp * tt + r * cp * tt, q * cp - r * sp, (q * sp + r * cp) / ct)


@njit(cache=True)
def euler_to_body_rates(phi: float, theta: float, dphi: float, dth: float, dpsi: float) -> tuple:  # type: ignore[type-arg]
    """(p, q, r) from Euler-angle rates at attitude (φ, θ)."""
    sp, cp = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    return (dphi - dpsi * st, dth * cp + dpsi * sp * ct, -dth * sp + dpsi * cp * ct)


@njit(cache=True)
def euler_to_quaternion(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles -> (w, x, y, z)."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quaternion_to_euler(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """(w, x, y, z) -> ZYX Euler angles (φ, θ, ψ)."""
    phi = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2 * (w * y - z * x)))
    psi = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return (phi, math.asin(s), psi)
