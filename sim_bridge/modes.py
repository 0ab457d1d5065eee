"""PX4's flight-mode rules for a multicopter without RC: which modes exist, what each needs
to run, which prevent arming, how DO_SET_MODE / SET_MODE are decoded, and where the
offboard-loss failsafe ends up. No state, no I/O: the autopilot asks, these answer.

Sources (PX4 v1.14+): ``src/modules/commander/ModeUtil/mode_requirements.cpp`` (needs),
``HealthAndArmingChecks/checks/modeCheck.cpp`` (prevents arming),
``UserModeIntention.cpp`` (disarmed: every change accepted), ``Commander.cpp``
``handle_command`` (DO_SET_MODE decoding, TEMPORARILY_REJECTED),
``src/modules/mavlink/mavlink_receiver.cpp`` ``handle_message_set_mode`` (SET_MODE becomes a
DO_SET_MODE), ``failsafe/failsafe.cpp`` ``checkModeFallback`` (offboard loss), and
``src/modules/mavlink/streams/HEARTBEAT.hpp`` (base_mode flags).
"""

from __future__ import annotations

from dataclasses import dataclass

from quadmrac_offboard.common import px4
from quadmrac_offboard.common.px4 import (
    ACRO,
    ALTCTL,
    AUTO,
    MANUAL,
    OFFBOARD,
    POSCTL,
    STABILIZED,
    SUB_LAND,
    SUB_LOITER,
    SUB_MISSION,
    SUB_RTL,
    SUB_TAKEOFF,
    TERMINATION,
    Mode,
)

HOLD: Mode = (AUTO, SUB_LOITER)
LAND: Mode = (AUTO, SUB_LAND)
RTL: Mode = (AUTO, SUB_RTL)
TAKEOFF: Mode = (AUTO, SUB_TAKEOFF)
MISSION: Mode = (AUTO, SUB_MISSION)
OFFBOARD_MODE: Mode = (OFFBOARD, 0)
POSCTL_MODE: Mode = (POSCTL, 0)
TERMINATED: Mode = (TERMINATION, 0)
BOOT_MODE = HOLD  # Commander's user intention at boot (UserModeIntention.hpp)

# The modes a client may ask for (what PX4's DO_SET_MODE decodes to, for a multicopter).
SELECTABLE: dict[Mode, str] = {
    m: px4.MODE_NAMES[m]
    for m in (
        (MANUAL, 0),
        (ALTCTL, 0),
        (POSCTL, 0),
        MISSION,
        HOLD,
        RTL,
        LAND,
        TAKEOFF,
        (ACRO, 0),
        OFFBOARD_MODE,
        (STABILIZED, 0),
    )
}
MODE_NAMES = {**SELECTABLE, TERMINATED: "TERMINATION"}
# These need manual control (RC or MANUAL_CONTROL): this vehicle has none, so they never
# "can run" (mode_requirements.cpp: mode_req_manual_control).
NEEDS_MANUAL = frozenset({MANUAL, ALTCTL, POSCTL, STABILIZED, ACRO})
# Navigator modes: the vehicle's own flight tasks drive the position controller.
NAVIGATOR = frozenset({HOLD, RTL, LAND, TAKEOFF, MISSION})
PREVENTS_ARMING = frozenset({RTL, LAND, TERMINATED})

ACCEPTED = 0
TEMPORARILY_REJECTED = 1
DENIED = 2


@dataclass(frozen=True)
class Readiness:
    """What the mode requirements are judged on, at one instant."""

    local_position: bool  # horizontal position and velocity estimate valid
    global_position: bool  # ... and referenced to the globe (GPS)
    altitude: bool
    home: bool
    offboard_signal: bool  # a fresh setpoint (offboardCheck.cpp)
    mission_valid: bool


def why_cannot_run(mode: Mode, r: Readiness) -> str | None:
    """None if ``mode`` can run now, else PX4's reason (mode_requirements.cpp)."""
    main = mode[0]
    if main in NEEDS_MANUAL:
        return "manual control lost"  # PX4's arming check text: "Manual control lost"
    if mode == OFFBOARD_MODE:
        return None if r.offboard_signal else "no offboard signal"
    if not r.altitude:
        return "no altitude estimate"
    if mode in (TAKEOFF, LAND):
        return None if r.local_position else "no local position"
    if mode in (HOLD, MISSION, RTL):
        if not (r.local_position and r.global_position):
            return "no global position"
        if mode == RTL and not r.home:
            return "no home position"
        if mode == MISSION and not r.mission_valid:
            return "no valid mission"
        return None
    if mode == TERMINATED:
        return None
    return "mode not supported"


def decode_set_mode(base: int, main: int, sub: int) -> tuple[Mode | None, str | None]:
    """DO_SET_MODE's (base_mode, custom main, custom sub) as Commander decodes them:
    (mode, None) for a request, (None, None) for one that asks for nothing (ACCEPTED with
    no change), (None, why) for an unsupported AUTO sub mode (TEMPORARILY_REJECTED)."""
    if base & px4.CUSTOM_MODE_ENABLED:
        if main == AUTO:
            if sub == 0:
                return MISSION, None  # PX4: AUTO without a sub mode means MISSION
            mode = (AUTO, sub)
            if mode in SELECTABLE:
                return mode, None
            return None, "Unsupported auto mode"
        mode = (main, 0)
        return (mode, None) if mode in SELECTABLE else (None, None)
    # Base mode only (MAV_MODE_FLAG_*): AUTO 4, GUIDED 8, STABILIZE 16, MANUAL_INPUT 64.
    if base & 4:
        return MISSION, None
    if base & 64:
        if base & 8:
            return POSCTL_MODE, None
        if base & 16:
            return (STABILIZED, 0), None
        return (MANUAL, 0), None
    return None, None


# NAV_RCL_ACT: 1 Hold, 2 Return (default), 3 Land, 5 Terminate, 6 Disarm (None).
RC_LOSS_ACTIONS: dict[int, tuple[str, Mode | None]] = {
    1: ("Hold", HOLD),
    2: ("Return", RTL),
    3: ("Land", LAND),
    5: ("Terminate", TERMINATED),
    6: ("Disarm", None),
}


def offboard_loss_target(action: int, rcl_action: int, r: Readiness) -> tuple[str, Mode | None]:
    """Where COM_OBL_RC_ACT sends a vehicle without RC (failsafe.cpp checkModeFallback):
    (action name, mode), mode None for Disarm. Position/Altitude/Manual need manual
    control, which is lost, so the RC-loss action (NAV_RCL_ACT) replaces them; whatever
    cannot run degrades to RTL, then Land, then Descend (failsafe framework)."""
    names = {
        0: "Position",
        1: "Altitude",
        2: "Manual",
        3: "Return",
        4: "Land",
        5: "Hold",
        6: "Terminate",
        7: "Disarm",
    }
    name = names.get(action, "Position")
    if action == 7:
        return name, None
    if action == 6:
        return name, TERMINATED
    target = {3: RTL, 4: LAND, 5: HOLD}.get(action)
    if target is None:  # needs manual control, which is lost: the RC-loss action instead
        rcl_name, rcl = RC_LOSS_ACTIONS.get(rcl_action, RC_LOSS_ACTIONS[2])
        name = f"{name} (no manual control: {rcl_name})"
        if rcl is None:
            return name, None
        target = rcl
    return name, degrade(target, r)


def degrade(mode: Mode, r: Readiness) -> Mode:
    """The first of mode, RTL, Land that can run (Land without a position is PX4's
    Descend, shown as AUTO.LAND too)."""
    if mode == TERMINATED or why_cannot_run(mode, r) is None:
        return mode
    if mode != LAND and why_cannot_run(RTL, r) is None:
        return RTL
    return LAND


def base_mode_flags(mode: Mode, armed: bool, attitude_controlled: bool) -> int:
    """HEARTBEAT.base_mode as PX4's HEARTBEAT stream fills it: custom always, armed,
    manual input (manual modes), stabilise (attitude controlled), auto+stabilise+guided
    in navigator modes. ``attitude_controlled`` matters in OFFBOARD only (rates and
    actuator setpoints switch the attitude loop off)."""
    flags = px4.CUSTOM_MODE_ENABLED | (px4.ARMED if armed else 0)
    main = mode[0]
    if main in NEEDS_MANUAL:
        flags |= 64
        if main != ACRO:
            flags |= 16
    elif main == AUTO:
        flags |= 4 | 8 | 16
    elif main == OFFBOARD and attitude_controlled:
        flags |= 16
    return flags


def mode_name(mode: Mode) -> str:
    return MODE_NAMES.get(mode, f"{mode[0]}/{mode[1]}")
