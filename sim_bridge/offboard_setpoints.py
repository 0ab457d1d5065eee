"""Offboard setpoint messages decoded as PX4's mavlink_receiver.cpp decodes them: what
each one asks the vehicle to control, or why it is dropped. No state, no I/O.

Every accepted message refreshes the offboard signal (PX4's ``offboard_control_mode``),
whatever the mode; the setpoint drives the vehicle only in OFFBOARD
(src/modules/mavlink/mavlink_receiver.cpp, HealthAndArmingChecks/checks/offboardCheck.cpp).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadmrac_offboard.common.codec import Frame, thrust_body
from quadmrac_offboard.common.config import VehicleConfig
from quadmrac_offboard.common.kinematics import quaternion_to_euler
from sim_bridge.inner_loops import (
    N_SP,
    SP_ACTUATOR,
    SP_ATTITUDE,
    SP_OFF,
    SP_RATES,
    SP_TRAJECTORY,
)
from sim_bridge.position_control import TS_ACC, TS_POS, TS_VEL


@dataclass
class Setpoint:
    """The last accepted setpoint: what it controls (``kind``, SP_*), its values, and the
    time it arrived (s since boot)."""

    kind: int = SP_OFF
    values: np.ndarray = field(default_factory=lambda: np.zeros(N_SP))
    t_s: float = -1e9
    attitude_controlled: bool = False  # HEARTBEAT's STABILIZE flag in OFFBOARD
    complete: bool = True  # a trajectory setpoint PositionControl accepts (_inputValid)


class Rejected(Exception):
    """A setpoint PX4 would drop; the message is the counted reason."""


def _finite(*vals: float) -> bool:
    return all(map(math.isfinite, vals))


def actuator_target(m: Any, v: VehicleConfig) -> tuple[int, np.ndarray]:
    """SET_ACTUATOR_CONTROL_TARGET group 0 (PX4 <= 1.13): torques in [-1, 1] of
    ``torque_max``, thrust in [0, 1] of ``thrust_max_n``."""
    if m.group_mlx != 0:
        raise Rejected("actuator group other than 0")
    c = m.controls  # (the four channels named: this runs for every setpoint at 250 Hz)
    roll, pitch, yaw, thrust = float(c[0]), float(c[1]), float(c[2]), float(c[3])
    if not _finite(roll, pitch, yaw, thrust):
        raise Rejected("non-finite setpoint")
    lim = 1.0 + 1e-6
    if abs(roll) > lim or abs(pitch) > lim or abs(yaw) > lim or not -1e-6 <= thrust <= lim:
        raise Rejected("actuator setpoint out of range")
    t = v.torque_max
    return SP_ACTUATOR, np.array((thrust * v.thrust_max_n, roll * t[0], pitch * t[1], yaw * t[2]))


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


# SET_POSITION_TARGET_* type_mask bits (POSITION_TARGET_TYPEMASK).
IGNORE_POS, IGNORE_VEL, IGNORE_ACC = (1, 2, 4), (8, 16, 32), (64, 128, 256)
FORCE_SET, IGNORE_YAW, IGNORE_YAW_RATE = 512, 1024, 2048
FRAME_LOCAL_NED, FRAME_BODY_NED = 1, 8
FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL_TERRAIN_ALT_INT = 5, 6, 11


def _masked(mask: int, bits: tuple[int, int, int], vals: tuple[float, ...]) -> list[float]:
    return [math.nan if mask & b else float(v) for b, v in zip(bits, vals, strict=True)]


def position_target(
    m: Any,
    yaw: float,
    to_local: Callable[[float, float, float, int], np.ndarray | None] | None = None,
) -> tuple[int, np.ndarray]:
    """SET_POSITION_TARGET_LOCAL_NED (``to_local`` None) or _GLOBAL_INT (``to_local``
    maps (lat_deg, lon_deg, alt, frame) to local NED, or returns None without a
    reference) into PX4's trajectory setpoint (sim_bridge.position_control TS_*), as
    mavlink_receiver.cpp fills it: each ignored field NaN; BODY_NED velocity and
    acceleration turned to NED by the heading (position not allowed there)."""
    mask = int(m.type_mask)
    frame = int(m.coordinate_frame)
    if mask & FORCE_SET and not all(mask & b for b in IGNORE_ACC):
        raise Rejected("force not supported")
    if all(mask & b for b in (*IGNORE_POS, *IGNORE_VEL, *IGNORE_ACC)):
        raise Rejected("SET_POSITION_TARGET invalid: nothing to control")
    global_msg = to_local is not None
    if to_local is not None:
        if frame not in (FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT):
            raise Rejected(f"coordinate frame {frame} unsupported")
        pos = [math.nan] * 3
        if not any(mask & b for b in IGNORE_POS):
            local = to_local(m.lat_int * 1e-7, m.lon_int * 1e-7, float(m.alt), frame)
            if local is None:
                raise Rejected("no global position reference")
            pos = [float(v) for v in local]
    else:
        if frame not in (FRAME_LOCAL_NED, FRAME_BODY_NED):
            raise Rejected(f"coordinate frame {frame} unsupported")
        pos = _masked(mask, IGNORE_POS, (m.x, m.y, m.z))
    vel = _masked(mask, IGNORE_VEL, (m.vx, m.vy, m.vz))
    acc = _masked(mask, IGNORE_ACC, (m.afx, m.afy, m.afz))
    if not global_msg and frame == FRAME_BODY_NED:
        pos = [math.nan] * 3
        c, s = math.cos(yaw), math.sin(yaw)
        for v in (vel, acc):
            if any(math.isnan(x) for x in v):
                v[:] = [math.nan] * 3  # PX4: the whole vector, if any component is ignored
            else:
                v[0], v[1] = c * v[0] - s * v[1], s * v[0] + c * v[1]
    yaw_sp = math.nan if mask & IGNORE_YAW else float(m.yaw)
    rate = math.nan if mask & IGNORE_YAW_RATE else float(m.yaw_rate)
    vals = [*pos, *vel, *acc]
    controlled = False
    for x in vals:  # one pass: finite or NaN, and within reach
        if x != x:
            continue
        if math.isinf(x):
            raise Rejected("non-finite setpoint")
        if abs(x) > 1e5:
            raise Rejected("setpoint out of range")
        controlled = True
    if not controlled:
        raise Rejected("non-finite setpoint")
    for y in (yaw_sp, rate):
        if math.isinf(y) or abs(y) > 100.0:
            raise Rejected("yaw setpoint out of range")
    # TS_POS, TS_VEL, TS_ACC, TS_YAW, TS_YAWRATE, TS_TILT in order (position_control.py)
    sp = np.array([*vals, yaw_sp, rate, math.nan])
    return SP_TRAJECTORY, sp


def trajectory_valid(sp: np.ndarray) -> bool:
    """PositionControl::_inputValid: every axis has a position, velocity or acceleration
    setpoint, and x, y come in pairs at each level."""
    for i in range(3):
        if not any(math.isfinite(sp[b + i]) for b in (TS_POS, TS_VEL, TS_ACC)):
            return False
    return all(math.isfinite(sp[b]) == math.isfinite(sp[b + 1]) for b in (TS_POS, TS_VEL, TS_ACC))
