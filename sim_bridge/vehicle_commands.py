"""The vehicle's MAVLink commands (COMMAND_LONG / COMMAND_INT, and SET_MODE, which PX4
turns into a DO_SET_MODE command): what each answers and does, as Commander.cpp and
mavlink_receiver.cpp answer them. The state lives in the :class:`~sim_bridge.autopilot.
Autopilot`; this class holds the handlers (docs/mavlink.md names the PX4 source of each).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common import px4
from quadmrac_offboard.common.codec import Frame
from quadmrac_offboard.common.px4 import Mode
from sim_bridge import failure_injection as fi
from sim_bridge import modes
from sim_bridge import telemetry as tm
from sim_bridge.streams import MAX_RATE_HZ, STREAMABLE

if TYPE_CHECKING:
    from sim_bridge.autopilot import Autopilot

M = mavlink
ACCEPTED = M.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = M.MAV_RESULT_DENIED
UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED
FAILED = M.MAV_RESULT_FAILED
SEV_CRITICAL, SEV_WARNING = M.MAV_SEVERITY_CRITICAL, M.MAV_SEVERITY_WARNING


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


class Commands:
    """The command handlers of one vehicle."""

    def __init__(self, ap: Autopilot) -> None:
        self.ap = ap
        self._frame: int | None = None  # COMMAND_INT's frame, None for COMMAND_LONG

    @property
    def _frame_int(self) -> bool:
        """param5/6 of the command being handled are degE7 (COMMAND_INT)."""
        return self._frame is not None

    def _ack(self, f: Frame, command: int, result: int) -> None:
        self.ap._ack(f, command, result)

    def on_command_long(self, f: Frame) -> None:
        m = f.msg
        self._command(
            f,
            m.target_system,
            m.target_component,
            int(m.command),
            [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7],
            None,
        )

    def on_command_int(self, f: Frame) -> None:
        m = f.msg
        # x, y: lat/lon in degE7 for global frames; kept as such in p[4], p[5].
        self._command(
            f,
            m.target_system,
            m.target_component,
            int(m.command),
            [m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z],
            int(m.frame),
        )

    def _command(
        self, f: Frame, ts: int, tc: int, cmd: int, p: list[float], frame: int | None
    ) -> None:
        if not self.ap._for_us(f, ts, tc):
            return
        self._frame = frame
        handler = self._command_table().get(cmd)
        if handler is None:
            self.ap.rejects["unsupported command"] += 1
            self._ack(f, cmd, UNSUPPORTED)
            return
        handler(f, p)

    def _command_table(self) -> dict[int, Callable[[Frame, list[float]], None]]:
        return {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            M.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_message_interval,
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_message_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda f, p: self._send_once(
                f, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            ),
            M.MAV_CMD_REQUEST_PROTOCOL_VERSION: lambda f, p: self._send_once(
                f, M.MAV_CMD_REQUEST_PROTOCOL_VERSION, tm.ProtocolVersion.id
            ),
            M.MAV_CMD_GET_HOME_POSITION: lambda f, p: self._send_once(
                f, M.MAV_CMD_GET_HOME_POSITION, M.MAVLINK_MSG_ID_HOME_POSITION
            ),
            M.MAV_CMD_NAV_LAND: lambda f, p: self._cmd_mode(f, M.MAV_CMD_NAV_LAND, modes.LAND),
            M.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda f, p: self._cmd_mode(
                f, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, modes.RTL
            ),
            M.MAV_CMD_DO_REPOSITION: self._cmd_reposition,
            M.MAV_CMD_MISSION_START: self._cmd_mission_start,
            M.MAV_CMD_DO_SET_MISSION_CURRENT: self._cmd_set_mission_current,
            M.MAV_CMD_DO_CHANGE_SPEED: self._cmd_change_speed,
            M.MAV_CMD_DO_FLIGHTTERMINATION: self._cmd_terminate,
            M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: self._cmd_reboot,
            M.MAV_CMD_INJECT_FAILURE: self._cmd_inject_failure,
        }

    def _cmd_arm(self, f: Frame, p: list[float]) -> None:
        cmd = M.MAV_CMD_COMPONENT_ARM_DISARM
        if not _finite(p[0]) or p[0] not in (0.0, 1.0):
            # Commander: STATUSTEXT "Unsupported ARM_DISARM param" and no ACK at all
            self.ap.rejects["arm: param1 not 0 or 1"] += 1
            self.ap._statustext(SEV_CRITICAL, "Unsupported ARM_DISARM param")
            return
        force = _finite(p[1]) and int(p[1]) == px4.FORCE_MAGIC
        if p[0] == 1.0:
            if self.ap.armed:
                self._ack(f, cmd, ACCEPTED)
                return
            # From MAVLink the preflight checks run even when forced (PX4 >= 1.14).
            why = self.ap.arming_denied()
            if why is not None:
                self._ack(f, cmd, TEMPORARILY_REJECTED)
                self.ap._event("arm_denied", f"Arming denied: {why}", SEV_CRITICAL)
                return
            self._ack(f, cmd, ACCEPTED)
            self.ap._arm()
        else:
            if not self.ap.armed:
                self._ack(f, cmd, ACCEPTED)
                return
            if not self.ap.landed and not force:
                self._ack(f, cmd, TEMPORARILY_REJECTED)
                self.ap._event("disarm_denied", "Disarming denied: not landed", SEV_CRITICAL)
                return
            self._ack(f, cmd, ACCEPTED)
            self.ap._disarm("Disarmed by external command")

    def _mode_command(self, base: float, main: float, sub: float) -> tuple[int, str]:
        """DO_SET_MODE's outcome (Commander.cpp): ACCEPTED, also for a request that names
        no mode; TEMPORARILY_REJECTED when the mode cannot be entered now."""
        if not _finite(base, main, sub):
            return DENIED, "mode parameters not finite"
        mode, why = modes.decode_set_mode(int(base), int(main), int(sub))
        if mode is None:
            return (TEMPORARILY_REJECTED, why) if why else (ACCEPTED, "")
        return self.ap.request_mode(mode)

    def _cmd_set_mode(self, f: Frame, p: list[float]) -> None:
        res, why = self._mode_command(p[0], p[1], p[2])
        self._ack(f, M.MAV_CMD_DO_SET_MODE, res)
        if res != ACCEPTED:
            self.ap._statustext(SEV_CRITICAL, f"Switching mode denied: {why}")

    def on_set_mode(self, f: Frame) -> None:
        # mavlink_receiver.cpp turns SET_MODE into a DO_SET_MODE vehicle command: it is
        # answered by COMMAND_ACK(176), addressed to the sender.
        m = f.msg
        if not self.ap._for_us(f, m.target_system, None):
            return
        cm = int(m.custom_mode)
        res, why = self._mode_command(float(m.base_mode), (cm >> 16) & 0xFF, (cm >> 24) & 0xFF)
        self._ack(f, M.MAV_CMD_DO_SET_MODE, res)
        if res != ACCEPTED:
            self.ap._statustext(SEV_CRITICAL, f"Switching mode denied: {why}")

    def _cmd_mode(self, f: Frame, cmd: int, mode: Mode) -> None:
        res, _ = self.ap.request_mode(mode)
        self._ack(f, cmd, res)
        if res != ACCEPTED:
            name = modes.mode_name(mode)
            self.ap._statustext(SEV_CRITICAL, f"Switching to {name} is currently not available")

    def _cmd_takeoff(self, f: Frame, p: list[float]) -> None:
        """NAV_TAKEOFF (Commander: only the mode change; navigator takeoff.cpp: param7 the
        altitude AMSL, at least MIS_TAKEOFF_ALT above home; param5/6 lat/lon if finite)."""
        ap = self.ap
        mis = ap.params.value("MIS_TAKEOFF_ALT")
        alt_rel = mis
        if math.isfinite(p[6]):
            alt_rel = p[6] - ap.v.home_alt_m
            if alt_rel < mis:
                ap._statustext(SEV_WARNING, "Using minimum takeoff altitude")
                alt_rel = mis
        xy = None
        if self._frame_int and math.isfinite(p[4]) and math.isfinite(p[5]):
            xy = ap.nav.local_of(p[4] * 1e-7, p[5] * 1e-7, 0.0, 6)[:2]
        elif math.isfinite(p[4]) and math.isfinite(p[5]) and (p[4] != 0 or p[5] != 0):
            xy = ap.nav.local_of(p[4], p[5], 0.0, 6)[:2]
        ap.takeoff_request = (-alt_rel, xy)
        if ap.mode == modes.TAKEOFF:
            ap.navigation.start_task()  # a new takeoff target while taking off
        self._cmd_mode(f, M.MAV_CMD_NAV_TAKEOFF, modes.TAKEOFF)

    def _cmd_reposition(self, f: Frame, p: list[float]) -> None:
        """DO_REPOSITION (Commander: param2 must be exactly CHANGE_MODE, else UNSUPPORTED;
        then HOLD; navigator loiter.cpp flies to param5/6 at param7, speed param1)."""
        ap = self.ap
        cmd = M.MAV_CMD_DO_REPOSITION
        if not math.isfinite(p[1]) or int(p[1]) != 1:
            self._ack(f, cmd, UNSUPPORTED)
            return
        res, _ = ap.request_mode(modes.HOLD)
        self._ack(f, cmd, res)
        if res != ACCEPTED:
            ap._statustext(SEV_CRITICAL, "Switching to Hold is currently not available")
            return
        s = ap.navigation.nav_state()
        target = s.pos.copy()
        frame = self._frame if self._frame is not None else M.MAV_FRAME_GLOBAL
        lat, lon = (p[4] * 1e-7, p[5] * 1e-7) if self._frame_int else (p[4], p[5])
        if math.isfinite(lat) and math.isfinite(lon):
            target[:2] = ap.nav.local_of(lat, lon, 0.0, 6)[:2]
        if math.isfinite(p[6]):
            target[2] = ap.nav.local_of(0.0, 0.0, p[6], frame)[2]
        if not ap.armed:
            return  # PX4 (navigator_main.cpp): accepted, but taken only while armed
        ap.nav.reposition(s, target, p[0] if math.isfinite(p[0]) else -1.0, p[3])

    def _cmd_mission_start(self, f: Frame, p: list[float]) -> None:
        """MISSION_START (Commander): DENIED without a valid mission or with param1 out of
        range; else MISSION and arm."""
        ap = self.ap
        cmd = M.MAV_CMD_MISSION_START
        n = len(ap.missions.mission)
        first = int(p[0]) if math.isfinite(p[0]) else -1
        if not ap.missions.valid() or not -1 <= first < n:
            self._ack(f, cmd, DENIED)
            return
        if first >= 0:
            ap.missions.set_current(first)
        res, _ = ap.request_mode(modes.MISSION)
        if res == ACCEPTED and not ap.armed:
            denied = ap.arming_denied()
            if denied is not None:
                res = TEMPORARILY_REJECTED
                ap._event("arm_denied", f"Arming denied: {denied}", SEV_CRITICAL)
            else:
                ap._arm()
        self._ack(f, cmd, res)

    def _cmd_set_mission_current(self, f: Frame, p: list[float]) -> None:
        ap = self.ap
        cmd = M.MAV_CMD_DO_SET_MISSION_CURRENT
        if not math.isfinite(p[0]) or not ap.missions.set_current(int(p[0])):
            self._ack(f, cmd, DENIED)
            return
        self._ack(f, cmd, ACCEPTED)
        if ap.mode == modes.MISSION and ap.armed:
            ap.navigation.start_task()
        ap._broadcast(ap.navigation.make_mission_current())

    def _cmd_change_speed(self, f: Frame, p: list[float]) -> None:
        if not math.isfinite(p[1]):
            self._ack(f, M.MAV_CMD_DO_CHANGE_SPEED, DENIED)
            return
        self.ap.nav.cruise_override = p[1] if p[1] > 0 else -1.0
        self._ack(f, M.MAV_CMD_DO_CHANGE_SPEED, ACCEPTED)

    def _cmd_reboot(self, f: Frame, p: list[float]) -> None:
        """PREFLIGHT_REBOOT_SHUTDOWN (Commander): param1 0 does nothing (ACCEPTED); 1 or 3
        (reboot) ACCEPTED while disarmed, the only way out of TERMINATION; anything else,
        or armed, DENIED."""
        cmd = M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
        p1 = round(p[0]) if math.isfinite(p[0]) else -1
        if p1 == 0:
            self._ack(f, cmd, ACCEPTED)
        elif p1 in (1, 3) and not self.ap.armed:
            self._ack(f, cmd, ACCEPTED)
            self.ap.reboot()
        else:
            self._ack(f, cmd, DENIED)

    def _cmd_terminate(self, f: Frame, p: list[float]) -> None:
        cmd = M.MAV_CMD_DO_FLIGHTTERMINATION
        if not _finite(p[0]) or p[0] <= 0.5:
            self._ack(f, cmd, ACCEPTED)  # PX4: param1 <= 0.5 does nothing
            return
        if not self.ap.armed:
            self._ack(f, cmd, DENIED)
            return
        self._ack(f, cmd, ACCEPTED)
        self.ap._event("terminate", "Flight termination by external command", SEV_CRITICAL)
        self.ap._terminate()

    def _cmd_inject_failure(self, f: Frame, p: list[float]) -> None:
        cmd = M.MAV_CMD_INJECT_FAILURE
        if self.ap.params.value("SYS_FAILURE_EN") != 1:
            self._ack(f, cmd, DENIED)  # mavlink_receiver.cpp: failure injection disabled
            self.ap._statustext(SEV_WARNING, "Failure injection disabled (SYS_FAILURE_EN)")
            return
        if not _finite(p[0], p[1], p[2]):
            self._ack(f, cmd, DENIED)
            return
        unit, kind, inst = round(p[0]), round(p[1]), round(p[2])
        if not self.ap.injected.inject(unit, kind, inst, self.ap.now):
            self._ack(f, cmd, UNSUPPORTED)
            return
        if unit == fi.MOTOR and self.ap.armed:
            self.ap._apply_motor_failures()
        self._ack(f, cmd, ACCEPTED)
        uname = fi.UNIT_NAMES.get(unit, str(unit))
        tname = fi.TYPE_NAMES[kind] if 0 <= kind < len(fi.TYPE_NAMES) else str(kind)
        self.ap._event("failure", f"Failure injected: {uname} {tname}", SEV_WARNING)

    def _cmd_message_interval(self, f: Frame, p: list[float]) -> None:
        cmd = M.MAV_CMD_SET_MESSAGE_INTERVAL
        if not _finite(p[0], p[1]):
            self._ack(f, cmd, DENIED)
            return
        mid, us = int(p[0]), p[1]
        if mid not in STREAMABLE:
            self._ack(f, cmd, UNSUPPORTED)
            return
        sched = self.ap.links[self.ap._rx_link]
        if us == 0:
            hz = sched.default(mid)
        elif us < 0:
            hz = 0.0
        else:
            hz = 1e6 / us
        if hz > MAX_RATE_HZ:
            self._ack(f, cmd, DENIED)
            self.ap._statustext(SEV_WARNING, f"interval {us:.0f} us below 1000 us")
            return
        sched.set_rate(mid, hz, self.ap.steps)
        self._ack(f, cmd, ACCEPTED)

    def _cmd_get_message_interval(self, f: Frame, p: list[float]) -> None:
        if not _finite(p[0]):
            self._ack(f, M.MAV_CMD_GET_MESSAGE_INTERVAL, DENIED)
            return
        mid = int(p[0])
        self._ack(f, M.MAV_CMD_GET_MESSAGE_INTERVAL, ACCEPTED)
        us = self.ap.links[self.ap._rx_link].interval_us(mid) if mid in STREAMABLE else 0.0
        # clamped to the fields' types: a rate of 1e-9 Hz must not fail to pack
        self.ap._reply(
            self.ap.mav.message_interval_encode(mid & 0xFFFF, int(min(round(us), 2**31 - 1)))
        )

    def _cmd_request_message(self, f: Frame, p: list[float]) -> None:
        if not _finite(p[0]):
            self._ack(f, M.MAV_CMD_REQUEST_MESSAGE, DENIED)
            return
        self._send_once(f, M.MAV_CMD_REQUEST_MESSAGE, int(p[0]))

    def _send_once(self, f: Frame, cmd: int, mid: int) -> None:
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._ack(f, cmd, ACCEPTED)
            self.ap._reply(self._autopilot_version())
            return
        if mid == tm.ProtocolVersion.id:
            self._ack(f, cmd, ACCEPTED)
            self.ap._reply(tm.ProtocolVersion())
            return
        if mid in tm.EMIT_ORDER or mid == tm.HEARTBEAT:
            if mid == tm.GLOBAL_POSITION_INT and self.ap.injected.gps_off:
                self._ack(f, cmd, FAILED)  # no global position to send
                return
            self._ack(f, cmd, ACCEPTED)
            self.ap._reply(self.ap.make_message(mid))
            return
        self._ack(f, cmd, UNSUPPORTED)

    # MAV_PROTOCOL_CAPABILITY bits PX4 sets (mavlink_main.cpp send_autopilot_capabilities):
    # MISSION_FLOAT/INT, PARAM_FLOAT, COMMAND_INT, PARAM_ENCODE_BYTEWISE, FTP,
    # SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED, SET_ACTUATOR_TARGET,
    # FLIGHT_TERMINATION, MAVLINK2, MISSION_FENCE, MISSION_RALLY (= 60 671).
    CAPABILITIES = 0xECFF

    def _autopilot_version(self) -> Any:
        sw = (1 << 24) | (14 << 16) | (0 << 8) | 0xFF  # reports itself as 1.14.0 release
        return self.ap.mav.autopilot_version_encode(
            self.CAPABILITIES, sw, 0, 0, 0, b"quadmrac", b"\0" * 8, b"\0" * 8, 0, 0, 0x51D0
        )
