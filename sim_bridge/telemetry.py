"""Telemetry messages from the plant's state, as PX4 fills them (NED frame, body rates).

The paper's plant has no horizontal dynamics, so x, y and their speeds are reported as 0.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common.kinematics import euler_to_body_rates, euler_to_quaternion

M = mavlink
# MAVLink stream ids this vehicle can send periodically.
HEARTBEAT = M.MAVLINK_MSG_ID_HEARTBEAT
SYS_STATUS = M.MAVLINK_MSG_ID_SYS_STATUS
ATTITUDE = M.MAVLINK_MSG_ID_ATTITUDE
ATTITUDE_QUATERNION = M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
LOCAL_POSITION_NED = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED
GLOBAL_POSITION_INT = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
HIGHRES_IMU = M.MAVLINK_MSG_ID_HIGHRES_IMU
ALTITUDE = M.MAVLINK_MSG_ID_ALTITUDE
BATTERY_STATUS = M.MAVLINK_MSG_ID_BATTERY_STATUS
HOME_POSITION = M.MAVLINK_MSG_ID_HOME_POSITION
EXTENDED_SYS_STATE = M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
# Emission order within one instant: ATTITUDE last, so a controller that runs on ATTITUDE
# already holds this instant's position and altitude.
EMIT_ORDER = (
    LOCAL_POSITION_NED,
    ALTITUDE,
    GLOBAL_POSITION_INT,
    HIGHRES_IMU,
    ATTITUDE_QUATERNION,
    ATTITUDE,
    SYS_STATUS,
    EXTENDED_SYS_STATE,
    BATTERY_STATUS,
    HOME_POSITION,
)

# SYS_STATUS sensor bits: gyro, accel, mag, baro, AHRS, motor outputs, geofence (healthy:
# no fence is set; without the bit MAVProxy announces a "fence breach"), pre-arm check.
SENSORS = 0x1 | 0x2 | 0x4 | 0x8 | 0x200000 | 0x8000 | 0x100000
PREARM_CHECK = 0x10000000


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def body_rates(m: np.ndarray) -> tuple[float, float, float]:
    r = euler_to_body_rates(float(m[0]), float(m[2]), float(m[1]), float(m[3]), float(m[5]))
    return (float(r[0]), float(r[1]), float(r[2]))


def attitude(mav: Any, t_ms: int, m: np.ndarray) -> Any:
    p, q, r = body_rates(m)
    return mav.attitude_encode(t_ms, m[0], m[2], wrap_pi(float(m[4])), p, q, r)


def attitude_quaternion(mav: Any, t_ms: int, m: np.ndarray) -> Any:
    p, q, r = body_rates(m)
    w, x, y, z = euler_to_quaternion(float(m[0]), float(m[2]), float(m[4]))
    return mav.attitude_quaternion_encode(t_ms, w, x, y, z, p, q, r, [0.0, 0.0, 0.0, 0.0])


def local_position(mav: Any, t_ms: int, m: np.ndarray) -> Any:
    return mav.local_position_ned_encode(t_ms, 0.0, 0.0, -float(m[6]), 0.0, 0.0, -float(m[7]))


def global_position(mav: Any, t_ms: int, m: np.ndarray, home: tuple[float, float, float]) -> Any:
    lat, lon, alt = home
    hdg = round(math.degrees(wrap_pi(float(m[4]))) % 360.0 * 100) % 36000
    return mav.global_position_int_encode(
        t_ms,
        round(lat * 1e7),
        round(lon * 1e7),
        round((alt + m[6]) * 1000),
        round(m[6] * 1000),
        0,
        0,
        round(-m[7] * 100),
        hdg,
    )


def altitude_msg(mav: Any, t_us: int, m: np.ndarray, home_alt: float) -> Any:
    z = float(m[6])
    return mav.altitude_encode(t_us, home_alt + z, home_alt + z, z, z, float("nan"), z)


def highres_imu(mav: Any, t_us: int, m: np.ndarray, thrust_n: float, mass: float) -> Any:
    p, q, r = body_rates(m)
    az = -thrust_n / mass  # specific force along body z (NED): what an accelerometer reads
    alt = float(m[6])
    press = 1013.25 * (1 - 2.25577e-5 * alt) ** 5.25588
    return mav.highres_imu_encode(
        t_us, 0.0, 0.0, az, p, q, r, 0.21, 0.0, 0.42, press, 0.0, alt, 25.0, 0x1FFF, 0
    )


def heartbeat(mav: Any, base_mode: int, custom_mode: int, system_status: int) -> Any:
    return mav.heartbeat_encode(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base_mode, custom_mode, system_status, 3
    )


def sys_status(mav: Any, armable: bool, voltage_mv: int, current_ca: int, remaining: int) -> Any:
    health = SENSORS | (PREARM_CHECK if armable else 0)
    present = SENSORS | PREARM_CHECK
    return mav.sys_status_encode(
        present, present, health, 100, voltage_mv, current_ca, remaining, 0, 0, 0, 0, 0, 0
    )


def battery(
    mav: Any, cells: int, voltage_v: float, current_a: float, used_mah: float, remaining: int
) -> Any:
    volts = [int(voltage_v / cells * 1000)] * cells + [65535] * (10 - cells)
    return mav.battery_status_encode(
        0, 1, 1, 2500, volts, int(current_a * 100), int(used_mah), -1, remaining
    )
