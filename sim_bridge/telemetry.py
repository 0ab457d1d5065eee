"""Telemetry messages from the vehicle's state, as PX4's streams fill them (NED frame, body
rates; src/modules/mavlink/streams/*.hpp).

``m`` is the 8-channel measurement [φ, φ̇, θ, θ̇, ψ, ψ̇, z up, ż up] (the config's sensor
noise applied, as the controller sees it); ``h`` the horizontal state [north, east, v_n,
v_e] (m, m/s): what PX4's estimator would output, without noise.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from numba import njit
from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common.codec import light_class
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
GPS_RAW_INT = M.MAVLINK_MSG_ID_GPS_RAW_INT
VFR_HUD = M.MAVLINK_MSG_ID_VFR_HUD
ODOMETRY = M.MAVLINK_MSG_ID_ODOMETRY
POSITION_TARGET_LOCAL_NED = M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED
MISSION_CURRENT = M.MAVLINK_MSG_ID_MISSION_CURRENT
# Emission order within one instant: ATTITUDE after the position streams, so a controller
# that runs on ATTITUDE already holds this instant's position and altitude.
EMIT_ORDER = (
    LOCAL_POSITION_NED,
    ALTITUDE,
    GLOBAL_POSITION_INT,
    HIGHRES_IMU,
    ATTITUDE_QUATERNION,
    ATTITUDE,
    ODOMETRY,
    GPS_RAW_INT,
    VFR_HUD,
    POSITION_TARGET_LOCAL_NED,
    SYS_STATUS,
    EXTENDED_SYS_STATE,
    BATTERY_STATUS,
    HOME_POSITION,
    MISSION_CURRENT,
)
# Streams that carry the state estimate: an estimator dropout (a sensor fault) stops them.
STATE_STREAMS = frozenset(
    {
        ATTITUDE,
        ATTITUDE_QUATERNION,
        LOCAL_POSITION_NED,
        GLOBAL_POSITION_INT,
        ALTITUDE,
        HIGHRES_IMU,
        ODOMETRY,
        VFR_HUD,
    }
)

# SYS_STATUS sensor bits (MAV_SYS_STATUS_SENSOR_*).
GYRO, ACCEL, MAG, BARO, GPS = 0x1, 0x2, 0x4, 0x8, 0x20
MOTOR_OUTPUTS, GEOFENCE, AHRS = 0x8000, 0x100000, 0x200000
PREARM_CHECK = 0x10000000
# Geofence: healthy (no fence is set; without the bit MAVProxy announces a "fence breach").
SENSORS = GYRO | ACCEL | MAG | BARO | GPS | AHRS | MOTOR_OUTPUTS | GEOFENCE


@njit(cache=True)
def wrap_pi(a: float) -> float:
    """An angle into [-π, π) (compiled: attitude_fields calls it; Python's float % and
    numba's agree, CPython's float_rem)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def body_rates(m: np.ndarray) -> tuple[float, float, float]:
    r = euler_to_body_rates(float(m[0]), float(m[2]), float(m[1]), float(m[3]), float(m[5]))
    return (float(r[0]), float(r[1]), float(r[2]))


# (roll, pitch, yaw wrapped to [-π, π), p, q, r, w, x, y, z): what the attitude streams
# carry, from one measurement (the slots of attitude_fields' tuple).
AF_ROLL, AF_PITCH, AF_YAW, AF_P, AF_Q, AF_R, AF_QW, AF_QX, AF_QY, AF_QZ = range(10)


@njit(cache=True)
def attitude_fields(m: np.ndarray) -> tuple:  # type: ignore[type-arg]
    """The attitude streams' values of measurement ``m``, computed once per instant in one
    call (the same calls as body_rates; the slots AF_*)."""
    p, q, r = euler_to_body_rates(m[0], m[2], m[1], m[3], m[5])
    w, x, y, z = euler_to_quaternion(m[0], m[2], m[4])
    return (m[0], m[2], wrap_pi(m[4]), p, q, r, w, x, y, z)


# The per-period streams are light messages (common/codec.py): named tuples of their
# wire-order fields, packed without a pymavlink object (four of a period's frames).
_ATTITUDE = light_class(ATTITUDE)
_ATTITUDE_QUATERNION = light_class(ATTITUDE_QUATERNION)
_LOCAL_POSITION_NED = light_class(LOCAL_POSITION_NED)
_HIGHRES_IMU = light_class(HIGHRES_IMU)


def attitude(t_ms: int, d: tuple[float, ...]) -> Any:
    """ATTITUDE from attitude_fields' values ``d``."""
    return _ATTITUDE(t_ms, d[AF_ROLL], d[AF_PITCH], d[AF_YAW], d[AF_P], d[AF_Q], d[AF_R])


def attitude_quaternion(t_ms: int, d: tuple[float, ...]) -> Any:
    q = (d[AF_QW], d[AF_QX], d[AF_QY], d[AF_QZ])
    return _ATTITUDE_QUATERNION(t_ms, *q, d[AF_P], d[AF_Q], d[AF_R], [0.0, 0.0, 0.0, 0.0])


def local_position(t_ms: int, m: Sequence[float], h: Sequence[float]) -> Any:
    return _LOCAL_POSITION_NED(t_ms, h[0], h[1], -m[6], h[2], h[3], -m[7])


def _int32(v: float) -> int:
    """A value rounded into INT32's range (what a *_INT field can carry)."""
    return int(min(max(round(v), -(2**31)), 2**31 - 1))


def _int16(v: float) -> int:
    return int(min(max(round(v), -(2**15)), 2**15 - 1))


def heading_cdeg(psi: float) -> int:
    return round(math.degrees(wrap_pi(psi)) % 360.0 * 100) % 36000


def global_position(
    mav: Any, t_ms: int, m: np.ndarray, h: np.ndarray, latlon: tuple[float, float], home_alt: float
) -> Any:
    return mav.global_position_int_encode(
        t_ms,
        _int32(latlon[0] * 1e7),
        _int32(latlon[1] * 1e7),
        _int32((home_alt + m[6]) * 1000),
        _int32(m[6] * 1000),
        _int16(h[2] * 100),
        _int16(h[3] * 100),
        _int16(-m[7] * 100),
        heading_cdeg(float(m[4])),
    )


def gps_raw(
    mav: Any,
    t_us: int,
    latlon: tuple[float, float],
    alt_amsl: float,
    h: np.ndarray,
    vz_up: float,
    fix: bool,
) -> Any:
    """A simulated GPS with a 3D fix (PX4 SITL's: 10 satellites, eph/epv as HDOP/VDOP ×
    100); without a fix, type NO_FIX and no position."""
    speed = math.hypot(float(h[2]), float(h[3]))
    cog = round(math.degrees(math.atan2(float(h[3]), float(h[2]))) % 360.0 * 100) % 36000
    if not fix:
        return mav.gps_raw_int_encode(t_us, 1, 0, 0, 0, 65535, 65535, 65535, 65535, 0)
    return mav.gps_raw_int_encode(
        t_us,
        3,  # GPS_FIX_TYPE_3D_FIX
        _int32(latlon[0] * 1e7),
        _int32(latlon[1] * 1e7),
        _int32(alt_amsl * 1000),
        70,
        120,
        min(round(speed * 100), 65534),
        cog if speed > 0.05 else 65535,
        10,
        _int32(alt_amsl * 1000),
        500,  # h_acc mm
        800,  # v_acc mm
        200,  # vel_acc mm/s
        0,
    )


def vfr_hud(mav: Any, m: np.ndarray, h: np.ndarray, alt_amsl: float, throttle: float) -> Any:
    ground = math.hypot(float(h[2]), float(h[3]))
    hdg = heading_cdeg(float(m[4])) // 100
    return mav.vfr_hud_encode(
        ground, ground, hdg, int(min(max(throttle * 100, 0), 100)), alt_amsl, float(m[7])
    )


def odometry(mav: Any, t_us: int, m: np.ndarray, h: np.ndarray) -> Any:
    """ODOMETRY as PX4 sends it: pose in MAV_FRAME_LOCAL_NED, velocity in the body frame
    (MAV_FRAME_BODY_FRD), quaternion and body rates."""
    phi, th, psi = float(m[0]), float(m[2]), float(m[4])
    w, x, y, z = euler_to_quaternion(phi, th, psi)
    v_ned = (float(h[2]), float(h[3]), -float(m[7]))
    vb = ned_to_body(v_ned, phi, th, psi)
    p, q, r = body_rates(m)
    nan = float("nan")
    cov = [nan] + [0.0] * 20
    return mav.odometry_encode(
        t_us,
        M.MAV_FRAME_LOCAL_NED,
        M.MAV_FRAME_BODY_FRD,
        float(h[0]),
        float(h[1]),
        -float(m[6]),
        [w, x, y, z],
        vb[0],
        vb[1],
        vb[2],
        p,
        q,
        r,
        cov,
        cov,
        0,
        M.MAV_ESTIMATOR_TYPE_NAIVE,
        100,
    )


def rotation(phi: float, th: float, psi: float) -> tuple[tuple[float, float, float], ...]:
    """R (body FRD -> NED) of ZYX Euler angles, rows."""
    cf, sf, ct, st, cp, sp = (
        math.cos(phi),
        math.sin(phi),
        math.cos(th),
        math.sin(th),
        math.cos(psi),
        math.sin(psi),
    )
    return (
        (ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp),
        (ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp),
        (-st, sf * ct, cf * ct),
    )


def body_to_ned(
    v: tuple[float, float, float], phi: float, th: float, psi: float
) -> tuple[float, float, float]:
    r = rotation(phi, th, psi)
    return (
        r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
        r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
        r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
    )


def ned_to_body(
    v: tuple[float, float, float], phi: float, th: float, psi: float
) -> tuple[float, float, float]:
    r = rotation(phi, th, psi)
    return (
        r[0][0] * v[0] + r[1][0] * v[1] + r[2][0] * v[2],
        r[0][1] * v[0] + r[1][1] * v[1] + r[2][1] * v[2],
        r[0][2] * v[0] + r[1][2] * v[1] + r[2][2] * v[2],
    )


def altitude_msg(mav: Any, t_us: int, m: np.ndarray, home_alt: float) -> Any:
    z = float(m[6])
    return mav.altitude_encode(t_us, home_alt + z, home_alt + z, z, z, float("nan"), z)


def highres_imu(
    t_us: int,
    d: tuple[float, ...],
    z_up: float,
    thrust_n: float,
    mass: float,
    home_alt: float = 0.0,
) -> Any:
    """HIGHRES_IMU from attitude_fields' values ``d`` and the altitude ``z_up``."""
    az = -thrust_n / mass  # specific force along body z (NED): what an accelerometer reads
    alt = home_alt + z_up  # AMSL, as a barometer sees it
    # The ISA troposphere's pressure (hPa), no lower than zero: the formula's base turns
    # negative at 44.3 km, where a real number to a fractional power is complex.
    press = 1013.25 * max(0.0, 1 - 2.25577e-5 * alt) ** 5.25588
    gyro = (d[AF_P], d[AF_Q], d[AF_R])
    return _HIGHRES_IMU(
        t_us, 0.0, 0.0, az, *gyro, 0.21, 0.0, 0.42, press, 0.0, alt, 25.0, 0x1FFF, 0
    )


def heartbeat(mav: Any, base_mode: int, custom_mode: int, system_status: int) -> Any:
    return mav.heartbeat_encode(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base_mode, custom_mode, system_status, 3
    )


def sys_status(
    mav: Any, armable: bool, unhealthy: int, voltage_mv: int, current_ca: int, remaining: int
) -> Any:
    """Present and enabled: every sensor this vehicle has; healthy: those not failed
    (``unhealthy`` bits, failure injection) and PREARM_CHECK when arming would pass (what
    MAVSDK's ``is_armable`` reads)."""
    present = SENSORS | PREARM_CHECK
    health = (SENSORS & ~unhealthy) | (PREARM_CHECK if armable else 0)
    return mav.sys_status_encode(
        present,
        present,
        health,
        100,
        min(max(voltage_mv, 0), 65535),
        min(max(current_ca, -1), 32767),
        remaining,
        0,
        0,
        0,
        0,
        0,
        0,
    )


def battery(
    mav: Any, cells: int, voltage_v: float, current_a: float, used_mah: float, remaining: int
) -> Any:
    volts = [int(voltage_v / cells * 1000)] * cells + [65535] * (10 - cells)
    return mav.battery_status_encode(
        0, 1, 1, 2500, volts, int(current_a * 100), int(used_mah), -1, remaining
    )


class ProtocolVersion(mavlink.MAVLink_message):  # type: ignore[misc]
    """PROTOCOL_VERSION (300), which pymavlink 2.4.50's common dialect lacks (it is in
    standard.xml): MAVLink 2 (version 200, min 100, max 200), hashes zero."""

    id = 300
    msgname = "PROTOCOL_VERSION"
    # pymavlink's generated-class layout (the codec packs from it), fixed per class.
    fieldnames: ClassVar[list[str]] = [
        "version",
        "min_version",
        "max_version",
        "spec_version_hash",
        "library_version_hash",
    ]
    ordered_fieldnames: ClassVar[list[str]] = fieldnames
    fieldtypes: ClassVar[list[str]] = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: ClassVar[dict[str, str]] = {}
    fieldenums_by_name: ClassVar[dict[str, str]] = {}
    fieldunits_by_name: ClassVar[dict[str, str]] = {}
    native_format: ClassVar[bytearray] = bytearray(b"<HHHBB")
    orders: ClassVar[list[int]] = [0, 1, 2, 3, 4]
    lengths: ClassVar[list[int]] = [1, 1, 1, 8, 8]
    array_lengths: ClassVar[list[int]] = [0, 0, 0, 8, 8]
    crc_extra = 217  # x25 over the message's name and fields (checked by a test)
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int = 200, min_version: int = 100, max_version: int = 200):
        mavlink.MAVLink_message.__init__(self, ProtocolVersion.id, ProtocolVersion.msgname)
        self._fieldnames = ProtocolVersion.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.version = version
        self.min_version = min_version
        self.max_version = max_version
        self.spec_version_hash = [0] * 8
        self.library_version_hash = [0] * 8

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        body = self.unpacker.pack(
            self.version,
            self.min_version,
            self.max_version,
            *self.spec_version_hash,
            *self.library_version_hash,
        )
        return bytes(self._pack(mav, self.crc_extra, body, force_mavlink1=force_mavlink1))
