"""A PX4 v1.14-like quadrotor built by other hands: MAVSDK's autopilot-side server plugins.

Run it as its own process::

    python -m tests.foreign_vehicle --bind-port 14580 --remote-port 14540 --report r.json

Like PX4 SITL's offboard link it binds ``--bind-port``, sends first (heartbeats) to
127.0.0.1:``--remote-port`` and adopts the source address of the first datagram it receives
as its partner. It shares no code with this project (no quadmrac_offboard, no sim_bridge):
the MAVLink side is MAVSDK's C++ core (``mavsdk`` 4.1, ``ComponentType.AUTOPILOT``), the
physics is a rigid body of its own written here with numpy.

What MAVSDK's server side does and where this vehicle works around it (all verified against
mavsdk 4.1.0 on loopback, see FINDINGS_foreign.md):

- The server component's own HEARTBEAT says ``type 0, autopilot 0`` (GENERIC) with
  ``system_status 0``: the C API can set the MAV_TYPE but not the autopilot. The vehicle
  sends its own HEARTBEAT through ``mavlink_direct_server`` and its UDP transport (a
  ``raw://`` connection) drops MAVSDK's.
- AUTOPILOT_VERSION from the server component carries ``flight_sw_version 0`` (no API sets
  it). The vehicle answers REQUEST_MESSAGE(148) / REQUEST_AUTOPILOT_CAPABILITIES (520) with
  its own (v1.14.3, or ArduCopter 4.5.7) and the transport drops MAVSDK's.
- ``action_server`` is not used: its DO_SET_MODE handler rejects HOLD, POSCTL and ALTCTL
  whatever ``set_allowable_flight_modes`` says, gates OFFBOARD on a static flag (not on the
  age of the last setpoint) and ACKs SET_MODE with ``command = 11`` (PX4 answers 176). Arming,
  disarming and mode changes are owned here through ``mavlink_direct_server.subscribe_command``
  and answered with COMMAND_ACKs sent through the same plugin.
- ``telemetry_server`` ACKs SET_MESSAGE_INTERVAL with ACCEPTED and changes nothing (its
  scheduler is commented out in the C++ source): the rates stay what the application
  publishes. This vehicle honours the request itself (up to ``--max-rate-hz``) unless
  ``--ignore-intervals`` is given, which reproduces telemetry_server's own behaviour.
- ``telemetry_server.publish_position_velocity_ned`` and ``publish_position`` stamp
  ``time_boot_ms`` from the plugin's own start, so ``--boot-time-s`` could not apply to them:
  LOCAL_POSITION_NED and GLOBAL_POSITION_INT go through mavlink_direct_server instead.
  ATTITUDE goes through ``telemetry_server.publish_attitude`` (its ``time_boot_ms`` is the
  given ``timestamp_us / 1000.f``: a float32, exact only below 2**24 ms = 4.66 h).
- A message addressed to a system MAVSDK has not heard on the connection is dropped
  ("Sending message failed"): COMMAND_ACKs reach only senders MAVSDK has seen.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import math
import queue
import signal
import socket
import struct
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.cmavsdk_loader import _cmavsdk_lib
from mavsdk.plugins.mavlink_direct_server import MavlinkDirectServer, MavlinkMessage
from mavsdk.plugins.param_server import ParamServer
from mavsdk.plugins.telemetry_server import (
    AngularVelocityBody,
    EulerAngle,
    LandedState,
    Position,
    StatusText,
    StatusTextType,
    TelemetryServer,
    VtolState,
)

G_MPS2 = 9.80665
SYSID, COMPID = 1, 1
MAV_TYPE_QUADROTOR = 2
AUTOPILOT_PX4, AUTOPILOT_ARDUPILOT = 12, 3
RESULT_ACCEPTED, RESULT_TEMP_REJECTED, RESULT_DENIED = 0, 1, 2
RESULT_UNSUPPORTED, RESULT_FAILED = 3, 4
RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
}
CMD_NAMES = {
    400: "COMPONENT_ARM_DISARM",
    176: "DO_SET_MODE",
    511: "SET_MESSAGE_INTERVAL",
    512: "REQUEST_MESSAGE",
    520: "REQUEST_AUTOPILOT_CAPABILITIES",
    21: "NAV_LAND",
    20: "NAV_RETURN_TO_LAUNCH",
    22: "NAV_TAKEOFF",
    11: "SET_MODE (message)",
}
# Commands MAVSDK's server side answers itself in this configuration (the vehicle only
# watches them): telemetry_server 511, the server component 512 and 520.
MAVSDK_ANSWERS = frozenset({511, 512, 520})
OWNED_COMMANDS = (400, 176, 20, 21, 22)
HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich)
PX4_VERSION = (1, 14, 3, 255)  # major, minor, patch, FIRMWARE_VERSION_TYPE_OFFICIAL
ARDUCOPTER_VERSION = (4, 5, 7, 255)

# ---------------------------------------------------------------- modes
# PX4: name -> (main, sub); custom_mode = main << 16 | sub << 24.
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "MISSION": (4, 4),
    "HOLD": (4, 3),
    "RTL": (4, 5),
    "LAND": (4, 6),
    "TAKEOFF": (4, 2),
    "ACRO": (5, 0),
    "OFFBOARD": (6, 0),
    "STAB": (7, 0),
    "TERMINATION": (10, 0),
}
PX4_AUTO_SUBS = {2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND"}
PX4_MAINS = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STAB"}
PX4_PREVENT_ARMING = frozenset({"RTL", "LAND", "TERMINATION"})
PX4_NEEDS_MANUAL = frozenset({"MANUAL", "ALTCTL", "POSCTL", "ACRO", "STAB"})
# ArduCopter mode numbers (custom_mode is the number itself).
APM_MODES = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    16: "POSHOLD",
    17: "BRAKE",
    20: "GUIDED_NOGPS",
}
APM_ARMABLE = frozenset(
    {"STABILIZE", "ACRO", "ALT_HOLD", "GUIDED", "LOITER", "POSHOLD", "BRAKE", "GUIDED_NOGPS"}
)
# What the body does in a mode (outside an offboard/guided setpoint stream).
BEHAVIOUR = {
    "HOLD": "hold",
    "POSCTL": "hold",
    "ALTCTL": "hold",
    "MANUAL": "hold",
    "STAB": "hold",
    "ACRO": "hold",
    "MISSION": "hold",
    "TAKEOFF": "takeoff",
    "LAND": "land",
    "RTL": "rtl",
    "OFFBOARD": "offboard",
    "TERMINATION": "off",
    "STABILIZE": "off",
    "ALT_HOLD": "hold",
    "AUTO": "hold",
    "GUIDED": "offboard",
    "LOITER": "hold",
    "CIRCLE": "hold",
    "POSHOLD": "hold",
    "BRAKE": "hold",
    "GUIDED_NOGPS": "offboard",
}


# ---------------------------------------------------------------- small maths
def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Body FRD -> NED rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_to_euler(q: np.ndarray) -> tuple[float, float, float]:
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def euler_to_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def attitude_rates(q: np.ndarray, q_sp: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """Body-rate set-point of a P attitude controller (PX4's MC_*_P) from the quaternion
    error q⁻¹ ⊗ q_sp."""
    qc = np.array([q[0], -q[1], -q[2], -q[3]])
    e = quat_mul(qc, q_sp)
    sign = 1.0 if e[0] >= 0 else -1.0
    return 2.0 * sign * e[1:] * gains


def num(f: dict[str, Any], key: str, default: float = 0.0) -> float:
    """A numeric JSON field of a message (libmav writes NaN as null)."""
    v = f.get(key, default)
    return math.nan if v is None else float(v)


def json_safe(x: Any) -> Any:
    """NaN and infinities as null: the report is strict JSON."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    return x


def clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


# ---------------------------------------------------------------- the plant
@dataclass
class PlantParams:
    mass_kg: float = 1.5
    hover_thrust: float = 0.5  # normalised thrust that holds the weight when level
    rate_tau_s: tuple[float, float, float] = (0.03, 0.03, 0.06)  # first-order rate loop
    thrust_tau_s: float = 0.02  # motor lag
    rate_max_rad_s: tuple[float, float, float] = (
        math.radians(220),
        math.radians(220),
        math.radians(200),
    )
    drag_per_s: float = 0.1  # linear translational drag

    @property
    def thrust_max_n(self) -> float:
        return self.mass_kg * G_MPS2 / self.hover_thrust


@dataclass
class Plant:
    """Rigid body driven by a body-rate set-point through a first-order rate loop and a
    normalised thrust through a first-order motor lag. NED, z down; the ground is z = 0."""

    prm: PlantParams = field(default_factory=PlantParams)
    p: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    q: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    w: np.ndarray = field(default_factory=lambda: np.zeros(3))
    thrust: float = 0.0
    contact: bool = True

    def step(self, dt: float, thrust_cmd: float, rate_sp: np.ndarray) -> float | None:
        """Advance dt; returns the downward speed (m/s) if the body touched down now."""
        prm = self.prm
        rmax = prm.rate_max_rad_s
        sp = np.array([clamp(float(rate_sp[i]), -rmax[i], rmax[i]) for i in range(3)])
        tau = np.array(prm.rate_tau_s)
        self.w = self.w + (sp - self.w) * (dt / tau)
        self.thrust += (clamp(thrust_cmd, 0.0, 1.0) - self.thrust) * (dt / prm.thrust_tau_s)
        if self.contact:
            self.w[0] = self.w[1] = 0.0  # the ground keeps it from tipping
        dq = 0.5 * quat_mul(self.q, np.array([0.0, *self.w]))
        self.q = self.q + dq * dt
        self.q /= np.linalg.norm(self.q)
        f_body = np.array([0.0, 0.0, -self.thrust * prm.thrust_max_n])
        acc = quat_to_rot(self.q) @ f_body / prm.mass_kg + np.array([0.0, 0.0, G_MPS2])
        acc -= prm.drag_per_s * self.v
        if self.contact and acc[2] >= 0.0:
            self.v[:] = 0.0  # pressed onto the ground
            return None
        self.v = self.v + acc * dt
        self.p = self.p + self.v * dt
        touchdown: float | None = None
        if self.p[2] >= 0.0:
            if not self.contact:
                touchdown = float(self.v[2])
            self.p[2] = 0.0
            self.v[:] = 0.0
            self.contact = True
            self.q = euler_to_quat(0.0, 0.0, quat_to_euler(self.q)[2])  # lands level
        else:
            self.contact = False
        return touchdown

    @property
    def altitude_m(self) -> float:
        return 0.0 - float(self.p[2]) + 0.0


# ---------------------------------------------------------------- options and report
@dataclass
class Options:
    bind_port: int
    remote_port: int
    report: Path | None
    duration_s: float | None = None
    ignore_intervals: bool = False
    attitude_hz: float = 100.0
    refuse_posctl: bool = False
    boot_time_s: float = 0.0
    autopilot: str = "px4"
    max_rate_hz: float = 250.0
    physics_hz: float = 1000.0
    attitude_via: str = "telemetry_server"
    quiet: bool = False


@dataclass
class Setpoint:
    kind: str  # "rates", "attitude", "position" (local/global NED targets)
    t: float
    thrust: float
    rates: np.ndarray | None = None
    q: np.ndarray | None = None
    pos: np.ndarray | None = None  # NED, NaN = not controlled
    vel: np.ndarray | None = None
    yaw: float = math.nan


class Report:
    """What the vehicle saw, written as JSON at exit."""

    def __init__(self, opts: Options) -> None:
        self.opts = opts
        self.modes: list[dict[str, Any]] = []
        self.arming: list[dict[str, Any]] = []
        self.commands: list[dict[str, Any]] = []
        self.intervals: list[dict[str, Any]] = []
        self.setpoints: Counter[str] = Counter()
        self.setpoint_times: list[float] = []
        self.received: Counter[str] = Counter()
        self.sent: Counter[str] = Counter()
        self.sent_first: dict[str, float] = {}
        self.sent_last: dict[str, float] = {}
        self.mavsdk_dropped: Counter[str] = Counter()
        self.touchdowns: list[dict[str, Any]] = []
        self.takeoffs: list[float] = []
        self.failsafes: list[dict[str, Any]] = []
        self.low_thrust: list[dict[str, Any]] = []
        self.unexpected: list[str] = []
        self._unexpected_seen: Counter[str] = Counter()
        self.statustexts: list[dict[str, Any]] = []
        self.trace: list[list[float]] = []
        self.alt_min_armed = math.inf
        self.alt_max = 0.0
        self.alt_min_armed_airborne = math.inf
        self.peers: list[str] = []
        self.peer_systems: set[tuple[int, int]] = set()

    def odd(self, key: str, text: str, t: float) -> None:
        """Something a PX4 would not expect (listed once per key, then counted)."""
        self._unexpected_seen[key] += 1
        if self._unexpected_seen[key] == 1:
            self.unexpected.append(f"t={t:.3f} s: {text}")

    def low_thrust_sample(self, t: float, thrust: float, alt: float, applied: bool) -> None:
        last = self.low_thrust[-1] if self.low_thrust else None
        if last is not None and t - last["t_end_s"] < 0.2 and last["applied"] == applied:
            last["t_end_s"] = round(t, 3)
            last["count"] += 1
            last["min_thrust"] = min(last["min_thrust"], round(thrust, 4))
            last["max_altitude_m"] = max(last["max_altitude_m"], round(alt, 3))
        else:
            self.low_thrust.append(
                {
                    "t_start_s": round(t, 3),
                    "t_end_s": round(t, 3),
                    "count": 1,
                    "min_thrust": round(thrust, 4),
                    "max_altitude_m": round(alt, 3),
                    "applied": applied,
                }
            )


# ---------------------------------------------------------------- transport
def _mav_frames(buf: bytes) -> list[tuple[int, int, int, bytes, bytes]]:
    """Split a datagram into (msgid, sysid, compid, payload, raw frame) for MAVLink 1/2."""
    out = []
    i = 0
    while i < len(buf):
        if buf[i] == 0xFD and i + 10 <= len(buf):
            n, incompat = buf[i + 1], buf[i + 2]
            end = i + 10 + n + 2 + (13 if incompat & 1 else 0)
            msgid = buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16
            out.append((msgid, buf[i + 5], buf[i + 6], buf[i + 10 : i + 10 + n], buf[i:end]))
            i = end
        elif buf[i] == 0xFE and i + 6 <= len(buf):
            n = buf[i + 1]
            end = i + 6 + n + 2
            out.append((buf[i + 5], buf[i + 3], buf[i + 4], buf[i + 6 : i + 6 + n], buf[i:end]))
            i = end
        else:
            i += 1
    return out


MSG_NAMES = {
    0: "HEARTBEAT",
    1: "SYS_STATUS",
    4: "PING",
    22: "PARAM_VALUE",
    30: "ATTITUDE",
    31: "ATTITUDE_QUATERNION",
    32: "LOCAL_POSITION_NED",
    33: "GLOBAL_POSITION_INT",
    77: "COMMAND_ACK",
    111: "TIMESYNC",
    148: "AUTOPILOT_VERSION",
    242: "HOME_POSITION",
    245: "EXTENDED_SYS_STATE",
    253: "STATUSTEXT",
    300: "PROTOCOL_VERSION",
}


class RawUdpTransport:
    """PX4's UDP link semantics around MAVSDK's ``raw://`` connection: bind the local port,
    send to the remote one, adopt the first sender as the partner. Outgoing frames are
    inspected (counted, COMMAND_ACKs logged) and MAVSDK's own HEARTBEAT and AUTOPILOT_VERSION
    (which misidentify the vehicle, see the module docstring) are dropped."""

    def __init__(
        self, mavsdk: Mavsdk, opts: Options, report: Report, clock: Any, autopilot_id: int
    ) -> None:
        self.mavsdk = mavsdk
        self.report = report
        self.clock = clock
        self.autopilot_id = autopilot_id
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", opts.bind_port))
        self.sock.settimeout(0.2)
        self.partner: tuple[str, int] = ("127.0.0.1", opts.remote_port)
        self.adopted = False
        self.acks: list[tuple[float, int, int, int, int]] = []
        self.lock = threading.Lock()
        self.running = True
        self.rx_bytes = 0
        self.thread = threading.Thread(target=self._rx_loop, name="udp-rx", daemon=True)

    def start(self) -> None:
        self.mavsdk.subscribe_raw_bytes_to_be_sent(self._on_outgoing)
        self.thread.start()

    def _rx_loop(self) -> None:
        while self.running:
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            self.rx_bytes += len(data)
            if not self.adopted:
                self.partner, self.adopted = (addr[0], addr[1]), True
                self.report.peers.append(f"{addr[0]}:{addr[1]}")
            elif (addr[0], addr[1]) != self.partner:
                key = f"{addr[0]}:{addr[1]}"
                if key not in self.report.peers:
                    self.report.peers.append(key)
                self.report.odd(
                    "second_peer",
                    f"datagram from a second address {key} (PX4 keeps its first partner)",
                    self.clock(),
                )
            self.mavsdk.pass_received_raw_bytes(data)

    def _on_outgoing(self, data: bytes) -> None:
        keep: list[bytes] = []
        now = self.clock()
        for msgid, _sysid, compid, payload, raw in _mav_frames(data):
            name = MSG_NAMES.get(msgid, str(msgid))
            if msgid == 0 and compid == COMPID:
                autopilot = payload[5] if len(payload) > 5 else 0
                if autopilot != self.autopilot_id:
                    self.report.mavsdk_dropped[
                        f"HEARTBEAT (MAVSDK's own, autopilot {autopilot})"
                    ] += 1
                    continue
            if msgid == 148:
                pl = payload + bytes(max(0, 20 - len(payload)))
                (fsw,) = struct.unpack_from("<I", pl, 16)
                if fsw == 0:
                    self.report.mavsdk_dropped[
                        "AUTOPILOT_VERSION (MAVSDK's own, flight_sw_version 0)"
                    ] += 1
                    continue
            if msgid == 77:
                pl = payload + bytes(max(0, 10 - len(payload)))
                cmd, result = struct.unpack_from("<HB", pl, 0)
                with self.lock:
                    self.acks.append((now, cmd, result, pl[8], pl[9]))
            rep = self.report
            rep.sent[name] += 1
            rep.sent_first.setdefault(name, now)
            rep.sent_last[name] = now
            keep.append(raw)
        if keep:
            with contextlib.suppress(OSError):
                self.sock.sendto(b"".join(keep), self.partner)

    def take_acks(self) -> list[tuple[float, int, int, int, int]]:
        with self.lock:
            a, self.acks = self.acks, []
        return a

    def close(self) -> None:
        self.running = False
        self.sock.close()


# ---------------------------------------------------------------- the vehicle
class ForeignVehicle:
    def __init__(self, opts: Options) -> None:
        self.opts = opts
        self.px4 = opts.autopilot == "px4"
        self.report = Report(opts)
        self.t_wall0 = time.monotonic()
        self.plant = Plant()
        self.inbox: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.armed = False
        self.mode = "HOLD" if self.px4 else "STABILIZE"
        self.mode_after_disarm = self.mode
        self.failsafe = False
        self.setpoint: Setpoint | None = None
        self.last_offboard_signal = -math.inf  # vehicle time of the last valid setpoint
        self.hold_p = np.zeros(3)
        self.hold_yaw = 0.0
        self.landed = True
        self.landed_since = 0.0
        self.ground_since = 0.0
        self.taken_off_since_arming = False
        self.armed_at = 0.0
        self.thrust_cmd = 0.0
        self.rate_sp = np.zeros(3)
        self.takeoff_alt_m = 2.5
        self.params_f = {
            "COM_OF_LOSS_T": 1.0,
            "COM_DISARM_LAND": 2.0,
            "COM_DISARM_PRFLT": 10.0,
            "MPC_THR_HOVER": 0.5,
            "MPC_LAND_SPEED": 0.7,
            "MPC_THR_MIN": 0.12,
            "MIS_TAKEOFF_ALT": 2.5,
            "LNDMC_TRIG_TIME": 1.0,
            "MC_ROLL_P": 6.5,
            "MC_PITCH_P": 6.5,
            "MC_YAW_P": 2.8,
        }
        self.params_i = {
            "COM_OBL_RC_ACT": 0,
            "MAV_SYS_ID": SYSID,
            "MAV_TYPE": 2,
            "SYS_AUTOSTART": 4001,
        }
        self.streams: dict[str, float] = {}  # name -> interval (s); 0 = off
        self.stream_next: dict[str, float] = {}
        self._default_streams()
        self.stop = threading.Event()
        self.finished = False
        self._build_mavsdk()

    # ------------------------------------------------------------ clocks
    def elapsed(self) -> float:
        return time.monotonic() - self.t_wall0

    def boot_ms(self, t: float) -> int:
        return int((self.opts.boot_time_s + t) * 1000.0)

    # ------------------------------------------------------------ MAVSDK wiring
    def _build_mavsdk(self) -> None:
        cfg = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
        # Not wrapped in Python; the C API has it (the autopilot field has no setter).
        _cmavsdk_lib.mavsdk_configuration_set_mav_type.argtypes = [ctypes.c_void_p, ctypes.c_uint8]
        _cmavsdk_lib.mavsdk_configuration_set_mav_type(cfg._handle, MAV_TYPE_QUADROTOR)
        self.mavsdk = Mavsdk(cfg)
        self.mavsdk.add_any_connection("raw://")
        ap = AUTOPILOT_PX4 if self.px4 else AUTOPILOT_ARDUPILOT
        self.transport = RawUdpTransport(self.mavsdk, self.opts, self.report, self.elapsed, ap)
        self.component = self.mavsdk.server_component()
        self.telemetry = TelemetryServer(self.component)
        self.direct = MavlinkDirectServer(self.component)
        self.params = ParamServer(self.component)
        if self.px4:
            for k, v in self.params_f.items():
                self.params.provide_param_float(k, v)
            for k, iv in self.params_i.items():
                self.params.provide_param_int(k, iv)
            self.params.subscribe_changed_param_float(
                lambda p, _u: self.inbox.put(("param", (p.name, float(p.value))))
            )
            self.params.subscribe_changed_param_int(
                lambda p, _u: self.inbox.put(("param", (p.name, int(p.value))))
            )
        self.direct.subscribe_message("", self._on_message)
        for cmd in OWNED_COMMANDS:
            self.direct.subscribe_command(cmd, self._on_command)

    def _on_message(self, msg: MavlinkMessage, _ud: Any) -> None:
        self.inbox.put(
            (
                "msg",
                (msg.message_name, msg.system_id, msg.component_id, json.loads(msg.fields_json)),
            )
        )

    def _on_command(self, msg: MavlinkMessage, _ud: Any) -> None:
        self.inbox.put(
            (
                "cmd",
                (msg.message_name, msg.system_id, msg.component_id, json.loads(msg.fields_json)),
            )
        )

    def send(self, name: str, fields: dict[str, Any], target: tuple[int, int] = (0, 0)) -> None:
        try:
            self.direct.send_message(
                MavlinkMessage(name, 0, 0, target[0], target[1], json.dumps(fields))
            )
        except Exception as e:  # a refused send is a finding, not a crash
            self.report.odd(
                f"send_{name}", f"mavlink_direct_server refused {name}: {e}", self.elapsed()
            )

    def statustext(self, severity: int, text: str) -> None:
        self.report.statustexts.append({"t_s": round(self.elapsed(), 3), "text": text})
        self.telemetry.publish_status_text(StatusText(StatusTextType(severity), text[:50]))

    # ------------------------------------------------------------ streams
    def _default_streams(self) -> None:
        """PX4's ONBOARD link defaults (GLOBAL_POSITION_INT, SYS_STATUS and
        EXTENDED_SYS_STATE lower, to spare the shared CPU)."""
        hz = {
            "ATTITUDE": self.opts.attitude_hz,
            "ATTITUDE_QUATERNION": 50.0,
            "LOCAL_POSITION_NED": 30.0,
            "GLOBAL_POSITION_INT": 10.0,
            "SYS_STATUS": 1.0,
            "EXTENDED_SYS_STATE": 2.0,
            "HOME_POSITION": 0.5,
        }
        for k, v in hz.items():
            self.streams[k] = 1.0 / v if v > 0 else 0.0
            self.stream_next[k] = 0.0

    STREAM_IDS: ClassVar[dict[int, str]] = {
        30: "ATTITUDE",
        31: "ATTITUDE_QUATERNION",
        32: "LOCAL_POSITION_NED",
        33: "GLOBAL_POSITION_INT",
        1: "SYS_STATUS",
        245: "EXTENDED_SYS_STATE",
        242: "HOME_POSITION",
    }

    def _set_interval(self, t: float, msgid: int, interval_us: float) -> None:
        name = self.STREAM_IDS.get(msgid)
        applied = name is not None and not self.opts.ignore_intervals
        entry: dict[str, Any] = {
            "t_s": round(t, 3),
            "msgid": msgid,
            "interval_us": interval_us,
            "applied": applied,
        }
        if applied and name is not None:
            if interval_us < 0:
                self.streams[name] = 0.0
            elif interval_us == 0:
                self._default_streams()  # (every stream back to its default: close enough)
            else:
                self.streams[name] = max(interval_us * 1e-6, 1.0 / self.opts.max_rate_hz)
            entry["effective_hz"] = (
                round(1.0 / self.streams[name], 2) if self.streams[name] > 0 else 0.0
            )
        self.report.intervals.append(entry)

    # ------------------------------------------------------------ identity
    def custom_mode(self) -> int:
        if self.px4:
            main, sub = PX4_MODES[self.mode]
            return main << 16 | sub << 24
        return next(k for k, v in APM_MODES.items() if v == self.mode)

    def base_mode(self) -> int:
        b = 1
        if self.px4:
            if self.mode in ("HOLD", "RTL", "LAND", "TAKEOFF", "MISSION"):
                b |= 4 | 8 | 16
            elif self.mode in ("POSCTL", "ALTCTL"):
                b |= 64 | 16 | 8
            elif self.mode in ("MANUAL", "STAB", "ACRO"):
                b |= 64 | 16
            elif self.mode == "OFFBOARD":
                b |= 16
        else:
            b |= 16 if self.mode != "ACRO" else 0
            if self.mode in ("GUIDED", "AUTO", "RTL", "LAND", "LOITER"):
                b |= 8
        return b | (128 if self.armed else 0)

    def heartbeat(self) -> None:
        status = 4 if self.armed else 3
        if self.armed and self.failsafe:
            status = 5
        self.send(
            "HEARTBEAT",
            {
                "type": MAV_TYPE_QUADROTOR,
                "autopilot": AUTOPILOT_PX4 if self.px4 else AUTOPILOT_ARDUPILOT,
                "base_mode": self.base_mode(),
                "custom_mode": self.custom_mode(),
                "system_status": status,
                "mavlink_version": 3,
            },
        )

    def autopilot_version(self, target: tuple[int, int]) -> None:
        v = PX4_VERSION if self.px4 else ARDUCOPTER_VERSION
        fsw = v[0] << 24 | v[1] << 16 | v[2] << 8 | v[3]
        # MAVLINK2 | MISSION_INT | COMMAND_INT | PARAM_FLOAT | SET_ATTITUDE_TARGET |
        # SET_POSITION_TARGET_LOCAL_NED | SET_POSITION_TARGET_GLOBAL_INT | FTP
        caps = 8192 | 4 | 8 | 2 | 128 | 256 | 512 | 32
        self.send(
            "AUTOPILOT_VERSION",
            {
                "capabilities": caps,
                "flight_sw_version": fsw,
                "middleware_sw_version": fsw,
                "os_sw_version": 0,
                "board_version": 0,
                "flight_custom_version": [0x66, 0x6F, 0x72, 0x65, 0x69, 0x67, 0x6E, 0x31],
                "middleware_custom_version": [0] * 8,
                "os_custom_version": [0] * 8,
                "vendor_id": 0,
                "product_id": 0,
                "uid": 0xF0E1D2C3B4A5,
                "uid2": [0] * 18,
            },
            target,
        )

    # ------------------------------------------------------------ modes and arming
    def set_mode(self, t: float, mode: str, reason: str) -> None:
        if mode == self.mode:
            return
        self.mode = mode
        self.report.modes.append(
            {
                "t_s": round(t, 3),
                "mode": mode,
                "reason": reason,
                "armed": self.armed,
                "altitude_m": round(self.plant.altitude_m, 3),
            }
        )
        self.hold_p = self.plant.p.copy()
        self.hold_yaw = quat_to_euler(self.plant.q)[2]
        if self.px4 and mode not in PX4_PREVENT_ARMING and mode != "TAKEOFF":
            self.mode_after_disarm = mode
        if mode == "TAKEOFF":
            self.takeoff_alt_m = self.params_f["MIS_TAKEOFF_ALT"]
        self.heartbeat()  # PX4 publishes on change

    def set_armed(self, t: float, armed: bool, reason: str) -> None:
        if armed == self.armed:
            return
        self.armed = armed
        self.report.arming.append(
            {
                "t_s": round(t, 3),
                "armed": armed,
                "reason": reason,
                "mode": self.mode,
                "altitude_m": round(self.plant.altitude_m, 3),
            }
        )
        if armed:
            self.armed_at = t
            self.taken_off_since_arming = False
            self.hold_p = self.plant.p.copy()
        else:
            self.failsafe = False
            if self.plant.altitude_m > 0.05:
                self.report.odd(
                    f"disarm_air_{len(self.report.arming)}",
                    f"disarmed at {self.plant.altitude_m:.2f} m ({reason})",
                    t,
                )
            if self.px4 and self.mode != self.mode_after_disarm:
                self.set_mode(t, self.mode_after_disarm, "disarm (back to the mode before)")
        self.heartbeat()

    def offboard_signal(self, t: float) -> bool:
        return t - self.last_offboard_signal < self.params_f["COM_OF_LOSS_T"]

    def px4_can_run(self, mode: str, t: float) -> tuple[bool, str]:
        if mode == "OFFBOARD" and not self.offboard_signal(t):
            return False, "No offboard signal"
        if mode in PX4_NEEDS_MANUAL and self.opts.refuse_posctl:
            return False, "manual control (RC) required"
        if mode == "MISSION":
            return False, "no valid mission"
        return True, ""

    def px4_mode_request(self, t: float, base: int, main: int, sub: int) -> tuple[int, str]:
        if base & 1:
            if main == 4:
                sub_name = PX4_AUTO_SUBS.get(sub if sub else 4)
                if sub_name is None:
                    self.statustext(2, "Unsupported auto mode")
                    return RESULT_TEMP_REJECTED, "unsupported auto mode"
                target = "HOLD" if sub_name == "LOITER" else sub_name
            elif main in PX4_MAINS:
                target = PX4_MAINS[main]
            else:
                return RESULT_ACCEPTED, f"unknown main mode {main}: accepted, no change"
        elif base & 4:
            target = "MISSION"
        elif base & 64:
            target = "POSCTL" if base & 8 else "STAB" if base & 16 else "MANUAL"
        else:
            return RESULT_ACCEPTED, "no mode in the request: accepted, no change"
        if self.mode == "TERMINATION":
            return RESULT_TEMP_REJECTED, "in TERMINATION"
        if self.armed:
            ok, why = self.px4_can_run(target, t)
            if not ok:
                self.statustext(2, f"Switching to {target} is currently not available")
                return RESULT_TEMP_REJECTED, f"{target} refused: {why}"
        self.set_mode(t, target, "command")
        return RESULT_ACCEPTED, target

    def apm_mode_request(self, t: float, base: int, number: int) -> tuple[int, str]:
        name = APM_MODES.get(number)
        if not base & 1 or name is None:
            return RESULT_FAILED, f"unknown ArduCopter mode {number}"
        if self.armed and name == "AUTO":
            self.statustext(3, "Mode change to AUTO failed: no mission")
            return RESULT_FAILED, "AUTO refused: no mission"
        self.set_mode(t, name, "command")
        return RESULT_ACCEPTED, name

    def arm_request(self, t: float, arm: bool, force: bool) -> tuple[int, str]:
        refused = RESULT_TEMP_REJECTED if self.px4 else RESULT_FAILED
        if not arm:
            if not self.armed:
                return RESULT_ACCEPTED, "already disarmed"
            if self.landed or self.plant.contact or force:
                self.set_armed(t, False, "command")
                return RESULT_ACCEPTED, "disarmed"
            self.statustext(2, "Disarming denied: not landed")
            return refused, "not landed"
        if self.armed:
            return RESULT_ACCEPTED, "already armed"
        if self.px4:
            if self.mode in PX4_PREVENT_ARMING:
                self.statustext(2, "Arming denied: Mode not suitable for arming")
                return refused, f"{self.mode} prevents arming"
            ok, why = self.px4_can_run(self.mode, t)
            if not ok:
                self.statustext(2, f"Arming denied: {why}")
                return refused, why
        elif self.mode not in APM_ARMABLE:
            self.statustext(3, "Arm: Mode not armable")
            return refused, f"{self.mode} not armable"
        self.set_armed(t, True, "command")
        return RESULT_ACCEPTED, "armed"

    # ------------------------------------------------------------ inputs
    def handle_inbox(self, t: float) -> None:
        while True:
            try:
                kind, item = self.inbox.get_nowait()
            except queue.Empty:
                return
            if kind == "param":
                name, value = item
                (self.params_f if isinstance(value, float) else self.params_i)[name] = value
                self.report.commands.append({"t_s": round(t, 3), "param_set": name, "value": value})
            else:
                try:
                    (self._command if kind == "cmd" else self._message)(t, *item)
                except Exception as e:  # a harness bug must not end the flight
                    self.report.odd(
                        f"harness_{type(e).__name__}", f"harness error on {item[0]}: {e!r}", t
                    )

    def _ack(
        self,
        t: float,
        cmd: int,
        result: int,
        src: tuple[int, int],
        params: list[float],
        note: str,
        via: str = "COMMAND_LONG",
    ) -> None:
        self.send(
            "COMMAND_ACK",
            {
                "command": cmd,
                "result": result,
                "progress": 0,
                "result_param2": 0,
                "target_system": src[0],
                "target_component": src[1],
            },
            src,
        )
        self.report.commands.append(
            {
                "t_s": round(t, 3),
                "command": cmd,
                "name": CMD_NAMES.get(cmd, str(cmd)),
                "via": via,
                "params": [round(p, 4) for p in params],
                "from": f"{src[0]}/{src[1]}",
                "result": RESULT_NAMES.get(result, str(result)),
                "note": note,
                "answered_by": "foreign_vehicle",
            }
        )

    def _command(self, t: float, name: str, sysid: int, compid: int, f: dict[str, Any]) -> None:
        cmd = int(f["command"])
        params = [num(f, f"param{i}", 0.0) for i in range(1, 5)]
        if name == "COMMAND_LONG":
            params += [num(f, f"param{i}", 0.0) for i in range(5, 8)]
        else:
            params += [num(f, "x", 0), num(f, "y", 0), num(f, "z", 0.0)]
        src = (sysid, compid)
        if int(f.get("target_system", 0)) not in (0, SYSID):
            self.report.odd(
                "cmd_other_sys",
                f"command {cmd} for system {f.get('target_system')} ignored (no ACK)",
                t,
            )
            return
        if cmd == 400:
            if params[0] not in (0.0, 1.0):
                self.statustext(3, "Unsupported ARM_DISARM param")
                self.report.commands.append(
                    {
                        "t_s": round(t, 3),
                        "command": cmd,
                        "name": CMD_NAMES[400],
                        "params": params,
                        "result": "no ACK",
                        "note": "param1 not 0/1",
                    }
                )
                return
            result, note = self.arm_request(t, params[0] == 1.0, params[1] == 21196.0)
        elif cmd == 176:
            if self.px4:
                result, note = self.px4_mode_request(
                    t, int(params[0]), int(params[1]), int(params[2])
                )
            else:
                result, note = self.apm_mode_request(t, int(params[0]), int(params[1]))
        elif cmd in (20, 21, 22):
            target = {20: "RTL", 21: "LAND", 22: "TAKEOFF"}[cmd]
            if not self.px4:
                target = {"RTL": "RTL", "LAND": "LAND", "TAKEOFF": "GUIDED"}[target]
            if cmd == 22 and math.isfinite(params[6]) and params[6] > HOME[2]:
                self.params_f["MIS_TAKEOFF_ALT"] = params[6] - HOME[2]
            self.set_mode(t, target, f"command {CMD_NAMES[cmd]}")
            result, note = RESULT_ACCEPTED, target
        else:
            result, note = RESULT_UNSUPPORTED, "not handled"
        if result != RESULT_ACCEPTED:
            self.report.odd(
                f"refused_{cmd}_{note}",
                f"{CMD_NAMES.get(cmd, cmd)} "
                f"{[round(p, 2) for p in params[:3]]} -> "
                f"{RESULT_NAMES.get(result)} ({note})",
                t,
            )
        self._ack(t, cmd, result, src, params, note, name)

    def _message(self, t: float, name: str, sysid: int, compid: int, f: dict[str, Any]) -> None:
        rep = self.report
        rep.received[name] += 1
        if (sysid, compid) not in rep.peer_systems and name == "HEARTBEAT":
            rep.peer_systems.add((sysid, compid))
        if name in ("COMMAND_LONG", "COMMAND_INT"):
            cmd = int(f["command"])
            if cmd in OWNED_COMMANDS:
                return  # arrives through subscribe_command as well
            p1, p2 = num(f, "param1", 0), num(f, "param2", 0)
            entry = {
                "t_s": round(t, 3),
                "command": cmd,
                "name": CMD_NAMES.get(cmd, str(cmd)),
                "via": name,
                "params": [round(p1, 4), round(p2, 4)],
                "from": f"{sysid}/{compid}",
            }
            if cmd in MAVSDK_ANSWERS:
                entry["answered_by"] = "MAVSDK"
                rep.commands.append(entry)
                if cmd == 511:
                    self._set_interval(t, int(p1), p2)
                elif (cmd == 512 and int(p1) == 148) or cmd == 520:
                    self.autopilot_version((sysid, compid))
                return
            tc = int(f.get("target_component", 0))
            if tc not in (0, COMPID):
                return
            rep.commands.append(entry)
            self._ack(t, cmd, RESULT_UNSUPPORTED, (sysid, compid), [p1, p2], "not handled", name)
            rep.commands.pop(-2)
            rep.odd(
                f"unsupported_{cmd}",
                f"command {cmd} ({CMD_NAMES.get(cmd, '?')}) answered UNSUPPORTED",
                t,
            )
        elif name == "SET_MODE":
            cm = int(f.get("custom_mode", 0))
            base = int(f.get("base_mode", 0))
            if self.px4:
                result, note = self.px4_mode_request(t, base, (cm >> 16) & 0xFF, (cm >> 24) & 0xFF)
                ack_cmd = 176  # PX4 converts SET_MODE into DO_SET_MODE
            else:
                result, note = self.apm_mode_request(t, base, cm)
                ack_cmd = 11
            self._ack(
                t, ack_cmd, result, (sysid, compid), [float(base), float(cm)], note, "SET_MODE"
            )
        elif name == "SET_ATTITUDE_TARGET":
            self._attitude_target(t, f)
        elif name in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            self._position_target(t, name, f)
        elif name == "SET_ACTUATOR_CONTROL_TARGET":
            rep.setpoints["SET_ACTUATOR_CONTROL_TARGET (ignored: removed in PX4 1.14)"] += 1
            rep.odd(
                "actuator",
                "SET_ACTUATOR_CONTROL_TARGET received: ignored (PX4 >= 1.14 "
                "has no such path; no offboard signal)",
                t,
            )

    def _targets_us(self, f: dict[str, Any]) -> bool:
        ts, tc = int(f.get("target_system", 0)), int(f.get("target_component", 0))
        ok = ts in (0, SYSID) and tc in (0, COMPID)
        if not ok:
            self.report.odd("sp_target", f"setpoint for {ts}/{tc} ignored", self.elapsed())
        return ok

    def _offboard_input(self, t: float, sp: Setpoint) -> None:
        rep = self.report
        rep.setpoint_times.append(t)
        self.last_offboard_signal = t
        in_control = BEHAVIOUR.get(self.mode) == "offboard" and self.armed
        self.setpoint = sp
        if sp.thrust < 0.1 and sp.kind != "position" and self.plant.altitude_m > 0.3:
            rep.low_thrust_sample(t, sp.thrust, self.plant.altitude_m, in_control)

    def _attitude_target(self, t: float, f: dict[str, Any]) -> None:
        rep = self.report
        if not self._targets_us(f):
            rep.setpoints["SET_ATTITUDE_TARGET (other target)"] += 1
            return
        mask = int(f.get("type_mask", 0))
        thrust = num(f, "thrust", 0.0)
        if mask & 32:
            tb = f.get("thrust_body") or [0.0, 0.0, 0.0]
            thrust = math.nan if tb[2] is None else -float(tb[2])
        if mask & 64:
            thrust = self.setpoint.thrust if self.setpoint is not None else 0.0
        if not math.isfinite(thrust):
            rep.odd("thrust_nan", "SET_ATTITUDE_TARGET with a non-finite thrust", t)
            thrust = 0.0
        if mask & 128:
            if mask & 3:
                rep.setpoints["SET_ATTITUDE_TARGET (rates ignored too: no setpoint)"] += 1
                return
            yaw_rate = 0.0 if mask & 4 else num(f, "body_yaw_rate", 0.0)
            rates = np.array(
                [num(f, "body_roll_rate", 0.0), num(f, "body_pitch_rate", 0.0), yaw_rate]
            )
            rates = np.nan_to_num(rates)  # NaN = not controlled: no rate
            rep.setpoints[f"SET_ATTITUDE_TARGET rates (mask {mask})"] += 1
            self._offboard_input(t, Setpoint("rates", t, thrust, rates=rates))
        else:
            q = np.array(
                [math.nan if v is None else float(v) for v in f.get("q") or [1.0, 0.0, 0.0, 0.0]]
            )
            n = float(np.linalg.norm(q))
            if not (math.isfinite(n) and n > 0.5):
                rep.odd("bad_q", "SET_ATTITUDE_TARGET with an invalid quaternion", t)
                return
            rep.setpoints[f"SET_ATTITUDE_TARGET attitude (mask {mask})"] += 1
            self._offboard_input(t, Setpoint("attitude", t, thrust, q=q / n))

    def _position_target(self, t: float, name: str, f: dict[str, Any]) -> None:
        rep = self.report
        if not self._targets_us(f):
            rep.setpoints[f"{name} (other target)"] += 1
            return
        mask = int(f.get("type_mask", 0))
        frame = int(f.get("coordinate_frame", 1))
        if name.endswith("GLOBAL_INT"):
            lat, lon = num(f, "lat_int", 0) * 1e-7, num(f, "lon_int", 0) * 1e-7
            x = (lat - HOME[0]) * 111_320.0
            y = (lon - HOME[1]) * 111_320.0 * math.cos(math.radians(HOME[0]))
            z = -(num(f, "alt", 0.0) - (HOME[2] if frame == 5 else 0.0))
        else:
            if frame not in (1, 8):
                self.statustext(3, f"coordinate frame {frame} unsupported")
                rep.setpoints[f"{name} (frame {frame} unsupported)"] += 1
                return
            x, y, z = (num(f, k, 0.0) for k in ("x", "y", "z"))
        pos = np.array([x, y, z])
        vel = np.array([num(f, k, 0.0) for k in ("vx", "vy", "vz")])
        for i in range(3):
            if mask & (1 << i):
                pos[i] = math.nan
            if mask & (8 << i):
                vel[i] = math.nan
        if np.all(np.isnan(pos)) and np.all(np.isnan(vel)) and (mask & 0x1C0) == 0x1C0:
            self.statustext(3, f"{name} invalid")
            rep.setpoints[f"{name} (invalid mask {mask})"] += 1
            return
        yaw = math.nan if mask & 1024 else num(f, "yaw", math.nan)
        rep.setpoints[f"{name} (mask {mask})"] += 1
        self._offboard_input(t, Setpoint("position", t, math.nan, pos=pos, vel=vel, yaw=yaw))

    # ------------------------------------------------------------ control
    def _track(
        self,
        p_sp: np.ndarray,
        v_ff: np.ndarray,
        yaw_sp: float,
        vz_limit: tuple[float, float] = (-3.0, 1.5),
    ) -> None:
        """Position/velocity cascade -> level-ish attitude and thrust (a few PX4 gains)."""
        pl = self.plant
        v_sp = v_ff.copy()
        for i in range(3):
            if math.isfinite(p_sp[i]):
                k = 1.0 if i == 2 else 0.95
                v_sp[i] = (v_sp[i] if math.isfinite(v_sp[i]) else 0.0) + k * (p_sp[i] - pl.p[i])
            elif not math.isfinite(v_sp[i]):
                v_sp[i] = 0.0
        v_sp[2] = clamp(float(v_sp[2]), *vz_limit)
        a = np.array([1.8, 1.8, 4.0]) * (v_sp - pl.v)
        roll, pitch, yaw = quat_to_euler(pl.q)
        ys = yaw if not math.isfinite(yaw_sp) else yaw_sp
        fwd = math.cos(yaw) * a[0] + math.sin(yaw) * a[1]
        right = -math.sin(yaw) * a[0] + math.cos(yaw) * a[1]
        tilt = math.radians(35)
        pitch_sp = clamp(-math.atan2(fwd, G_MPS2), -tilt, tilt)
        roll_sp = clamp(math.atan2(right, G_MPS2), -tilt, tilt)
        q_sp = euler_to_quat(roll_sp, pitch_sp, ys)
        self.rate_sp = attitude_rates(pl.q, q_sp, self._att_gains())
        hover = self.params_f["MPC_THR_HOVER"]
        c = max(0.5, math.cos(roll) * math.cos(pitch))
        self.thrust_cmd = clamp(
            hover * (1.0 - float(a[2]) / G_MPS2) / c, self.params_f["MPC_THR_MIN"], 1.0
        )

    def _att_gains(self) -> np.ndarray:
        pf = self.params_f
        return np.array([pf["MC_ROLL_P"], pf["MC_PITCH_P"], pf["MC_YAW_P"]])

    def _idle(self) -> None:
        self.thrust_cmd = 0.0
        self.rate_sp = np.zeros(3)

    def control(self, t: float) -> None:
        """Choose the rate set-point and thrust for this physics step."""
        if not self.armed:
            self._idle()
            return
        beh = BEHAVIOUR.get(self.mode, "hold")
        pl = self.plant
        if beh == "offboard":
            sp = self.setpoint
            fresh = sp is not None and t - sp.t < (
                self.params_f["COM_OF_LOSS_T"] if self.px4 else 3.0
            )
            if sp is None or not fresh:
                beh = "hold"  # (PX4 fails safe first; ArduPilot's GUIDED holds)
            elif sp.kind == "rates":
                assert sp.rates is not None
                self.rate_sp, self.thrust_cmd = sp.rates, sp.thrust
                return
            elif sp.kind == "attitude":
                assert sp.q is not None
                self.rate_sp = attitude_rates(pl.q, sp.q, self._att_gains())
                self.thrust_cmd = sp.thrust
                return
            else:
                assert sp.pos is not None and sp.vel is not None
                self._track(sp.pos, sp.vel, sp.yaw)
                return
        if beh == "off":
            self._idle()
        elif beh == "hold":
            if pl.contact and self.hold_p[2] > -0.05:
                self.thrust_cmd, self.rate_sp = self.params_f["MPC_THR_MIN"] * 0.5, np.zeros(3)
            else:
                self._track(self.hold_p, np.full(3, math.nan), self.hold_yaw)
        elif beh == "takeoff":
            target = self.hold_p.copy()
            target[2] = -self.takeoff_alt_m
            self._track(target, np.full(3, math.nan), self.hold_yaw, (-1.5, 1.5))
            if abs(pl.altitude_m - self.takeoff_alt_m) < 0.2:
                self.set_mode(t, "HOLD" if self.px4 else "GUIDED", "takeoff complete")
        elif beh in ("land", "rtl"):
            target = self.hold_p.copy()
            if beh == "rtl":
                target[:2] = 0.0
            target[2] = math.nan
            speed = self.params_f["MPC_LAND_SPEED"] if self.px4 else 0.5
            near = beh == "land" or float(np.hypot(*(pl.p[:2]))) < 1.0
            vz = np.array([math.nan, math.nan, speed if near else 0.0])
            if not near:
                target[2] = self.hold_p[2]
            if pl.contact:
                self.thrust_cmd, self.rate_sp = self.params_f["MPC_THR_MIN"], np.zeros(3)
            else:
                self._track(target, vz, self.hold_yaw)

    # ------------------------------------------------------------ supervision
    def supervise(self, t: float) -> None:
        """Offboard loss, land detector and auto-disarm (Commander's part)."""
        pl = self.plant
        pf = self.params_f
        if self.px4 and self.armed and self.mode == "OFFBOARD" and not self.offboard_signal(t):
            self._offboard_lost(t)
        low_thr = pf["MPC_THR_MIN"] + (pf["MPC_THR_HOVER"] - pf["MPC_THR_MIN"]) * 0.3
        ground_now = pl.contact and self.thrust_cmd <= low_thr
        if not ground_now:
            self.ground_since = t
        was = self.landed
        self.landed = (not self.armed) or (t - self.ground_since >= pf["LNDMC_TRIG_TIME"])
        if self.landed and not was:
            self.landed_since = t
        if self.armed and not self.landed and not pl.contact and pl.altitude_m > 0.1:
            if not self.taken_off_since_arming:
                self.report.takeoffs.append(round(t, 3))
            self.taken_off_since_arming = True
        if self.armed and self.landed:
            wait = pf["COM_DISARM_LAND"] if self.taken_off_since_arming else pf["COM_DISARM_PRFLT"]
            since = max(self.landed_since, self.armed_at)
            if not self.px4 and self.mode == "LAND":
                wait = 1.0
            if wait > 0 and t - since >= wait:
                why = (
                    "auto disarm: landed"
                    if self.taken_off_since_arming
                    else "auto disarm: no takeoff since arming (COM_DISARM_PRFLT)"
                )
                self.statustext(6, why)
                if not self.taken_off_since_arming:
                    self.report.odd("preflight_disarm", why, t)
                self.set_armed(t, False, why)

    def _offboard_lost(self, t: float) -> None:
        act = int(self.params_i["COM_OBL_RC_ACT"])
        no_rc = self.opts.refuse_posctl
        target = {
            0: "POSCTL",
            1: "ALTCTL",
            2: "STAB",
            3: "RTL",
            4: "LAND",
            5: "HOLD",
            6: "TERMINATION",
        }.get(act, "RTL")
        if target in PX4_NEEDS_MANUAL and no_rc:
            target = "RTL"  # no manual control: the RC-loss action, then RTL (docs §2.3)
        self.failsafe = True
        age = t - self.last_offboard_signal
        self.report.failsafes.append(
            {
                "t_s": round(t, 3),
                "what": "offboard loss",
                "last_setpoint_age_s": round(age, 3),
                "action": "disarm" if act == 7 else target,
                "altitude_m": round(self.plant.altitude_m, 3),
            }
        )
        self.report.odd(
            f"failsafe_{len(self.report.failsafes)}",
            f"offboard loss ({age:.2f} s without setpoint) -> {'disarm' if act == 7 else target}",
            t,
        )
        self.statustext(2, "Failsafe activated: No offboard signal")
        if act == 7:
            self.set_armed(t, False, "offboard-loss failsafe (COM_OBL_RC_ACT 7)")
        else:
            self.set_mode(t, target, "failsafe: offboard loss")
            if target == "TERMINATION":
                self.set_armed(t, False, "termination")

    # ------------------------------------------------------------ telemetry
    def telemetry_step(self, t: float) -> None:
        for name, interval in self.streams.items():
            if interval <= 0 or t < self.stream_next[name]:
                continue
            nxt = self.stream_next[name] + interval
            self.stream_next[name] = nxt if nxt > t - interval else t + interval
            self._publish(name, t)

    def _publish(self, name: str, t: float) -> None:
        pl = self.plant
        ms = self.boot_ms(t)
        if name == "ATTITUDE" and self.opts.attitude_via == "direct":
            r, p, y = quat_to_euler(pl.q)
            self.send(
                name,
                {
                    "time_boot_ms": ms,
                    "roll": r,
                    "pitch": p,
                    "yaw": y,
                    "rollspeed": float(pl.w[0]),
                    "pitchspeed": float(pl.w[1]),
                    "yawspeed": float(pl.w[2]),
                },
            )
        elif name == "ATTITUDE":
            r, p, y = quat_to_euler(pl.q)
            self.telemetry.publish_attitude(
                EulerAngle(math.degrees(r), math.degrees(p), math.degrees(y), ms * 1000),
                AngularVelocityBody(float(pl.w[0]), float(pl.w[1]), float(pl.w[2])),
            )
        elif name == "ATTITUDE_QUATERNION":
            self.send(
                name,
                {
                    "time_boot_ms": ms,
                    "q1": float(pl.q[0]),
                    "q2": float(pl.q[1]),
                    "q3": float(pl.q[2]),
                    "q4": float(pl.q[3]),
                    "rollspeed": float(pl.w[0]),
                    "pitchspeed": float(pl.w[1]),
                    "yawspeed": float(pl.w[2]),
                    "repr_offset_q": [0.0] * 4,
                },
            )
        elif name == "LOCAL_POSITION_NED":
            self.send(
                name,
                {
                    "time_boot_ms": ms,
                    "x": float(pl.p[0]),
                    "y": float(pl.p[1]),
                    "z": float(pl.p[2]),
                    "vx": float(pl.v[0]),
                    "vy": float(pl.v[1]),
                    "vz": float(pl.v[2]),
                },
            )
        elif name == "GLOBAL_POSITION_INT":
            lat = HOME[0] + float(pl.p[0]) / 111_320.0
            lon = HOME[1] + float(pl.p[1]) / (111_320.0 * math.cos(math.radians(HOME[0])))
            hdg = (math.degrees(quat_to_euler(pl.q)[2]) + 360.0) % 360.0
            self.send(
                name,
                {
                    "time_boot_ms": ms,
                    "lat": int(lat * 1e7),
                    "lon": int(lon * 1e7),
                    "alt": int((HOME[2] + pl.altitude_m) * 1000),
                    "relative_alt": int(pl.altitude_m * 1000),
                    "vx": int(pl.v[0] * 100),
                    "vy": int(pl.v[1] * 100),
                    "vz": int(pl.v[2] * 100),
                    "hdg": int(hdg * 100),
                },
            )
        elif name == "SYS_STATUS":
            sensors = 0x1 | 0x2 | 0x4 | 0x8 | 0x20 | 0x200000
            can_arm = (
                self.px4
                and self.mode not in PX4_PREVENT_ARMING
                and self.px4_can_run(self.mode, t)[0]
            )
            health = sensors | (0x10000000 if can_arm else 0)
            self.send(
                name,
                {
                    "onboard_control_sensors_present": sensors | 0x10000000,
                    "onboard_control_sensors_enabled": sensors | 0x10000000,
                    "onboard_control_sensors_health": health,
                    "load": 200,
                    "voltage_battery": 16200,
                    "current_battery": 500,
                    "battery_remaining": 90,
                    "drop_rate_comm": 0,
                    "errors_comm": 0,
                    "errors_count1": 0,
                    "errors_count2": 0,
                    "errors_count3": 0,
                    "errors_count4": 0,
                },
            )
        elif name == "EXTENDED_SYS_STATE":
            if self.mode == "LAND" and self.armed and not pl.contact:
                ls = LandedState.LANDING
            else:
                ls = LandedState.ON_GROUND if self.landed else LandedState.IN_AIR
            self.telemetry.publish_extended_sys_state(VtolState.UNDEFINED, ls)
        elif name == "HOME_POSITION":
            self.telemetry.publish_home(Position(HOME[0], HOME[1], HOME[2], 0.0))

    # ------------------------------------------------------------ recording
    def record(self, t: float, k: int) -> None:
        pl = self.plant
        rep = self.report
        alt = pl.altitude_m
        rep.alt_max = max(rep.alt_max, alt)
        if self.armed:
            rep.alt_min_armed = min(rep.alt_min_armed, alt)
            if self.taken_off_since_arming and BEHAVIOUR.get(self.mode) == "offboard":
                rep.alt_min_armed_airborne = min(rep.alt_min_armed_airborne, alt)
        if k % 20 == 0:  # 50 Hz
            rep.trace.append(
                [
                    round(t, 3),
                    round(alt, 4),
                    round(-float(pl.v[2]), 4),
                    round(pl.thrust, 4),
                    1.0 if self.armed else 0.0,
                ]
            )

    # ------------------------------------------------------------ main loop
    def run(self) -> None:
        self.transport.start()
        if self.px4:
            self.telemetry.publish_home(Position(HOME[0], HOME[1], HOME[2], 0.0))
        self.report.modes.append(
            {"t_s": 0.0, "mode": self.mode, "reason": "boot", "armed": False, "altitude_m": 0.0}
        )
        dt = 1.0 / self.opts.physics_hz
        t_sim = 0.0
        k = 0
        next_hb = 0.0
        while not self.stop.is_set():
            now = self.elapsed()
            if self.opts.duration_s is not None and now >= self.opts.duration_s:
                break
            self.handle_inbox(now)
            for _, cmd, result, ts, tc in self.transport.take_acks():
                del cmd, result, ts, tc  # (counted by the transport)
            steps = 0
            while t_sim + dt <= now and steps < 50:
                self.control(t_sim)
                td = self.plant.step(dt, self.thrust_cmd, self.rate_sp)
                if td is not None:
                    self._touchdown(t_sim, td)
                t_sim += dt
                k += 1
                steps += 1
                self.record(t_sim, k)
            if now - t_sim > 0.1:  # starved: drop the backlog rather than race
                self.report.odd(
                    "physics_starved",
                    "physics fell >100 ms behind the wall clock (CPU starved); backlog dropped",
                    now,
                )
                t_sim = now
            self.supervise(t_sim)
            if now >= next_hb:
                self.heartbeat()
                next_hb = now + 1.0
            self.telemetry_step(now)
            sleep = t_sim + dt - self.elapsed()
            if sleep > 0:
                time.sleep(sleep)
        self.finish()

    def _touchdown(self, t: float, vz_down: float) -> None:
        rep = self.report
        rep.touchdowns.append(
            {
                "t_s": round(t, 3),
                "vz_down_m_s": round(vz_down, 3),
                "mode": self.mode,
                "armed": self.armed,
                "thrust": round(self.plant.thrust, 3),
            }
        )
        if vz_down > 1.0:
            rep.odd(
                f"hard_touchdown_{len(rep.touchdowns)}",
                f"hard touchdown at {vz_down:.2f} m/s in {self.mode}",
                t,
            )

    # ------------------------------------------------------------ report
    def finish(self) -> None:
        self.finished = True
        t_end = self.elapsed()
        self.transport.close()
        rep = self.report
        if self.plant.altitude_m > 0.1:
            rep.odd(
                "in_air_at_end",
                f"still in the air at exit ({self.plant.altitude_m:.2f} m,"
                f" {self.mode}, armed={self.armed})",
                t_end,
            )
        if self.armed:
            rep.odd("armed_at_end", f"still armed at exit ({self.mode})", t_end)
        doc = self.report_doc(t_end)
        if self.opts.report is not None:
            self.opts.report.write_text(json.dumps(json_safe(doc), indent=1, allow_nan=False))
        if not self.opts.quiet:
            print(
                json.dumps(
                    {
                        k: doc[k]
                        for k in ("vehicle_time_s", "mode_final", "armed_final", "unexpected")
                    },
                    indent=1,
                )
            )
        self.mavsdk.destroy()

    def report_doc(self, t_end: float) -> dict[str, Any]:
        rep = self.report
        trace = np.array(rep.trace) if rep.trace else np.zeros((0, 5))
        alts = trace[:, 1] if len(trace) else np.zeros(1)
        sp_t = np.array(rep.setpoint_times)
        gaps = np.diff(sp_t) if len(sp_t) > 1 else np.zeros(0)
        rates = {}
        for name, n in rep.sent.items():
            span = rep.sent_last[name] - rep.sent_first[name]
            rates[name] = {"count": n, "mean_hz": round((n - 1) / span, 2) if span > 0 else None}
        armed_t = trace[trace[:, 4] > 0.5, 0] if len(trace) else np.zeros(0)
        return {
            "vehicle": {
                "autopilot": self.opts.autopilot,
                "built_with": "mavsdk server plugins "
                "(telemetry_server, param_server, mavlink_direct_server) + numpy",
                "flight_sw_version": ".".join(
                    map(str, (PX4_VERSION if self.px4 else ARDUCOPTER_VERSION)[:3])
                ),
                "bind_port": self.opts.bind_port,
                "remote_port": self.opts.remote_port,
                "partner": f"{self.transport.partner[0]}:{self.transport.partner[1]}",
                "options": {
                    "ignore_intervals": self.opts.ignore_intervals,
                    "attitude_hz": self.opts.attitude_hz,
                    "refuse_posctl": self.opts.refuse_posctl,
                    "boot_time_s": self.opts.boot_time_s,
                    "max_rate_hz": self.opts.max_rate_hz,
                    "attitude_via": self.opts.attitude_via,
                    "duration_s": self.opts.duration_s,
                },
                "plant": {
                    "mass_kg": self.plant.prm.mass_kg,
                    "hover_thrust": self.plant.prm.hover_thrust,
                    "thrust_max_n": round(self.plant.prm.thrust_max_n, 3),
                    "rate_tau_s": self.plant.prm.rate_tau_s,
                    "physics_hz": self.opts.physics_hz,
                },
            },
            "vehicle_time_s": round(t_end, 3),
            "time_boot_ms_first": self.boot_ms(0.0),
            "time_boot_ms_last": self.boot_ms(t_end),
            "mode_final": self.mode,
            "armed_final": self.armed,
            "mode_history": rep.modes,
            "arming": rep.arming,
            "armed_time_s": round(len(armed_t) / 50.0, 2),
            "commands": rep.commands,
            "message_intervals_requested": rep.intervals,
            "streams_final_hz": {
                k: (round(1.0 / v, 2) if v > 0 else 0.0) for k, v in self.streams.items()
            },
            "setpoints": dict(rep.setpoints),
            "setpoint_stream": {
                "count": len(sp_t),
                "first_t_s": round(float(sp_t[0]), 3) if len(sp_t) else None,
                "last_t_s": round(float(sp_t[-1]), 3) if len(sp_t) else None,
                "mean_hz": round(float((len(sp_t) - 1) / (sp_t[-1] - sp_t[0])), 2)
                if len(sp_t) > 1 and sp_t[-1] > sp_t[0]
                else None,
                "max_gap_s": round(float(gaps.max()), 4) if len(gaps) else None,
            },
            "received": dict(rep.received),
            "sent": rates,
            "mavsdk_frames_dropped": dict(rep.mavsdk_dropped),
            "failsafes": rep.failsafes,
            "takeoffs_t_s": rep.takeoffs,
            "touchdowns": rep.touchdowns,
            "altitude": {
                "min_m": round(float(alts.min()), 4),
                "max_m": round(rep.alt_max, 4),
                "mean_m": round(float(alts.mean()), 4),
                "final_m": round(self.plant.altitude_m, 4),
                "min_while_armed_m": (
                    round(rep.alt_min_armed, 4) if math.isfinite(rep.alt_min_armed) else None
                ),
                "min_in_offboard_after_takeoff_m": (
                    round(rep.alt_min_armed_airborne, 4)
                    if math.isfinite(rep.alt_min_armed_airborne)
                    else None
                ),
                "time_above_0_3_m_s": round(float((alts > 0.3).sum()) / 50.0, 2),
                "trace_5hz": [[r[0], r[1], r[2], r[3], r[4]] for r in rep.trace[::10]],
                "trace_columns": ["t_s", "altitude_m", "climb_m_s", "thrust", "armed"],
            },
            "low_thrust_in_air": {
                "any": bool(rep.low_thrust),
                "rule": "SET_ATTITUDE_TARGET thrust < 0.1 while altitude "
                "> 0.3 m (applied = armed in OFFBOARD/GUIDED)",
                "episodes": rep.low_thrust,
            },
            "statustexts": rep.statustexts,
            "peers": rep.peers,
            "peer_heartbeats": sorted(f"{a}/{b}" for a, b in rep.peer_systems),
            "unexpected": rep.unexpected,
            "unexpected_counts": dict(rep._unexpected_seen),
        }


def parse_args(argv: list[str] | None = None) -> Options:
    ap = argparse.ArgumentParser(
        prog="python -m tests.foreign_vehicle",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--bind-port", type=int, required=True, help="local UDP port (PX4: 14580)")
    ap.add_argument(
        "--remote-port",
        type=int,
        required=True,
        help="UDP port on 127.0.0.1 to send to first (PX4: 14540)",
    )
    ap.add_argument("--report", type=Path, help="JSON report written at exit")
    ap.add_argument("--duration", type=float, help="stop after this many seconds")
    ap.add_argument(
        "--ignore-intervals",
        action="store_true",
        help="ACK SET_MESSAGE_INTERVAL but keep the own rates (what MAVSDK's "
        "telemetry_server does)",
    )
    ap.add_argument("--attitude-hz", type=float, default=100.0, help="ATTITUDE rate (100)")
    ap.add_argument(
        "--max-rate-hz",
        type=float,
        default=250.0,
        help="fastest rate a SET_MESSAGE_INTERVAL can obtain (250)",
    )
    ap.add_argument(
        "--refuse-posctl",
        action="store_true",
        help="no RC: POSCTL/ALTCTL/STAB/MANUAL refused while armed "
        "(TEMPORARILY_REJECTED), offboard loss ends in RTL",
    )
    ap.add_argument(
        "--boot-time-s", type=float, default=0.0, help="time_boot_ms starts at this (e.g. 7200)"
    )
    ap.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    ap.add_argument("--physics-hz", type=float, default=1000.0)
    ap.add_argument(
        "--attitude-via",
        choices=("telemetry_server", "direct"),
        default="telemetry_server",
        help="ATTITUDE through telemetry_server.publish_attitude (its time_boot_ms "
        "is a float32: 2/4/8 ms steps past 4.7/9.3/18.6 h of boot time) or "
        "through mavlink_direct_server (exact)",
    )
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    return Options(
        bind_port=a.bind_port,
        remote_port=a.remote_port,
        report=a.report,
        duration_s=a.duration,
        ignore_intervals=a.ignore_intervals,
        attitude_hz=a.attitude_hz,
        refuse_posctl=a.refuse_posctl,
        boot_time_s=a.boot_time_s,
        autopilot=a.autopilot,
        max_rate_hz=a.max_rate_hz,
        physics_hz=a.physics_hz,
        attitude_via=a.attitude_via,
        quiet=a.quiet,
    )


def main(argv: list[str] | None = None) -> int:
    opts = parse_args(argv)
    vehicle = ForeignVehicle(opts)

    def _stop(_sig: int, _frame: Any) -> None:
        vehicle.stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    try:
        vehicle.run()
    finally:
        if not vehicle.finished:
            vehicle.finish()
    return 0


if __name__ == "__main__":
    sys.exit(main())
