"""PX4's side of MAVLink that pymavlink's enums do not name: the custom flight modes of
HEARTBEAT (``custom_mode = main << 16 | sub << 24``, src/modules/commander/px4_custom_mode.h),
and the questions both ends ask of a heartbeat (is this an autopilot, is it armed, which
mode). Standard MAVLink numbers come from pymavlink's generated enums (``mavlink.MAV_*``);
this module adds only PX4's."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mavlink

# Main modes and AUTO sub modes (px4_custom_mode.h).
MANUAL, ALTCTL, POSCTL, AUTO, ACRO, OFFBOARD, STABILIZED = 1, 2, 3, 4, 5, 6, 7
TERMINATION = 10
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6
SUB_FOLLOW_TARGET, SUB_PRECLAND = 8, 9

Mode = tuple[int, int]  # (main, sub)
MODE_NAMES: dict[Mode, str] = {
    (MANUAL, 0): "MANUAL",
    (ALTCTL, 0): "ALTCTL",
    (POSCTL, 0): "POSCTL",
    (AUTO, SUB_READY): "AUTO.READY",
    (AUTO, SUB_TAKEOFF): "AUTO.TAKEOFF",
    (AUTO, SUB_LOITER): "AUTO.LOITER",
    (AUTO, SUB_MISSION): "AUTO.MISSION",
    (AUTO, SUB_RTL): "AUTO.RTL",
    (AUTO, SUB_LAND): "AUTO.LAND",
    (AUTO, SUB_FOLLOW_TARGET): "AUTO.FOLLOW_TARGET",
    (AUTO, SUB_PRECLAND): "AUTO.PRECLAND",
    (ACRO, 0): "ACRO",
    (OFFBOARD, 0): "OFFBOARD",
    (STABILIZED, 0): "STABILIZED",
    (TERMINATION, 0): "TERMINATION",
}
HOLD: Mode = (AUTO, SUB_LOITER)
LAND: Mode = (AUTO, SUB_LAND)
RTL: Mode = (AUTO, SUB_RTL)

ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
CUSTOM_MODE_ENABLED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
# param2 of COMPONENT_ARM_DISARM that forces it (PX4 honours it for disarm from MAVLink).
FORCE_MAGIC = 21196
# Heartbeat types that are never the vehicle: a ground station, a companion computer.
_NOT_VEHICLE_TYPES = frozenset({mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER})


def custom_mode(mode: Mode) -> int:
    """HEARTBEAT.custom_mode of a PX4 (main, sub) mode."""
    return (mode[0] << 16) | (mode[1] << 24)


def mode_of(custom: int) -> Mode:
    """(main, sub) of a PX4 HEARTBEAT.custom_mode."""
    c = int(custom)
    return ((c >> 16) & 0xFF, (c >> 24) & 0xFF)


def mode_name(mode: Mode) -> str:
    return MODE_NAMES.get(mode, f"{mode[0]}/{mode[1]}")


def is_autopilot(hb: Any) -> bool:
    """Whether a HEARTBEAT comes from an autopilot (not a GCS or companion computer)."""
    return int(hb.autopilot) != mavlink.MAV_AUTOPILOT_INVALID and int(hb.type) not in (
        _NOT_VEHICLE_TYPES
    )


def is_armed(hb: Any) -> bool:
    return bool(int(hb.base_mode) & ARMED)


def set_mode_params(mode: Mode) -> list[float]:
    """MAV_CMD_DO_SET_MODE's seven params for a PX4 mode (param1: custom mode enabled)."""
    return [float(CUSTOM_MODE_ENABLED), float(mode[0]), float(mode[1]), 0.0, 0.0, 0.0, 0.0]
