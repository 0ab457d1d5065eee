"""``quadmrac fly --transport mavsdk``: the same flight logic over the ``mavsdk`` package.

FlightSession speaks in MAVLink messages. This adapter feeds it what MAVSDK's telemetry
subscriptions deliver, rebuilt as the messages they came from (ATTITUDE from attitude_euler
and attitude_angular_velocity_body, LOCAL_POSITION_NED from position_velocity_ned, a
HEARTBEAT from armed and flight_mode), and turns what the session sends into MAVSDK calls:

| session sends | MAVSDK call |
|---|---|
| SET_MESSAGE_INTERVAL ATTITUDE | telemetry.set_rate_attitude_euler |
| SET_MESSAGE_INTERVAL LOCAL_POSITION_NED | telemetry.set_rate_position_velocity_ned |
| SET_ATTITUDE_TARGET, attitude (type_mask 7) | offboard.set_attitude (degrees) |
| SET_ATTITUDE_TARGET, body rates (type_mask 128) | offboard.set_attitude_rate (degrees/s) |
| DO_SET_MODE OFFBOARD / AUTO.LAND / AUTO.LOITER | offboard.start / action.land / action.hold |
| DO_SET_MODE POSCTL | refused (no MAVSDK call): the hand over asks for HOLD next |
| REQUEST_MESSAGE AUTOPILOT_VERSION | info.get_version, handed back as AUTOPILOT_VERSION |
| ARM / DISARM | action.arm / action.disarm |

The actuator output is refused on this transport: MAVSDK 4.1 puts one
SET_ACTUATOR_CONTROL_TARGET on the wire for 250 set_actuator_control calls (it streams them
at its own 20 Hz once OFFBOARD is active), where set_attitude and set_attitude_rate send
every call. Each command's outcome comes back to the session as a COMMAND_ACK. MAVSDK sends its own
heartbeats (as a companion computer) and re-sends the last setpoint at 20 Hz by itself, so
it cannot drive a lockstep vehicle (every re-send would advance it): use it in real time.
Diagnostics and the controller's parameters need a MAVLink link of their own and are not
offered on this transport.
"""

from __future__ import annotations

import asyncio
import math
import signal
import time
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common.codec import Frame
from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.kinematics import quaternion_to_euler
from quadmrac_offboard.common.links import LinkSpec
from quadmrac_offboard.offboard.app import FlyApp
from quadmrac_offboard.offboard.session import Phase

# flight_mode -> (main, sub) of PX4's custom_mode, for the rebuilt heartbeat
_MODES = {
    "OFFBOARD": (6, 0),
    "POSCTL": (3, 0),
    "ALTCTL": (2, 0),
    "MANUAL": (1, 0),
    "STABILIZED": (7, 0),
    "ACRO": (5, 0),
    "HOLD": (4, 3),
    "MISSION": (4, 4),
    "RETURN_TO_LAUNCH": (4, 5),
    "LAND": (4, 6),
    "TAKEOFF": (4, 2),
    "READY": (4, 1),
}
MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
MAV_RESULT_DENIED = mavlink.MAV_RESULT_DENIED
MAV_RESULT_FAILED = mavlink.MAV_RESULT_FAILED


def mavsdk_url(spec: LinkSpec) -> str:
    """MAVSDK's connection URL for a link (MAVSDK 4 names a TCP client ``tcpout``)."""
    if spec.kind == "serial":
        return f"serial://{spec.device}:{spec.baud}"
    kind = {"udpin": "udpin", "udpout": "udpout", "tcp": "tcpout", "tcpin": "tcpin"}[spec.kind]
    return f"{kind}://{spec.host}:{spec.port}"


class MavsdkFlyApp(FlyApp):
    """FlyApp with MAVSDK underneath instead of our UDP endpoint and codec."""

    def __init__(self, cfg: ExperimentConfig, connect: LinkSpec | str, **kw: Any) -> None:
        super().__init__(cfg, connect=connect, fast=False, **kw)  # no datagrams of ours
        self.url = mavsdk_url(self.link)
        if cfg.offboard.output == "actuator":
            # Measured with mavsdk 4.1: 250 set_actuator_control calls in 1 s put one
            # SET_ACTUATOR_CONTROL_TARGET on the wire (it re-sends at 20 Hz only once
            # OFFBOARD is active), while set_attitude sent all 250: torque at 20 Hz would
            # not be this controller, and OFFBOARD cannot be entered (no stream before it).
            raise ValueError(
                "--transport mavsdk flies the rates or attitude output (MAVSDK sends "
                "set_actuator_control at 20 Hz, not per call); use --output rates, or "
                "--transport pymavlink for the actuator output"
            )
        self.vmav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.armed = False
        self.flight_mode = "UNKNOWN"
        self.rates = (0.0, 0.0, 0.0)
        self.z_ned = (0.0, 0.0)
        self.sys: Any = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.calls = 0
        self._hb_t = 0.0
        self._attitude_cls: Any = None
        self._attitude_rate_cls: Any = None
        self.call_errors: dict[str, int] = {}

    # ------------------------------------------------------------------ MAVSDK -> session
    def _feed(self, msg: Any, t_in: float | None = None) -> None:
        f = Frame(msg, b"", 1, 1, msg.get_msgId(), 2, False)
        self.rx += 1
        out = self.session.on_frame(f, time.monotonic())
        self._send(out)
        if t_in is not None and out and self.session.phase == Phase.FLY:
            self.latencies.add(time.perf_counter() - t_in)
            if self._fly_t0 is None:
                self._fly_t0 = t_in
            self._fly_t1 = time.perf_counter()
            self._fly_vt = self.session.flight_time()
        self._after_input()

    def _heartbeat(self) -> None:
        main, sub = _MODES.get(self.flight_mode, (0, 0))
        base = 1 | (128 if self.armed else 0)
        self._feed(self.vmav.heartbeat_encode(2, 12, base, (main << 16) | (sub << 24), 4, 3))

    def _on_euler(self, e: Any) -> None:
        t_in = time.perf_counter()
        if t_in - self._hb_t >= 1.0:  # the vehicle's heartbeat, as the session expects it
            self._hb_t = t_in
            self._heartbeat()
        ms = int(e.timestamp_us // 1000)
        p, q, r = self.rates
        msg = self.vmav.attitude_encode(
            ms,
            math.radians(e.roll_deg),
            math.radians(e.pitch_deg),
            math.radians(e.yaw_deg),
            p,
            q,
            r,
        )
        self._feed(msg, t_in)

    def _on_rates(self, w: Any) -> None:
        self.rates = (w.roll_rad_s, w.pitch_rad_s, w.yaw_rad_s)

    def _on_pos(self, pv: Any) -> None:
        ms = int(self.session.vt * 1000)
        msg = self.vmav.local_position_ned_encode(
            ms, 0.0, 0.0, pv.position.down_m, 0.0, 0.0, pv.velocity.down_m_s
        )
        self._feed(msg)

    def _on_armed(self, armed: bool) -> None:
        if armed != self.armed:
            self.armed = bool(armed)
            self._heartbeat()

    def _on_mode(self, mode: Any) -> None:
        name = getattr(mode, "name", str(mode))
        if name != self.flight_mode:
            self.flight_mode = name
            self._heartbeat()

    # ------------------------------------------------------------------ session -> MAVSDK
    def _send(self, msgs: list[Any]) -> None:
        for m in msgs:
            self.tx += 1
            kind = m.get_type()
            if kind == "SET_ATTITUDE_TARGET":
                self._setpoint("set_attitude_rate" if m.type_mask & 128 else "set_attitude", m)
            elif kind == "COMMAND_LONG":
                self._command(m)
            # HEARTBEAT: MAVSDK sends its own; diagnostics: not on this transport

    def _setpoint(self, call: str, m: Any) -> None:
        # The setpoint classes, imported once in run(): this is the 250 Hz path.
        Attitude, AttitudeRate = self._attitude_cls, self._attitude_rate_cls
        try:
            if call == "set_attitude_rate":
                self.offboard.set_attitude_rate(
                    AttitudeRate(
                        math.degrees(m.body_roll_rate),
                        math.degrees(m.body_pitch_rate),
                        math.degrees(m.body_yaw_rate),
                        float(m.thrust),
                    )
                )
            else:
                roll, pitch, yaw = quaternion_to_euler(*(float(v) for v in m.q))
                self.offboard.set_attitude(
                    Attitude(
                        math.degrees(roll), math.degrees(pitch), math.degrees(yaw), float(m.thrust)
                    )
                )
            self.calls += 1
        except Exception as exc:  # a refused setpoint: counted, the flight goes on
            key = f"{call}: {type(exc).__name__}"
            self.call_errors[key] = self.call_errors.get(key, 0) + 1

    def _command(self, m: Any) -> None:
        cmd = int(m.command)
        if cmd == 511:  # SET_MESSAGE_INTERVAL
            hz = 1e6 / m.param2 if m.param2 > 0 else 0.0
            if int(m.param1) == 30:
                self._blocking(cmd, self.telemetry.set_rate_attitude_euler, hz)
            elif int(m.param1) == 32:
                self._blocking(cmd, self.telemetry.set_rate_position_velocity_ned, hz)
            else:
                self._ack(cmd, MAV_RESULT_ACCEPTED)
        elif cmd == 176:
            main, sub = int(m.param2), int(m.param3)
            if main == 6:
                self._blocking(cmd, self.offboard.start)
            elif main == 4 and sub == 6:
                self._blocking(cmd, self.action.land)
            elif main == 4 and sub == 3:
                self._blocking(cmd, self.action.hold)
            else:  # MAVSDK has no call for POSCTL: refused, the hand over asks for HOLD
                self._ack(cmd, MAV_RESULT_DENIED)
        elif cmd == 400:
            self._blocking(cmd, self.action.arm if m.param1 >= 0.5 else self.action.disarm)
        elif cmd == 512 and int(m.param1) == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._version()
        else:
            self._ack(cmd, MAV_RESULT_DENIED)

    def _version(self) -> None:
        """The session asks who the vehicle is: MAVSDK's info plugin has read its
        AUTOPILOT_VERSION; it is handed to the session as that message."""
        assert self.loop is not None
        loop = self.loop

        def call() -> Any:
            try:
                return self.info.get_version()
            except Exception:  # not known (yet): the session retries, then goes without
                return None

        def done(fut: Any) -> None:
            v = fut.result()
            if v is None:
                return
            sw = (v.flight_sw_major << 24) | (v.flight_sw_minor << 16) | (v.flight_sw_patch << 8)
            try:  # MAVSDK gives flight_custom_version as the hex of its 8 bytes
                custom = bytes.fromhex(v.flight_sw_git_hash)[:8]
            except ValueError:
                custom = b""
            self._feed(
                self.vmav.autopilot_version_encode(
                    0, sw | 0xFF, 0, 0, 0, custom.ljust(8, b"\0"), bytes(8), bytes(8), 0, 0, 0
                )
            )

        loop.run_in_executor(None, call).add_done_callback(
            lambda f: loop.call_soon_threadsafe(done, f)
        )

    def _blocking(self, cmd: int, fn: Any, *args: Any) -> None:
        """Run a blocking MAVSDK call off the loop; its outcome comes back as an ACK."""
        assert self.loop is not None
        loop = self.loop

        def call() -> int:
            try:
                fn(*args)
                return MAV_RESULT_ACCEPTED
            except Exception as exc:
                name = type(exc).__name__
                key = f"{getattr(fn, '__name__', 'call')}: {name}"
                self.call_errors[key] = self.call_errors.get(key, 0) + 1
                return MAV_RESULT_DENIED if "DENIED" in str(exc) else MAV_RESULT_FAILED

        fut = loop.run_in_executor(None, call)
        fut.add_done_callback(lambda f: self._ack(cmd, f.result()))

    def _ack(self, cmd: int, result: int) -> None:
        self._feed(self.vmav.command_ack_encode(cmd, result))

    # ------------------------------------------------------------------ run
    async def run(self, handle_signals: bool = False) -> dict[str, Any]:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.info import Info
        from mavsdk.plugins.offboard import Attitude, AttitudeRate, Offboard
        from mavsdk.plugins.telemetry import Telemetry

        self._attitude_cls, self._attitude_rate_cls = Attitude, AttitudeRate
        self.loop = asyncio.get_running_loop()
        loop = self.loop
        conf = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        if handle_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, self.interrupt)
        async with Mavsdk(conf) as m:
            await m.add_any_connection(self.url)
            system = await m.first_autopilot(self.cfg.offboard.connect_timeout_s)
            if system is None:
                self.session.abort(
                    f"no autopilot heartbeat in {self.cfg.offboard.connect_timeout_s:g} s "
                    "(MAVSDK found none)"
                )
                return self.summary()
            raw = system._system
            self.telemetry, self.offboard, self.action = Telemetry(raw), Offboard(raw), Action(raw)
            self.info = Info(raw)

            def on(fn: Any) -> Any:
                return lambda data, _ud=None: loop.call_soon_threadsafe(fn, data)

            subs = [
                self.telemetry.subscribe_attitude_angular_velocity_body(on(self._on_rates)),
                self.telemetry.subscribe_position_velocity_ned(on(self._on_pos)),
                self.telemetry.subscribe_armed(on(self._on_armed)),
                self.telemetry.subscribe_flight_mode(on(self._on_mode)),
                self.telemetry.subscribe_attitude_euler(on(self._on_euler)),
            ]
            self._heartbeat()  # the vehicle is there: the session may start
            limit = self._start_timers()
            try:
                await self._done.wait()
            finally:
                self._stop_timers(limit)
                del subs
                if self._bar is not None:
                    self._tick_bar()
                    self._bar.close()
        doc = self.summary()
        doc["transport"] = "mavsdk"
        doc["link"]["mavsdk_calls"] = self.calls
        doc["link"]["rejected"] = dict(self.call_errors)
        return doc
