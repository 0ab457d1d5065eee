"""Offboard setpoint messages decoded as PX4's mavlink_receiver.cpp decodes them: what
each one asks the vehicle to control, or why it is dropped. No state, no I/O.

Every accepted message refreshes the offboard signal (PX4's ``offboard_control_mode``),
whatever the mode; the setpoint drives the vehicle only in OFFBOARD
(src/modules/mavlink/mavlink_receiver.cpp, HealthAndArmingChecks/checks/offboardCheck.cpp).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadmrac_offboard.common.codec import Frame, thrust_body
from quadmrac_offboard.common.config import VehicleConfig
from quadmrac_offboard.common.kinematics import quaternion_to_euler
from sim_bridge.inner_loops import N_SP, SP_ACTUATOR, SP_ATTITUDE, SP_OFF, SP_RATES


@dataclass
class Setpoint:
    """The last accepted setpoint: what it controls (``kind``, SP_*), its values, and the
    time it arrived (s since boot)."""

    kind: int = SP_OFF
    values: np.ndarray = field(default_factory=lambda: np.zeros(N_SP))
    t_s: float = -1e9
    attitude_controlled: bool = False  # HEARTBEAT's STABILIZE flag in OFFBOARD


class Rejected(Exception):
    """A setpoint PX4 would drop; the message is the counted reason."""


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


def actuator_target(m: Any, v: VehicleConfig) -> tuple[int, np.ndarray]:
    """SET_ACTUATOR_CONTROL_TARGET group 0 (PX4 <= 1.13): torques in [-1, 1] of
    ``torque_max``, thrust in [0, 1] of ``thrust_max_n``."""
    if m.group_mlx != 0:
        raise Rejected("actuator group other than 0")
    c = [float(x) for x in m.controls[:4]]
    if not _finite(*c):
        raise Rejected("non-finite setpoint")
    if any(abs(x) > 1.0 + 1e-6 for x in c[:3]) or not -1e-6 <= c[3] <= 1.0 + 1e-6:
        raise Rejected("actuator setpoint out of range")
    t = v.torque_max
    return SP_ACTUATOR, np.array([c[3] * v.thrust_max_n, c[0] * t[0], c[1] * t[1], c[2] * t[2]])


def attitude_target(f: Frame, v: VehicleConfig, last_thrust_n: float) -> tuple[int, np.ndarray]:
    """SET_ATTITUDE_TARGET: bit 7 clear → attitude from ``q``; else body rates (bits 0-2
    ignore single rates); bit 6 keeps the last thrust; bit 5 takes ``thrust_body``."""
    m = f.msg
    mask = int(m.type_mask)
    q = [float(x) for x in m.q]
    rates = [float(m.body_roll_rate), float(m.body_pitch_rate), float(m.body_yaw_rate)]
    if mask & 32:  # THRUST_BODY_SET: the extension pymavlink's common.xml lacks
        tb = thrust_body(f)
        if not _finite(*tb):
            raise Rejected("non-finite setpoint")
        thrust = -tb[2]
    elif mask & 64:  # keep the thrust of the last setpoint, whatever its kind
        thrust = last_thrust_n / v.thrust_max_n
    else:
        thrust = float(m.thrust)
    if not _finite(thrust, *rates, *(q if not mask & 128 else [])):
        raise Rejected("non-finite setpoint")
    if not -1e-6 <= thrust <= 1.0 + 1e-6:
        raise Rejected("thrust out of range")
    f_n = min(max(thrust, 0.0), 1.0) * v.thrust_max_n
    if not mask & 128:
        n = math.sqrt(sum(x * x for x in q))
        if not 0.9 < n < 1.1:
            raise Rejected("attitude quaternion not unit")
        phi, th, psi = quaternion_to_euler(*(x / n for x in q))
        return SP_ATTITUDE, np.array([phi, th, psi, f_n])
    if mask & 1 or mask & 2:
        # PX4: attitude ignored and a roll or pitch rate ignored -> nothing to control
        raise Rejected("SET_ATTITUDE_TARGET with neither attitude nor roll/pitch rates")
    if any(abs(r) > 50.0 for r in rates):
        raise Rejected("body rate out of range")
    if mask & 4:
        rates[2] = 0.0
    return SP_RATES, np.array([rates[0], rates[1], rates[2], f_n])
