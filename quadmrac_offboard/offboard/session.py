"""The offboard session: the flight's phase machine, without I/O.

Feed it decoded frames (:meth:`FlightSession.on_frame`) and, at the wall-clock instant
:meth:`FlightSession.next_deadline` names, a timer call (:meth:`FlightSession.on_timer`);
each returns the messages to send to the vehicle. What goes to ground stations collects in
``session.gcs.outbox``. The flight runs on the vehicle's clock (``time_boot_ms`` of
ATTITUDE), so a lockstep flight is deterministic and the control dt is the vehicle's, not
the loop's.

Phases: wait for an autopilot's heartbeat (PX4 only) -> identify it (AUTOPILOT_VERSION:
which output it can take) -> set stream rates and stream neutral setpoints for
``offboard.prestream_s`` of vehicle time, measuring the telemetry rate -> request
OFFBOARD (its ACK and the heartbeat showing it) -> arm (ACK and an armed heartbeat; the
flight's t = 0 is the next ATTITUDE) -> fly the configured commands -> hand over (LAND, or
POSCTL, HOLD, LAND in turn, the controller flying until the vehicle confirms one) -> done.

Every way out of a flight while the vehicle is armed in OFFBOARD goes through the hand
over: the controller never stops, or streams zero thrust, while the vehicle is in the air.

Its parts: :class:`~quadmrac_offboard.offboard.setpoints.SetpointEncoder` (the output as
MAVLink), :class:`~quadmrac_offboard.offboard.gcs.GcsLink` (parameters and diagnostics for
ground stations), :class:`~quadmrac_offboard.offboard.flight_record.FlightRecord` (score,
trace, events), :mod:`~quadmrac_offboard.offboard.vehicle` (identification),
:class:`~quadmrac_offboard.offboard.rate.RateMeter` (the telemetry rate as it is).
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common import px4
from quadmrac_offboard.common.codec import Frame
from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.errors import QuadmracError
from quadmrac_offboard.common.kinematics import euler_to_quaternion
from quadmrac_offboard.control.actuator_model import actuator_models
from quadmrac_offboard.control.build import BUILT_OUTPUTS, axis_bounds, controller_for
from quadmrac_offboard.control.controller import MracController
from quadmrac_offboard.control.layout import (
    AX_YAW,
    AXES,
    D_XM0,
    M_Z,
    M_Z_D,
    N_DA,
    N_MEAS,
    P_ACT_ON,
    P_ADAPT_DT_MAX,
    S_THETA,
)
from quadmrac_offboard.control.reference import N_R, R_Z
from quadmrac_offboard.control.scoring import N_MT, accumulate_sample
from quadmrac_offboard.offboard import signals
from quadmrac_offboard.offboard.commands import CommandSource
from quadmrac_offboard.offboard.flight_record import FlightRecord
from quadmrac_offboard.offboard.gcs import PARAM_MSGS, GcsLink
from quadmrac_offboard.offboard.period_kernel import (
    F_LAST_HB_VT,
    F_T0,
    F_T_PREV,
    F_VT,
    F_VZ_UP,
    F_Z_UP,
    N_FS,
)
from quadmrac_offboard.offboard.rate import RateMeter
from quadmrac_offboard.offboard.setpoints import SetpointEncoder
from quadmrac_offboard.offboard.vehicle import Identity, choose_output, identity_of, not_px4

M = mavlink
# What on_frame reads; the link decodes only these, the rest of a PX4's streams is
# counted and skipped.
WANTED_MSGIDS = frozenset(
    {
        M.MAVLINK_MSG_ID_HEARTBEAT,
        M.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
        M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
        M.MAVLINK_MSG_ID_PARAM_SET,
        M.MAVLINK_MSG_ID_ATTITUDE,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        M.MAVLINK_MSG_ID_COMMAND_ACK,
        M.MAVLINK_MSG_ID_STATUSTEXT,
        M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    }
)
_ATTITUDE_ID = M.MAVLINK_MSG_ID_ATTITUDE
_LOCAL_POSITION_ID = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED
_PERIODIC = (_ATTITUDE_ID, _LOCAL_POSITION_ID)
OFFBOARD_RETRIES = 3
ARM_QUIET_S = 0.1  # no setpoint while an arm ACK is this fresh (< COM_OF_LOSS_T, 1 s)
HEARTBEAT_PERIOD_S = 1.0
TIME_JUMP_S = 10.0  # a vehicle clock leaping further ahead than this is not a flight's time
IDENTIFY_RETRY_S = 1.0
LANDED_WAIT_S = 30.0  # vehicle time the hand over waits for a landing vehicle to disarm
OWN_DESCENT_MPS = 0.5  # the controller's own landing when the vehicle refuses every mode
LANDED_Z_M, LANDED_VZ_MPS = 0.08, 0.2
# Our heartbeat: an onboard controller, not an autopilot, active.
_HEARTBEAT = (M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
_POSCTL: px4.Mode = (px4.POSCTL, 0)


class Phase(enum.Enum):
    WAIT_VEHICLE = "waiting for the vehicle"
    IDENTIFY = "identifying the vehicle"
    PRESTREAM = "streaming setpoints"
    OFFBOARD = "requesting OFFBOARD"
    ARM = "arming"
    FLY = "flying"
    RECOVER = "recovering OFFBOARD"
    END = "handing over"
    DONE = "done"
    FAILED = "failed"


FINISHED = (Phase.DONE, Phase.FAILED)
AIRBORNE = (Phase.FLY, Phase.RECOVER, Phase.END)


@dataclass
class PendingCommand:
    command: int
    params: list[float]
    sent_at: float
    tries: int = 1
    accepted: bool = False  # ACKed; waiting for the heartbeat that shows it


@dataclass
class HandOver:
    """The end of a flight: the modes to ask for in turn, and where that stands."""

    chain: list[px4.Mode]
    reason: str
    hold: np.ndarray  # the reference flown meanwhile (r: roll, pitch, yaw, z)
    refused: list[str] = field(default_factory=list)
    confirmed: px4.Mode | None = None
    confirmed_at: float = 0.0
    own_descent: bool = False
    until_disarmed: bool = True  # after LAND is confirmed, watch the landing to the end


class _RowSlot:
    """A float attribute kept in slot ``i`` of its owner's ``row`` (the in-flight kernel's
    float64 row: what the kernel writes there is the attribute's value)."""

    def __init__(self, i: int) -> None:
        self.i = i

    def __get__(self, obj: Any, owner: Any = None) -> float:
        return float(obj.row.item(self.i))

    def __set__(self, obj: Any, v: float) -> None:
        obj.row[self.i] = v


class _OptionalRowSlot:
    """:class:`_RowSlot` of a time that may be unknown: None is NaN in the row (as the
    kernel reads it)."""

    def __init__(self, i: int) -> None:
        self.i = i

    def __get__(self, obj: Any, owner: Any = None) -> float | None:
        v = float(obj.row.item(self.i))
        return None if v != v else v

    def __set__(self, obj: Any, v: float | None) -> None:
        obj.row[self.i] = math.nan if v is None else v


class FlightSession:
    """One flight of the MRAC over MAVLink; see the module docstring."""

    def __init__(self, cfg: ExperimentConfig, duration_s: float | None = None) -> None:
        # The scalars the in-flight kernel reads and writes (offboard/period_kernel.py:
        # F_VT ... F_VZ_UP) live in its float64 row, so its writes are the session's, with
        # no copy in or out per period; they read as attributes (the _RowSlots below).
        self.row = np.zeros(N_FS)
        self.cfg = cfg
        self.o = cfg.offboard
        if self.o.output != "auto" and self.o.output not in BUILT_OUTPUTS:
            raise QuadmracError(
                f"offboard.output = {self.o.output!r} is not built yet (its matching "
                f"conditions are not derived); use one of {list(BUILT_OUTPUTS)}"
            )
        self.duration_s = cfg.run.duration_s if duration_s is None else duration_s
        self.mav = mavlink.MAVLink(None, srcSystem=self.o.sysid, srcComponent=self.o.compid)
        self.output: str = self.o.output  # "auto" until the vehicle is identified
        self._build(controller_for(cfg))
        self.commands = CommandSource(cfg)  # [command] shapes or command.csv
        self.r4 = np.zeros(N_R)
        self.encoder: SetpointEncoder | None = None  # once the vehicle is known
        self._warm_up()
        self.phase = Phase.WAIT_VEHICLE
        self.target: tuple[int, int] | None = None
        self.identity = Identity()
        self.identify_sent: list[float] = []  # wall times of the AUTOPILOT_VERSION requests
        self.error: str | None = None
        self.interrupted = False
        self.pending: PendingCommand | None = None
        self.handover: HandOver | None = None
        self.vt = 0.0
        self._time_jump: tuple[float, float] | None = None  # (from, by) of a leap ahead
        self.phase_t = 0.0
        self.prestream_from: float | None = None  # vehicle time the pre-stream began
        self.t0 = None
        self.t_prev = None
        self.z_up = 0.0
        self.vz_up = 0.0
        self.altitude_source: str | None = None
        self.last_hb_vt = -1e9
        self.last_hb_wall = -1e9
        self.last_att_wall: float | None = None
        self.link_lost_since: float | None = None
        self.mode_unconfirmed = False  # after a gap: adapt only once OFFBOARD is confirmed
        self.recoveries = 0
        self._resync_next = False  # the next flight step restarts the reference models
        self.recover_from: float | None = None  # vehicle time the recovery stream began
        self.vehicle_armed = False
        self.vehicle_mode: px4.Mode | None = None  # as its latest heartbeat shows it
        self._last_setpoint: Any = None
        # The in-flight path's last setpoint, as (its fields, t_ms): the message object is
        # built only if it is asked for (a repeat), not every period.
        self._setpoint_fields: tuple[np.ndarray, int] | None = None
        self.other_vehicles: set[int] = set()
        self.rest_sum = np.zeros(N_MEAS)  # pre-arm measurements, averaged: initial state
        self.rest_n = 0
        self.z_end: float | None = None
        self.started_wall: float | None = None
        self.last_timer_wall = -math.inf
        self.offboard_denials = 0
        self.prestream_rate = RateMeter()  # ATTITUDE before OFFBOARD
        self.flight_rate = RateMeter()  # ATTITUDE flown on
        self.rate_warned = False
        self._suspect: tuple[px4.Mode, bool] | None = None  # a heartbeat awaiting its twin
        self.unconfirmed_heartbeats = 0
        self.stalled_since: float | None = None  # wall time the stall ended the flight
        self.locked_wall: float | None = None  # wall time the vehicle was found
        self.advanced_wall: float | None = None  # wall time the vehicle's clock last moved
        self._queued: list[Any] = []  # messages produced outside an input (a hand over)
        # The vehicle's STATUSTEXTs (severity, text), for the adapter to show as they come.
        self.vehicle_texts: deque[tuple[int, str]] = deque(maxlen=64)

    def _build(self, vectors: Any) -> None:
        """The controller, its ground-station link and the record, for a design."""
        cfg, m = self.cfg, self.cfg.mrac
        self.ctrl = MracController(vectors)
        bounds = axis_bounds(vectors, m.sigma, cfg.perturbation.zeta_max)
        self.gcs = GcsLink(
            self.ctrl,
            self.mav,
            m.law,
            m.sigma,
            m.gamma,
            bounds,
            cfg.run.control_period_s,
            self.o.diagnostics_hz,
            self.o.gcs_allow,
        )
        keep = getattr(self, "record", None)
        self.record = FlightRecord(vectors.theta_ideal, bounds, cfg.metrics.sup_after_s)
        if keep is not None:
            self.record.keep, self.record.sink = keep.keep, keep.sink
            self.record.events = keep.events  # what happened before the design changed

    def trace_to(self, sink: Any, keep: bool = False) -> None:
        """Stream the trace to ``sink`` (an ``append(row)`` writer) instead of (or
        besides) keeping it in memory."""
        self.record.sink, self.record.keep = sink, keep

    def _warm_up(self) -> None:
        """Load the compiled step now: its first call costs up to seconds, which a lockstep
        vehicle would spend waiting and a real-time one would see as a dropped stream."""
        meas = np.zeros(N_MEAS)
        self.ctrl.reset(meas)
        self.ctrl.step(meas, np.zeros(N_R), self.cfg.run.control_period_s)
        self.ctrl.reset(meas)
        # The other compiled helpers a flight calls (numba loads each from its cache on
        # first use, hundreds of ms: in the pre-stream that would be a gap in the stream).
        att = mavlink.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        signals.measurement(att, 0.0, 0.0)
        signals.checked_measurement(att, 0.0, 0.0)
        self.commands.at(0.0, self.r4)
        accumulate_sample(np.zeros(N_MT), self.ctrl.diag, np.zeros(3), 0.0, False)
        FlightRecord(np.zeros(3), self.record.bounds, 0.0).sample(
            0.0, 0.0, meas, self.r4, self.ctrl.u, self.ctrl.diag, False
        )
        euler_to_quaternion(0.0, 0.0, 0.0)
        signals.body_rate_command(np.zeros(4), 0.0, 0.0, (1.0, 1.0, 1.0))

    # ------------------------------------------------------------------ public face
    def start(self, wall: float) -> None:
        """The link is open: the connect timeout runs from now."""
        if self.started_wall is None:
            self.started_wall = wall

    def heartbeat(self) -> Any:
        """Our HEARTBEAT (an onboard controller)."""
        return self.mav.heartbeat_encode(*_HEARTBEAT, 3)

    def abort(self, why: str) -> None:
        """End the session with ``why`` as its error. With the vehicle in the air under
        this controller, it hands over (LAND) instead of going silent."""
        self.error = self.error or why
        self._event("error", why)
        if self.phase in AIRBORNE and self.vehicle_armed:
            if self.phase != Phase.END:
                self._hand_over([px4.LAND], why)
            return
        self._set_phase(Phase.FAILED)

    def interrupt(self) -> None:
        """Ctrl-C or SIGTERM: the configured action (LAND, or HOLD then LAND) if the vehicle
        is armed, else the session ends at once."""
        self.interrupted = True
        self._event("interrupted", "interrupted")
        if self.vehicle_armed and self.phase not in FINISHED:
            chain = [px4.LAND] if self.o.interrupt_action == "land" else [px4.HOLD, px4.LAND]
            if self.phase == Phase.END and self.handover is not None:
                self.handover.chain = chain
                self.handover.until_disarmed = False
                self.pending = None
                self._queued.extend(self._ask_next())
            elif self.phase in AIRBORNE:
                self._hand_over(chain, "interrupted", watch_landing=False)
            else:  # armed on the ground, before the flight: disarm
                self._queued.append(self._command_msg(M.MAV_CMD_COMPONENT_ARM_DISARM, [0] * 7))
                self._set_phase(Phase.DONE)
        elif self.phase == Phase.ARM and self.target is not None:
            # the arm may be on its way: take it back
            self._queued.append(self._command_msg(M.MAV_CMD_COMPONENT_ARM_DISARM, [0] * 7))
            self._set_phase(Phase.DONE)
        elif not self.finished:
            self._set_phase(Phase.DONE)

    @property
    def last_setpoint(self) -> Any:
        """The last setpoint sent (a pymavlink message), repeated when a sample cannot be
        stepped on."""
        if self._setpoint_fields is not None:
            assert self.encoder is not None
            fields, t_ms = self._setpoint_fields
            self._last_setpoint = self.encoder.message(fields.tolist(), t_ms)
            self._setpoint_fields = None
        return self._last_setpoint

    @last_setpoint.setter
    def last_setpoint(self, sp: Any) -> None:
        self._last_setpoint = sp
        self._setpoint_fields = None

    def take_queued(self) -> list[Any]:
        """Messages the session produced outside an input (an interrupt, an abort)."""
        out, self._queued = self._queued, []
        return out

    @property
    def finished(self) -> bool:
        return self.phase in FINISHED

    @property
    def events(self) -> list[dict[str, Any]]:
        return self.record.events

    @property
    def trace(self) -> list[np.ndarray]:
        return self.record.trace

    @property
    def samples(self) -> int:
        return self.record.samples

    @property
    def frozen(self) -> bool:
        """Adaptation is off: telemetry lost, or OFFBOARD not confirmed since a gap."""
        return self.link_lost_since is not None or self.mode_unconfirmed

    def flight_time(self) -> float:
        return self.vt - self.t0 if self.t0 is not None else 0.0

    def next_deadline(self) -> float | None:
        """The wall-clock instant :meth:`on_timer` must next run (None: nothing is due
        until more frames arrive). The adapters arm their timer from this."""
        ph = self.phase
        if ph in FINISHED:
            return None
        # The earliest of the instants that apply, as min() of them in this order would
        # give it (the adapter asks after every input: a list per call was most of its
        # cost).
        due: float | None = None
        if ph == Phase.WAIT_VEHICLE and self.started_wall is not None:
            due = self.started_wall + self.o.connect_timeout_s + 1e-6
        if ph == Phase.IDENTIFY and self.identify_sent:
            d = self.identify_sent[-1] + IDENTIFY_RETRY_S
            if due is None or d < due:
                due = d
        last = self.advanced_wall if self.advanced_wall is not None else self.locked_wall
        if last is not None and ph != Phase.WAIT_VEHICLE and ph != Phase.IDENTIFY:
            base = self.stalled_since if self.stalled_since is not None else last
            d = base + self.o.stall_timeout_s + 1e-6
            if due is None or d < due:
                due = d
        if self.target is not None:
            d = self.last_hb_wall + HEARTBEAT_PERIOD_S
            if self.last_att_wall is not None:
                att = self.last_att_wall + 1.0 + 1e-6
                d = max(d, att)
            if due is None or d < due:
                due = d
        if self.last_att_wall is not None and ph in AIRBORNE:
            if self.link_lost_since is None:
                d = self.last_att_wall + self.o.telemetry_timeout_s + 1e-6
                if due is None or d < due:
                    due = d
            elif self.o.loss_policy != "stop":
                # While telemetry is lost the loss policy's setpoints go out at the
                # control rate, paced by the timer.
                d = self.last_timer_wall + self.cfg.run.control_period_s
                if due is None or d < due:
                    due = d
        return due

    # ------------------------------------------------------------------ helpers
    def _event(self, kind: str, text: str) -> None:
        self.record.event(self.flight_time(), kind, text)

    def _set_phase(self, p: Phase) -> None:
        self.phase = p
        self.phase_t = self.vt
        if p in FINISHED:
            self.record.flush()  # no sample after the end: the trace's last rows out

    def _command(self, command: int, params: list[float]) -> Any:
        self.pending = PendingCommand(command, params, self.vt)
        return self._command_msg(command, params)

    def _command_msg(self, command: int, params: list[float]) -> Any:
        assert self.target is not None
        return self.mav.command_long_encode(self.target[0], self.target[1], command, 0, *params)

    def _request_mode(self, mode: px4.Mode) -> Any:
        return self._command(M.MAV_CMD_DO_SET_MODE, px4.set_mode_params(mode))

    def _neutral(self) -> Any:
        assert self.encoder is not None
        return self.encoder.neutral()

    # ------------------------------------------------------------------ input
    def on_frame(self, f: Frame, wall: float) -> list[Any]:
        """React to one frame from the link; returns the messages to send."""
        out = self.take_queued() if self._queued else []
        m = f.msg
        mid = f.msgid
        if mid in _PERIODIC and (f.sysid, f.compid) == self.target:
            # the frames of every period: straight to their handlers (the checks below
            # come to the same for them)
            if mid == _ATTITUDE_ID:
                self._on_attitude(m, wall, out)
            else:
                self._on_local_position(m)
            return out
        t = m.get_type()
        if t == "HEARTBEAT":
            self._on_heartbeat(f, wall, out)
            return out
        if t in PARAM_MSGS:
            ids = (self.o.sysid, self.o.compid)
            for name, value in self.gcs.on_param_message(t, m, ids, f.sysid):
                self._event("param", f"{name} set to {value:g}")
            return out
        if self.target is None or (f.sysid, f.compid) != self.target:
            other = self.target is not None and f.sysid != self.target[0]
            if (
                other
                and f.sysid not in self.other_vehicles
                and t in ("ATTITUDE", "LOCAL_POSITION_NED")
            ):
                self.other_vehicles.add(f.sysid)
                self._event("other_vehicle", f"ignoring telemetry of system {f.sysid}")
            return out
        if t == "LOCAL_POSITION_NED":
            self._on_local_position(m)
        elif t == "COMMAND_ACK":
            self._on_ack(m, out)
        elif t == "STATUSTEXT":
            txt = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
            self.vehicle_texts.append((int(m.severity), txt))
            if "Failsafe" in txt or "denied" in txt:
                self._event("vehicle", txt)
        elif t == "AUTOPILOT_VERSION":
            if self.phase == Phase.IDENTIFY:
                self._identified(identity_of(m), out)
        elif t == "ATTITUDE":
            self._on_attitude(m, wall, out)
        return out

    def _on_local_position(self, m: Any) -> None:
        z, vz = float(m.z), float(m.vz)
        if math.isfinite(z) and math.isfinite(vz):
            self.altitude_from(-z, -vz)

    def altitude_from(self, z_up: float, vz_up: float) -> None:
        self.z_up, self.vz_up = z_up, vz_up
        self.altitude_source = "LOCAL_POSITION_NED"

    # ------------------------------------------------------------------ the kernel's row
    vt = _RowSlot(F_VT)  # the vehicle's latest time (s)
    t0 = _OptionalRowSlot(F_T0)  # its time at the flight's t = 0 (None: not started)
    t_prev = _OptionalRowSlot(F_T_PREV)  # its time at the last step (None: none yet)
    last_hb_vt = _RowSlot(F_LAST_HB_VT)  # its time when our last heartbeat went out
    z_up = _RowSlot(F_Z_UP)  # altitude (m, up) from LOCAL_POSITION_NED
    vz_up = _RowSlot(F_VZ_UP)  # its climb rate (m/s, up)

    # ------------------------------------------------------------------ in-flight path
    def in_steady_flight(self) -> bool:
        """Whether a sample now would only be stepped on (no phase change, command retry,
        resync or message due but those the in-flight path checks per datagram): what
        offboard/fast_period.py may take over."""
        if self.phase is not Phase.FLY:
            return False
        row = self.row  # t0 and t_prev known (NaN: None), without the slots' calls
        if math.isnan(row.item(F_T0)) or math.isnan(row.item(F_T_PREV)):
            return False
        if self.link_lost_since is not None or self.mode_unconfirmed or self._resync_next:
            return False
        if self._queued or self.commands.table is not None or self.last_att_wall is None:
            return False
        fz = self.record.freezes
        return not (fz and "theta_at_resume" not in fz[-1])

    def stepped(self, wall: float, vt: float, dt: float, fields: np.ndarray, t_ms: int) -> None:
        """The in-flight path stepped on a sample at vehicle time ``vt`` (its setpoint:
        ``fields`` at ``t_ms``, the message built only if it is asked for): what
        _on_attitude, _fly and _step do besides the compiled work (which also counted
        the sample in ``flight_rate``)."""
        self.last_att_wall = wall
        self.advanced_wall = wall
        self.gcs.h_s = dt
        self.gcs.diagnostics_due(vt)
        self._setpoint_fields = (fields, t_ms)
        self.record.row_written()

    def _on_heartbeat(self, f: Frame, wall: float, out: list[Any]) -> None:
        m = f.msg
        if not px4.is_autopilot(m):
            return
        if self.target is None:
            want = self.o.target_sysid
            if want and f.sysid != want:
                return
            self._lock_on(f, wall, out)
            return
        if (f.sysid, f.compid) != self.target:
            if f.sysid not in self.other_vehicles and f.sysid != self.target[0]:
                self.other_vehicles.add(f.sysid)
                self._event("other_vehicle", f"second vehicle {f.sysid} on the link: ignored")
            return
        mode = px4.mode_of(m.custom_mode)
        armed = px4.is_armed(m)
        ph = self.phase
        contradicts = ph == Phase.FLY and (not armed or mode[0] != px4.OFFBOARD)
        # A heartbeat that contradicts the vehicle's recent ones is acted on when the next
        # one says the same; the vehicle is asked for that one at once (REQUEST_MESSAGE),
        # so a real change costs a round trip and one stray or forged frame ends nothing.
        if contradicts and self._suspect != (mode, armed):
            self._suspect = (mode, armed)
            self.unconfirmed_heartbeats += 1
            params = [float(M.MAVLINK_MSG_ID_HEARTBEAT), 0, 0, 0, 0, 0, 0]
            out.append(self._command_msg(M.MAV_CMD_REQUEST_MESSAGE, params))
            return
        self._suspect = None
        self.vehicle_mode = mode
        was_armed, self.vehicle_armed = self.vehicle_armed, armed
        if ph == Phase.FLY:
            if not armed:
                self._event("disarmed", "vehicle disarmed in flight")
                self.error = self.error or "the vehicle disarmed in flight"
                self._set_phase(Phase.DONE)
            elif mode[0] != px4.OFFBOARD:
                self._event("left_offboard", f"vehicle left OFFBOARD (mode {px4.mode_name(mode)})")
                if self.o.failsafe_recovery == "resume":
                    self._set_phase(Phase.RECOVER)
                    self.recover_from = None
                else:
                    # The vehicle's own failsafe flies it now: the flight ends here.
                    self.error = self.error or (
                        f"the vehicle left OFFBOARD for {px4.mode_name(mode)} in flight "
                        "(its failsafe flies it)"
                    )
                    self._set_phase(Phase.DONE)
            elif self.mode_unconfirmed:
                self.mode_unconfirmed = False
                self._event("offboard_confirmed", "vehicle still in OFFBOARD after the gap")
        elif ph == Phase.RECOVER and not armed:
            self._event("disarmed", "vehicle disarmed while recovering")
            self._set_phase(Phase.DONE)
        elif ph == Phase.END:
            self._hand_over_progress(out)
        elif ph in (Phase.OFFBOARD, Phase.ARM):
            self._confirm(out)
        if was_armed and not armed and ph == Phase.ARM:
            self.abort("vehicle disarmed before the flight began")

    def _lock_on(self, f: Frame, wall: float, out: list[Any]) -> None:
        """The first autopilot heard becomes the vehicle, if it is a PX4: ask who it is."""
        why = not_px4(f.msg)
        self.target = (f.sysid, f.compid)
        if why is not None:
            self.abort(f"vehicle {f.sysid}/{f.compid}: {why}")
            return
        self._event("vehicle", f"vehicle {f.sysid}/{f.compid} found (PX4)")
        self.locked_wall = wall
        out.append(self.heartbeat())
        self.last_hb_wall = wall  # the wall-clock fallback waits a full second
        self._set_phase(Phase.IDENTIFY)
        out.append(self._ask_version(wall))

    def _ask_version(self, wall: float) -> Any:
        self.identify_sent.append(wall)
        params = [float(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION), 0, 0, 0, 0, 0, 0]
        return self._command_msg(M.MAV_CMD_REQUEST_MESSAGE, params)

    def _identified(self, ident: Identity, out: list[Any]) -> None:
        """The vehicle said who it is (or never did): choose the output, stream."""
        self.identity = ident
        try:
            output, warning = choose_output(self.o.output, ident)
        except ValueError as exc:
            self.abort(str(exc))
            return
        self._event("identified", f"{ident.describe()}: flying the {output} output")
        if warning is not None:
            self._event("warning", warning)
        if output != self.output:
            self.output = output
            self._build(controller_for(self.cfg, output))
        assert self.target is not None
        self.encoder = SetpointEncoder(self.cfg, self.mav, self.target, output)
        period_us = self.cfg.run.control_period_s * 1e6
        for mid in (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
            out.append(
                self._command_msg(M.MAV_CMD_SET_MESSAGE_INTERVAL, [mid, period_us, 0, 0, 0, 0, 0])
            )
        out.append(self._neutral())
        self._set_phase(Phase.PRESTREAM)
        self.prestream_from = None  # the stream's start is the next ATTITUDE's time

    def _on_ack(self, m: Any, out: list[Any]) -> None:
        p = self.pending
        if p is None or int(m.command) != p.command or p.accepted:
            return
        result = int(m.result)
        if result == M.MAV_RESULT_IN_PROGRESS:
            return
        ok = result == M.MAV_RESULT_ACCEPTED
        ph = self.phase
        if p.command == M.MAV_CMD_DO_SET_MODE and ph in (Phase.OFFBOARD, Phase.RECOVER):
            if not ok:
                self.pending = None
                self._offboard_refused(result)
                return
            p.accepted = True
            self._confirm(out)
        elif p.command == M.MAV_CMD_COMPONENT_ARM_DISARM and ph == Phase.ARM:
            if not ok:
                self.pending = None
                self.abort(f"vehicle refused to arm (MAV_RESULT {result})")
                return
            p.accepted = True
            self._confirm(out)
        elif p.command == M.MAV_CMD_DO_SET_MODE and ph == Phase.END:
            assert self.handover is not None
            if not ok:
                self.pending = None
                want = self.handover.chain[0]
                self.handover.refused.append(f"{px4.mode_name(want)} (MAV_RESULT {result})")
                self._event("mode_refused", f"vehicle refused {px4.mode_name(want)} ({result})")
                self.handover.chain.pop(0)
                out.extend(self._ask_next())
                return
            p.accepted = True
            self._hand_over_progress(out)
        elif p.command == M.MAV_CMD_COMPONENT_ARM_DISARM and ph == Phase.END:
            self.pending = None  # the disarm after our own landing
            if ok and not self.vehicle_armed:
                self._set_phase(Phase.DONE)

    def _offboard_refused(self, result: int) -> None:
        if self.phase == Phase.RECOVER:
            self._event("offboard_denied", f"OFFBOARD denied (MAV_RESULT {result})")
            self.recover_from = self.vt  # stream another pre-stream period, then ask
            return
        # PX4 refuses OFFBOARD while its view of the setpoint stream is stale (a hiccup on
        # either side): stream another pre-stream period and ask again, a few times.
        self.offboard_denials += 1
        if self.offboard_denials > OFFBOARD_RETRIES:
            self.abort(
                f"vehicle refused OFFBOARD {self.offboard_denials} times (MAV_RESULT {result})"
            )
            return
        self._event("offboard_denied", f"OFFBOARD denied (MAV_RESULT {result})")
        self._set_phase(Phase.PRESTREAM)
        self.prestream_from = None

    def _confirm(self, out: list[Any]) -> None:
        """An accepted OFFBOARD or arm request is done when a heartbeat shows it (the ACK
        and the heartbeat come in either order)."""
        p = self.pending
        if p is None or not p.accepted:
            return
        if p.command == M.MAV_CMD_DO_SET_MODE and self.vehicle_mode == (px4.OFFBOARD, 0):
            self.pending = None
            if self.phase == Phase.RECOVER:
                self.recoveries += 1
                self._event("offboard_resumed", "OFFBOARD accepted again: flight resumes")
                self.mode_unconfirmed = False
                self.t_prev = None
                self._resync_next = True
                self._set_phase(Phase.FLY)
                return
            self._event("offboard", "OFFBOARD accepted")
            self._set_phase(Phase.ARM)
            out.append(self._command(M.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0, 0, 0, 0, 0, 0]))
        elif p.command == M.MAV_CMD_COMPONENT_ARM_DISARM and self.vehicle_armed:
            self.pending = None
            self._event("armed", "armed; flight starts at the next ATTITUDE")
            self._set_phase(Phase.FLY)

    # ------------------------------------------------------------------ hand over
    def _hand_over(self, chain: list[px4.Mode], reason: str, watch_landing: bool = True) -> None:
        """Leave the flight: ask for each mode of ``chain`` in turn while the controller
        holds the vehicle level at its altitude, until a heartbeat confirms one."""
        if self.z_end is None:
            self.z_end = self.z_up
        yaw = float(self.ctrl.diag[AX_YAW * N_DA + D_XM0])
        hold = np.array([0.0, 0.0, yaw, max(self.z_up, 0.0)])
        self.handover = HandOver(list(chain), reason, hold, until_disarmed=watch_landing)
        self._event(
            "hand_over", f"{reason}: asking for {', then '.join(px4.mode_name(m) for m in chain)}"
        )
        self.pending = None
        self._set_phase(Phase.END)
        self._queued.extend(self._ask_next())

    def _ask_next(self) -> list[Any]:
        """The next mode of the chain, or, with none left, the controller's own landing."""
        h = self.handover
        assert h is not None
        if h.chain:
            return [self._request_mode(h.chain[0])]
        if not h.own_descent:
            h.own_descent = True
            why = "vehicle refused " + ", ".join(h.refused)
            self.error = self.error or why
            self._event("own_descent", f"{why}: landing it under offboard control")
        return []

    def _hand_over_progress(self, out: list[Any]) -> None:
        """A heartbeat or an ACK during the hand over: is the asked mode in force?"""
        h = self.handover
        if h is None:
            return
        if not self.vehicle_armed:
            self._event("landed", "vehicle disarmed: flight over")
            self._set_phase(Phase.DONE)
            return
        p = self.pending
        if h.chain and p is not None and p.accepted and self.vehicle_mode == h.chain[0]:
            self.pending = None
            h.confirmed = h.chain[0]
            h.confirmed_at = self.vt
            self._event("handed_over", f"vehicle in {px4.mode_name(h.confirmed)}")
            if h.confirmed != px4.LAND or not h.until_disarmed:
                self._set_phase(Phase.DONE)  # the vehicle flies itself now: we are done

    def _fly_hand_over(self, meas: np.ndarray | None, out: list[Any]) -> None:
        """During the hand over the controller keeps flying (hold reference, or its own
        descent) until the vehicle confirms the mode; a landing vehicle is watched until it
        disarms."""
        h = self.handover
        assert h is not None and self.encoder is not None
        self._retry(out)
        if self.pending is None and h.chain and h.confirmed is None:
            out.extend(self._ask_next())
        if h.confirmed is not None:
            # The vehicle lands itself; keep a harmless stream (a lockstep clock needs one).
            out.append(self.encoder.level_hover(int(self.vt * 1000)))
            if self.vt - h.confirmed_at > LANDED_WAIT_S:
                self._set_phase(Phase.DONE)
            return
        dt = self._interval(out)
        if dt is None:
            return
        if meas is None:
            if self.last_setpoint is not None:
                out.append(self.last_setpoint)
            return
        if h.own_descent:
            h.hold[R_Z] = max(h.hold[R_Z] - OWN_DESCENT_MPS * dt, -0.5)
            if meas[M_Z] < LANDED_Z_M and abs(meas[M_Z_D]) < LANDED_VZ_MPS and self.pending is None:
                out.append(self._command(M.MAV_CMD_COMPONENT_ARM_DISARM, [0] * 7))
        self._step(meas, h.hold.copy(), dt, out, record=False)

    # ------------------------------------------------------------------ telemetry
    def _on_attitude(self, m: Any, wall: float, out: list[Any]) -> None:
        vt = float(m.time_boot_ms) / 1000.0
        rec = self.record
        if self.last_att_wall is not None and self.link_lost_since is not None:
            gap = wall - self.link_lost_since
            rec.lost_s += gap
            self._event("link_recovered", f"telemetry back after {gap:.3f} s")
            self.link_lost_since = None
            # The vehicle may have failed safe meanwhile (its mode change was lost with the
            # link): adapt again only when a heartbeat confirms OFFBOARD.
            self.mode_unconfirmed = self.phase == Phase.FLY
            if self.phase == Phase.FLY and self.t0 is not None:
                meas = self._meas(m)
                if meas is not None:
                    self.ctrl.resync(meas)
        self.last_att_wall = wall
        if vt > self.vt or self.advanced_wall is None:
            self.advanced_wall = wall  # a stream repeating one time is not telemetry
        if vt + 1.0 < self.vt:
            self._event("time_reset", f"vehicle time jumped back {self.vt:.3f} -> {vt:.3f} s")
            self.t_prev = None
            jump = self._time_jump
            if jump is not None and abs(vt - jump[0]) <= TIME_JUMP_S:
                # Back to the clock before the leap: the leap was one stray (or forged)
                # sample. Its shift of the flight's time is undone, and our heartbeat
                # is due by the clock the vehicle keeps, not by the stray one.
                if self.t0 is not None:
                    self.t0 -= jump[1]
                self.last_hb_vt = min(self.last_hb_vt, jump[0])
            self._time_jump = None
        elif self.vt > 0.0 and vt - self.vt > TIME_JUMP_S:
            # A clock leaping ahead (a stray or forged sample) must not end the flight:
            # the flight's time goes on from where it was.
            self._event("time_jump", f"vehicle time jumped ahead {self.vt:.3f} -> {vt:.3f} s")
            self._time_jump = (self.vt, vt - self.vt)
            if self.t0 is not None:
                self.t0 += vt - self.vt
            self.t_prev = None
        self.vt = vt
        if self.vt - self.last_hb_vt >= HEARTBEAT_PERIOD_S:
            out.append(self.heartbeat())
            self.last_hb_vt = self.vt
            self.last_hb_wall = wall
        if self.phase in (Phase.OFFBOARD, Phase.ARM, Phase.RECOVER):
            self._retry(out)
        ph = self.phase
        if ph in (Phase.PRESTREAM, Phase.OFFBOARD, Phase.ARM):
            rest = self._meas(m)
            if rest is not None:
                self.rest_sum += rest
                self.rest_n += 1
        if ph == Phase.PRESTREAM:
            self._prestream(out)
        elif ph == Phase.OFFBOARD:
            out.append(self._neutral())
        elif ph == Phase.ARM:
            # Silent while the ACK is on its way (the flight's first setpoint answers its
            # first sample: a lockstep vehicle would otherwise fly a period on a neutral
            # one), but a lost ACK must not starve the vehicle's OFFBOARD stream into its
            # failsafe (COM_OF_LOSS_T): past ARM_QUIET_S, neutral setpoints until the
            # ACK or the command's retry.
            if self.pending is not None and self.vt - self.pending.sent_at > ARM_QUIET_S:
                out.append(self._neutral())
        elif ph == Phase.FLY:
            self._fly(m, out)
        elif ph == Phase.RECOVER:
            self._recover(out)
        elif ph == Phase.END:
            self._fly_hand_over(self._meas(m), out)

    def _prestream(self, out: list[Any]) -> None:
        """Neutral setpoints for prestream_s of vehicle time (from the first sample of the
        phase: a vehicle up for hours must not skip it), the rate measured meanwhile."""
        out.append(self._neutral())
        if self.prestream_from is None:
            self.prestream_from = self.vt
        self.prestream_rate.add(self.vt)
        if self.vt - self.prestream_from < self.o.prestream_s:
            return
        if not self._rate_ok():
            return
        self._set_phase(Phase.OFFBOARD)
        out.append(self._request_mode((px4.OFFBOARD, 0)))

    def _rate_ok(self) -> bool:
        """The attitude rate measured in the pre-stream: refuse to fly below the minimum,
        warn once when it is not what was asked for, and let the adaptation's interval cap
        follow the measured period (it is set in control periods)."""
        meter = self.prestream_rate
        if meter.n < 3:
            return True  # too short a pre-stream to judge (prestream_s = 0)
        rate = meter.rate_hz
        want = 1.0 / self.cfg.run.control_period_s
        if rate < self.o.min_rate_hz:
            self.abort(
                f"ATTITUDE arrives at {rate:.1f} Hz, below offboard.min_rate_hz = "
                f"{self.o.min_rate_hz:g} (asked for {want:g} Hz)"
            )
            return False
        if not self.rate_warned and abs(rate - want) > self.o.rate_tolerance * want:
            self.rate_warned = True
            self._event(
                "telemetry_rate",
                f"ATTITUDE arrives at {rate:.1f} Hz, not the {want:g} Hz asked for: the "
                "controller steps at the measured interval",
            )
            cap = self.ctrl.vectors.axp[0, P_ADAPT_DT_MAX]
            if cap > 0:
                self.ctrl.axp[:, P_ADAPT_DT_MAX] = cap * want / rate
        return True

    def _recover(self, out: list[Any]) -> None:
        """Stream level-hover setpoints (valid the instant OFFBOARD engages) for a
        pre-stream period, then ask for OFFBOARD; the flight's clock keeps running."""
        assert self.encoder is not None
        out.append(self.encoder.level_hover(int(self.vt * 1000)))
        if self.flight_time() >= self.duration_s:
            self._end_flight(out)
            return
        # The stream starts with this sample (the phase may have begun on a heartbeat,
        # before any sample after a gap: its vehicle time would be stale).
        if self.recover_from is None:
            self.recover_from = self.vt
        if self.pending is None and self.vt - self.recover_from >= self.o.prestream_s:
            out.append(self._request_mode((px4.OFFBOARD, 0)))

    def _retry(self, out: list[Any]) -> None:
        p = self.pending
        if p is None or p.accepted or self.vt - p.sent_at < self.o.command_timeout_s:
            return
        if p.tries >= self.o.command_retries:
            self.pending = None
            why = f"no COMMAND_ACK for command {p.command} after {p.tries} tries"
            if self.phase == Phase.END and self.handover is not None and self.handover.chain:
                self.handover.refused.append(f"{px4.mode_name(self.handover.chain[0])} (no ACK)")
                self._event("mode_refused", why)
                self.handover.chain.pop(0)
                out.extend(self._ask_next())
                return
            self.abort(why)
            return
        p.tries += 1
        p.sent_at = self.vt
        out.append(self._command_msg(p.command, p.params))

    def _meas(self, m: Any) -> np.ndarray | None:
        meas = signals.checked_measurement(m, self.z_up, self.vz_up)
        if meas is None:
            self.record.meas_rejected += 1
        return meas

    def rest_state(self, first: np.ndarray) -> np.ndarray:
        """Where the reference models start: the vehicle at rest before arming, its noisy
        attitude averaged over the pre-arm stream (rates taken as 0), not one noisy sample
        (a 0.08 rad noise sample would otherwise become a reference-model transient)."""
        return signals.rest_state(self.rest_sum, self.rest_n, first)

    def _fly(self, m: Any, out: list[Any]) -> None:
        meas = self._meas(m)
        if self.t0 is None:
            if meas is None:
                return
            self.t0 = self.vt
            self.ctrl.reset(self.rest_state(meas))
            self.t_prev = None
        t = self.vt - self.t0
        if t >= self.duration_s - 1e-9:
            self._end_flight(out)
            self._fly_hand_over(meas, out)
            return
        dt = self._interval(out)
        if dt is None:
            return
        if meas is None:
            if self.last_setpoint is not None:
                out.append(self.last_setpoint)
            return
        fz = self.record.freezes
        if not self.mode_unconfirmed and fz and "theta_at_resume" not in fz[-1]:
            fz[-1]["theta_at_resume"] = self.ctrl.theta_hat.tolist()
            fz[-1]["resumed_t_s"] = t
        self.commands.at(t, self.r4)
        self._step(meas, self.r4, dt, out, record=True)

    def _interval(self, out: list[Any]) -> float | None:
        """The measured interval since the last step (the configured period at the first),
        capped at dt_max_s; None for a duplicate or reordered sample (the last setpoint is
        repeated)."""
        dt = self.cfg.run.control_period_s if self.t_prev is None else self.vt - self.t_prev
        if dt < self.o.dt_min_s and self.t_prev is not None:
            self.record.dt_rejected += 1
            if self.last_setpoint is not None:
                out.append(self.last_setpoint)
            return None
        self.t_prev = self.vt
        return min(dt, self.o.dt_max_s)

    def _step(
        self, meas: np.ndarray, r4: np.ndarray, dt: float, out: list[Any], record: bool
    ) -> None:
        """One control step over ``dt``; its setpoint into ``out``."""
        if self._resync_next:
            self._resync_next = False
            self.ctrl.resync(meas)
        u = self.ctrl.step(meas, r4, dt, freeze=self.mode_unconfirmed or not record)
        self.gcs.h_s = dt
        self.gcs.diagnostics_due(self.vt)
        assert self.encoder is not None
        sp = self.encoder.from_u(u, round(self.vt * 1000), meas, self.ctrl.diag)
        self.last_setpoint = sp
        out.append(sp)
        if record:
            assert self.t0 is not None
            self.flight_rate.add(self.vt)
            self.record.sample(self.vt - self.t0, self.vt, meas, r4, u, self.ctrl.diag, self.frozen)

    def _end_flight(self, out: list[Any]) -> None:
        self._event("flight_end", f"flight of {self.duration_s:g} s complete")
        chain = [px4.LAND] if self.o.land_at_end else [_POSCTL, px4.HOLD, px4.LAND]
        self._hand_over(chain, "flight complete")
        out.extend(self.take_queued())

    # ------------------------------------------------------------------ wall clock
    def on_timer(self, wall: float) -> list[Any]:
        """Heartbeat without telemetry, the identification's retries, the telemetry
        watchdog, the loss policy's setpoints, and giving up on a vehicle that never
        appears."""
        out = self.take_queued()
        self.start(wall)
        self.last_timer_wall = wall
        assert self.started_wall is not None
        if self.phase == Phase.WAIT_VEHICLE and wall - self.started_wall > self.o.connect_timeout_s:
            self.abort(
                f"no autopilot heartbeat in {self.o.connect_timeout_s:g} s "
                "(is the vehicle sending to this address? offboard.connect_timeout_s)"
            )
            return out
        if (
            self.phase == Phase.IDENTIFY
            and wall - self.identify_sent[-1] >= IDENTIFY_RETRY_S - 1e-6
        ):
            if wall - self.identify_sent[0] >= self.o.identify_timeout_s:
                self._identified(Identity(), out)  # it never said: unknown version
            else:
                out.append(self._ask_version(wall))
        if (
            self.target is not None
            and wall - self.last_hb_wall >= HEARTBEAT_PERIOD_S
            and (self.last_att_wall is None or wall - self.last_att_wall > 1.0)
        ):
            out.append(self.heartbeat())
            self.last_hb_wall = wall
        self._stall(wall, out)
        rec = self.record
        if (
            self.phase in AIRBORNE
            and self.last_att_wall is not None
            and self.link_lost_since is None
            and wall - self.last_att_wall > self.o.telemetry_timeout_s
        ):
            self.link_lost_since = self.last_att_wall
            rec.losses += 1
            rec.loss_detect_s.append(wall - self.last_att_wall)
            rec.freezes.append({"theta_at_loss": self.ctrl.theta_hat.tolist()})
            self._event(
                "link_lost",
                f"no ATTITUDE for {wall - self.last_att_wall:.3f} s "
                f"(timeout {self.o.telemetry_timeout_s:g} s)",
            )
        if self.link_lost_since is not None and self.phase in AIRBORNE:
            pol = self.o.loss_policy
            if pol == "hold_last" and self.last_setpoint is not None:
                out.append(self.last_setpoint)
            elif pol == "level_hover" and self.encoder is not None:
                out.append(self.encoder.level_hover(int(self.vt * 1000)))
        return out

    def _stall(self, wall: float, out: list[Any]) -> None:
        """No ATTITUDE for offboard.stall_timeout_s: before the flight the run ends; in
        the air the hand over asks for LAND (blind), and after as long again the session
        gives up (the vehicle's offboard-loss failsafe has it by then)."""
        stall = self.o.stall_timeout_s
        last = self.advanced_wall if self.advanced_wall is not None else self.locked_wall
        if last is None or self.finished or wall - last <= stall:
            return
        if self.phase in (Phase.PRESTREAM, Phase.OFFBOARD, Phase.ARM):
            self.abort(f"no new ATTITUDE from the vehicle for {wall - last:.1f} s")
        elif self.phase in AIRBORNE:
            if self.stalled_since is None:
                self.stalled_since = wall
                self.abort(f"no new ATTITUDE from the vehicle for {wall - last:.1f} s")
                out.extend(self.take_queued())
            elif wall - self.stalled_since > stall:
                self._event("gave_up", "no telemetry: the vehicle's failsafe has it")
                self._set_phase(Phase.FAILED)

    # ------------------------------------------------------------------ results
    def summary(self) -> dict[str, Any]:
        rec = self.record
        meter = self.flight_rate
        want = 1.0 / self.cfg.run.control_period_s
        rate = meter.rate_hz or self.prestream_rate.rate_hz
        # The norms' L2 weights are the intervals actually flown.
        period = 1.0 / rate if rate > 0 else self.cfg.run.control_period_s
        theta = self.ctrl.state[S_THETA : S_THETA + 3]
        h = self.handover
        return {
            "duration_s": meter.span_s + (1.0 / rate if meter.n and rate else 0.0),
            "control_rate_hz": round(rate, 6),
            "requested_rate_hz": want,
            "output": self.output,
            "vehicle": {
                "ids": list(self.target) if self.target else None,
                "autopilot": self.identity.describe() if self.target else None,
            },
            "telemetry": {
                "attitude": "ATTITUDE" if meter.n else None,
                "altitude": self.altitude_source,
                "prestream": self.prestream_rate.as_dict(),
                "flight": meter.as_dict(),
            },
            "axes": rec.axes_summary(theta, period),
            "altitude": {
                "e_rms": rec.altitude_e_rms(period),
                "final_m": self.z_up if self.z_end is None else self.z_end,
            },
            "samples": rec.samples,
            "phase": self.phase.name,
            "error": self.error,
            "interrupted": self.interrupted,
            "hand_over": None
            if h is None
            else {
                "reason": h.reason,
                "refused": h.refused,
                "confirmed": px4.mode_name(h.confirmed) if h.confirmed else None,
                "own_descent": h.own_descent,
            },
            "events": rec.events,
            "unconfirmed_heartbeats": self.unconfirmed_heartbeats,
            "recoveries": self.recoveries,
            "loss_detect_s": rec.loss_detect_s,
            "freezes": rec.freezes,
            "dt_rejected": rec.dt_rejected,
            "measurements_rejected": rec.meas_rejected,
            # per axis the actuator model compensated at the end (mrac.actuator.identify)
            "actuators": dict(
                zip(AXES, actuator_models(self.ctrl.state, self.ctrl.axp), strict=True)
            )
            if self.ctrl.axp[:, P_ACT_ON].any()
            else None,
        }


__all__ = ["FINISHED", "WANTED_MSGIDS", "FlightSession", "Phase"]
