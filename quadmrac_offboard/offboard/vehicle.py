"""Who the vehicle is, and what may be flown on it: the autopilot of its HEARTBEAT (PX4
only: its custom modes are the ones this controller asks for) and its AUTOPILOT_VERSION
(PX4 removed SET_ACTUATOR_CONTROL_TARGET in v1.14, PX4 PR #20837). No I/O."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

M = mavlink
ACTUATOR_REMOVED = (1, 14)  # the first PX4 release without SET_ACTUATOR_CONTROL_TARGET
# This project's simulator names itself in flight_custom_version; it keeps the actuator
# path (the paper's torques) as an extension of PX4 1.14's interface.
SIMULATOR_TAG = b"quadmrac"
_AUTOPILOTS = {
    v: k[len("MAV_AUTOPILOT_") :]
    for k, v in vars(mavlink).items()
    if k.startswith("MAV_AUTOPILOT_") and isinstance(v, int) and k != "MAV_AUTOPILOT_ENUM_END"
}
_TYPES = {
    v: k[len("MAV_TYPE_") :]
    for k, v in vars(mavlink).items()
    if k.startswith("MAV_TYPE_") and isinstance(v, int) and k != "MAV_TYPE_ENUM_END"
}


def autopilot_name(code: int) -> str:
    return _AUTOPILOTS.get(int(code), f"autopilot {code}")


def type_name(code: int) -> str:
    return _TYPES.get(int(code), f"type {code}")


def not_px4(hb: Any) -> str | None:
    """Why a vehicle's HEARTBEAT is not one this controller can fly, or None for PX4."""
    if int(hb.autopilot) == M.MAV_AUTOPILOT_PX4:
        return None
    return (
        f"it is {autopilot_name(hb.autopilot)} ({type_name(hb.type)}), not PX4: quadmrac fly "
        "asks for PX4's custom modes (OFFBOARD is main mode 6, which is RTL on ArduCopter)"
    )


@dataclass(frozen=True)
class Identity:
    """What AUTOPILOT_VERSION says (version None when the vehicle never sent it)."""

    version: tuple[int, int, int] | None = None
    release: int = 0  # flight_sw_version's low byte: 255 release, 0 dev...
    custom: bytes = b""
    capabilities: int = 0

    @property
    def simulator(self) -> bool:
        return self.custom.rstrip(b"\0") == SIMULATOR_TAG

    def describe(self) -> str:
        if self.version is None:
            return "PX4, version unknown (no AUTOPILOT_VERSION)"
        v = ".".join(str(x) for x in self.version)
        return f"PX4 {v}" + (" (quadmrac sim)" if self.simulator else "")


def identity_of(msg: Any) -> Identity:
    sw = int(msg.flight_sw_version)
    custom = bytes(msg.flight_custom_version) if msg.flight_custom_version else b""
    return Identity(
        ((sw >> 24) & 0xFF, (sw >> 16) & 0xFF, (sw >> 8) & 0xFF),
        sw & 0xFF,
        custom,
        int(msg.capabilities),
    )


def choose_output(configured: str, ident: Identity) -> tuple[str, str | None]:
    """(the output to fly, a warning or None); ValueError with the reason when the
    configured output cannot be flown on this vehicle."""
    v = ident.version
    actuator_ok = ident.simulator or (v is not None and v[:2] < ACTUATOR_REMOVED)
    if configured == "auto":
        return "rates", None
    if configured == "actuator" and not actuator_ok:
        if v is None:
            return configured, (
                "the vehicle did not say its version: if it is PX4 >= 1.14 it will ignore "
                "SET_ACTUATOR_CONTROL_TARGET (use --output rates)"
            )
        raise ValueError(
            f"the vehicle runs {ident.describe()}, which removed SET_ACTUATOR_CONTROL_TARGET "
            "(PX4 PR #20837): use --output rates or attitude"
        )
    return configured, None
