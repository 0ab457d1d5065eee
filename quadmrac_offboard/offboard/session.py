"""The offboard session as a state machine without I/O.

Feed it decoded frames (:meth:`FlightSession.on_frame`) and wall-clock ticks
(:meth:`FlightSession.on_tick`); it returns the messages to send. The flight runs on the
vehicle's clock (``time_boot_ms`` of ATTITUDE), so a lockstep flight is deterministic and
the control dt is the vehicle's, not the loop's.

Phases: wait for an autopilot's heartbeat -> set stream rates and stream neutral setpoints
for ``offboard.prestream_s`` -> request OFFBOARD -> arm (the flight's t = 0 is the first
ATTITUDE after the arm ACK) -> fly the configured commands -> land (or hand back) -> done.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.commands import CommandSource
from quadmrac_offboard.common.codec import Frame
from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.errors import QuadmracError
from quadmrac_offboard.common.kinematics import euler_to_quaternion
from quadmrac_offboard.control.build import axis_bounds, build_controller
from quadmrac_offboard.control.controller import MracController
from quadmrac_offboard.control.layout import AXES, D_ENORM, D_THETA, D_XM0, N_DA, U_F
from quadmrac_offboard.experiments.kernel import MT_N, N_MT, accumulate_sample, command_at
from quadmrac_offboard.experiments.simulate import command_matrix, metrics_from_vector
from quadmrac_offboard.offboard import signals
from quadmrac_offboard.offboard.live import PARAM_MSGS, LiveLink

BUILT_OUTPUTS = ("actuator", "rates", "attitude")
# What on_frame reads (HEARTBEAT, ATTITUDE, LOCAL_POSITION_NED, COMMAND_ACK, STATUSTEXT and
# PARAM_REQUEST_READ/LIST, PARAM_SET):
# the link decodes only these; the rest of a PX4's streams is counted and skipped.
WANTED_MSGIDS = frozenset({0, 20, 21, 23, 30, 32, 77, 253})  # + the parameter protocol
OFFBOARD_RETRIES = 3
ARM_QUIET_S = 0.1  # no setpoint while an arm ACK is this fresh (< COM_OF_LOSS_T, 1 s)
RATES_MASK = 128  # SET_ATTITUDE_TARGET: ignore the attitude; body rates and thrust used
OFFBOARD_MAIN = 6
AUTO_MAIN, LAND_SUB = 4, 6
MAV_RESULT_ACCEPTED = 0
CMD_ARM, CMD_SET_MODE, CMD_INTERVAL = 400, 176, 511
TRACE_COLUMNS = (
    ["t", "phi", "phi_d", "theta", "theta_d", "psi", "psi_d", "z", "z_d"]
    + ["r_roll", "r_pitch", "r_yaw", "r_z", "u_f", "u_tx", "u_ty", "u_tz"]
    + ["xm_roll", "xm_pitch", "xm_yaw", "theta_hat_roll", "theta_hat_pitch", "theta_hat_yaw"]
    + ["e_norm_roll", "e_norm_pitch", "e_norm_yaw", "frozen"]
)


class Phase(enum.Enum):
    WAIT_VEHICLE = "waiting for the vehicle"
    PRESTREAM = "streaming setpoints"
    OFFBOARD = "requesting OFFBOARD"
    ARM = "arming"
    FLY = "flying"
    RECOVER = "recovering OFFBOARD"
    END = "landing / handing back"
    DONE = "done"
    FAILED = "failed"


@dataclass
class PendingCommand:
    command: int
    params: list[float]
    sent_at: float
    tries: int = 1


class FlightSession:
    """One flight of the MRAC over MAVLink; see the module docstring."""

    def __init__(self, cfg: ExperimentConfig, duration_s: float | None = None) -> None:
        self.cfg = cfg
        self.o = cfg.offboard
        if self.o.output not in BUILT_OUTPUTS:
            raise QuadmracError(
                f"offboard.output = {self.o.output!r} is not built yet (its matching "
                f"conditions are not derived); use one of {list(BUILT_OUTPUTS)}"
            )
        self.duration_s = cfg.run.duration_s if duration_s is None else duration_s
        self.mav = mavlink.MAVLink(None, srcSystem=self.o.sysid, srcComponent=self.o.compid)
        rates = self.o.output == "rates"
        vectors = build_controller(
            cfg.plant,
            cfg.reference,
            cfg.mrac,
            cfg.altitude,
            rate_loop_tau=self.o.rate_loop_tau_s if rates else None,
            rate_limit=self.o.rate_limit_rad_s if rates else None,
        )
        self.ctrl = MracController(vectors)
        self.bounds = axis_bounds(vectors, cfg.mrac.sigma, cfg.perturbation.zeta_max)
        m = cfg.mrac
        self.live = LiveLink(
            self.ctrl, self.mav, m.law, m.sigma, m.gamma, self.bounds, cfg.run.control_period_s
        )
        # For ground stations, not the vehicle: parameter replies, STATUSTEXT about them,
        # and the diagnostics. The link sends these to every other peer it has heard.
        self.gcs_out: list[Any] = []
        self.next_diag_vt = 0.0
        self.theta_ideal = vectors.theta_ideal
        self.cp = command_matrix(cfg)
        self.commands = CommandSource(cfg)  # [command] shapes or command.csv
        self.r4 = np.zeros(4)
        self._warm_up()
        self.phase = Phase.WAIT_VEHICLE
        self.target: tuple[int, int] | None = None
        self.events: list[dict[str, Any]] = []
        self.error: str | None = None
        self.pending: PendingCommand | None = None
        self.vt = 0.0  # latest vehicle time (s)
        self.phase_t = 0.0
        self.t0: float | None = None  # vehicle time of the flight's t = 0
        self.t_prev: float | None = None
        self.z_up = 0.0
        self.vz_up = 0.0
        self.last_hb_vt = -1e9
        self.last_hb_wall = -1e9
        self.last_att_wall: float | None = None
        self.link_lost_since: float | None = None
        self.loss_detect_s: list[float] = []  # wall time from last ATTITUDE to detection
        self.mode_unconfirmed = False  # after a gap: adapt only once OFFBOARD is confirmed
        self.recoveries = 0
        self._resync_next = False  # the next flight step restarts the reference models
        self.recover_from: float | None = None  # vehicle time the recovery stream began
        # Each adaptation freeze: Θ̂ when telemetry was lost and when adaptation resumed.
        self.freezes: list[dict[str, Any]] = []
        self.lost_s = 0.0
        self.losses = 0
        self.vehicle_armed = False
        self.last_setpoint: Any = None
        self.metrics = np.zeros(N_MT)  # the batch kernel's accumulators (kernel.MT_*)
        self.trace: list[list[float]] = []
        self.dt_rejected = 0
        self.meas_rejected = 0
        self.other_vehicles: set[int] = set()
        self.rest_sum = np.zeros(8)  # pre-arm measurements, averaged for the initial state
        self.rest_n = 0
        self.z_end: float | None = None
        self.last_meas = np.zeros(8)  # attitude the rates output converts its command at
        self.first_tick_wall: float | None = None
        self.offboard_denials = 0

    def _warm_up(self) -> None:
        """Load the compiled step now: its first call costs up to seconds, which a lockstep
        vehicle would spend waiting and a real-time one would see as a dropped stream."""
        meas = np.zeros(8)
        self.ctrl.reset(meas)
        self.ctrl.step(meas, np.zeros(4), self.cfg.run.control_period_s)
        self.ctrl.reset(meas)
        # The other compiled helpers a flight calls (numba loads each from its cache on
        # first use, hundreds of ms: in the pre-stream that would be a gap in the stream).
        att = mavlink.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        signals.measurement(att, 0.0, 0.0)
        command_at(self.cp, 0.0, self.r4)
        accumulate_sample(np.zeros(N_MT), self.ctrl.diag, np.zeros(3), 0.0, False)
        euler_to_quaternion(0.0, 0.0, 0.0)
        signals.body_rate_command(np.zeros(4), 0.0, 0.0, (1.0, 1.0, 1.0))

    # ------------------------------------------------------------------ helpers
    def _event(self, kind: str, text: str) -> None:
        self.events.append({"t_s": round(self.flight_time(), 4), "kind": kind, "text": text})

    def flight_time(self) -> float:
        return self.vt - self.t0 if self.t0 is not None else 0.0

    def _set_phase(self, p: Phase) -> None:
        self.phase = p
        self.phase_t = self.vt

    def _heartbeat(self) -> Any:
        # MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE
        return self.mav.heartbeat_encode(18, 8, 0, 0, 4, 3)

    def _command(self, command: int, params: list[float]) -> Any:
        assert self.target is not None
        self.pending = PendingCommand(command, params, self.vt)
        return self._command_msg(command, params)

    def _command_msg(self, command: int, params: list[float]) -> Any:
        assert self.target is not None
        return self.mav.command_long_encode(self.target[0], self.target[1], command, 0, *params)

    def neutral_setpoint(self) -> Any:
        """A setpoint that asks for nothing (keeps the stream alive, moves no motor)."""
        assert self.target is not None
        if self.o.output == "actuator":
            return self.mav.set_actuator_control_target_encode(
                0, 0, self.target[0], self.target[1], [0.0] * 8
            )
        if self.o.output == "rates":
            return self.mav.set_attitude_target_encode(
                0, self.target[0], self.target[1], RATES_MASK, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0
            )
        return self.mav.set_attitude_target_encode(
            0, self.target[0], self.target[1], 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0
        )

    def setpoint_from(self, u: np.ndarray, t_ms: int) -> Any:
        """The controller's output [F, τx, τy, τz] in the configured MAVLink form."""
        assert self.target is not None
        v = self.cfg.vehicle
        ts, tc = self.target
        if self.o.output == "actuator":
            c = signals.actuator_controls(u, v.torque_max, v.thrust_max_n)
            return self.mav.set_actuator_control_target_encode(t_ms * 1000, 0, ts, tc, c)
        thrust = signals.normalised_thrust(float(u[U_F]), v.thrust_max_n)
        if self.o.output == "rates":
            # u holds Euler-angle rate commands; PX4 takes body rates.
            m = self.last_meas
            wp, wq, wr = signals.body_rate_command(
                u, float(m[0]), float(m[2]), self.o.rate_limit_rad_s
            )
            return self.mav.set_attitude_target_encode(
                t_ms, ts, tc, RATES_MASK, [1.0, 0.0, 0.0, 0.0], wp, wq, wr, thrust
            )
        # attitude (the only other output __init__ accepts): reference attitude + thrust
        xm = [float(self.ctrl.diag[i * N_DA + D_XM0]) for i in range(3)]
        q = list(euler_to_quaternion(xm[0], xm[1], xm[2]))
        return self.mav.set_attitude_target_encode(t_ms, ts, tc, 7, q, 0.0, 0.0, 0.0, thrust)

    # ------------------------------------------------------------------ input
    def on_frame(self, f: Frame, wall: float) -> list[Any]:
        """React to one frame from the link; returns the messages to send."""
        out: list[Any] = []
        m = f.msg
        t = m.get_type()
        if t == "HEARTBEAT":
            self._on_heartbeat(f, wall, out)
            return out
        if t in PARAM_MSGS:
            ts, tc = m.target_system, m.target_component
            if ts in (0, self.o.sysid) and tc in (0, self.o.compid):
                r = self.live.handle(t, m)
                self.gcs_out.extend(r.messages)
                if r.statustext is not None:
                    self.gcs_out.append(self.mav.statustext_encode(4, r.statustext.encode()[:50]))
                for name, value in self.live.changes:
                    self._event("param", f"{name} set to {value:g}")
                self.live.changes.clear()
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
            z, vz = float(m.z), float(m.vz)
            if math.isfinite(z) and math.isfinite(vz):
                self.z_up, self.vz_up = -z, -vz
        elif t == "COMMAND_ACK":
            self._on_ack(m, out)
        elif t == "STATUSTEXT":
            txt = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
            if "Failsafe" in txt or "denied" in txt:
                self._event("vehicle", txt)
        elif t == "ATTITUDE":
            self._on_attitude(m, wall, out)
        return out

    def _on_heartbeat(self, f: Frame, wall: float, out: list[Any]) -> None:
        m = f.msg
        if m.autopilot == 8 or m.type in (6, 18):  # not an autopilot: GCS or companion
            return
        if self.target is None:
            want = self.o.target_sysid
            if want and f.sysid != want:
                return
            self.target = (f.sysid, f.compid)
            self._event("vehicle", f"vehicle {f.sysid}/{f.compid} found (autopilot {m.autopilot})")
            out.append(self._heartbeat())
            self.last_hb_wall = wall  # the wall-clock fallback waits a full second
            period_us = self.cfg.run.control_period_s * 1e6
            for mid in (30, 32):  # ATTITUDE, LOCAL_POSITION_NED at the control rate
                out.append(self._command_msg(CMD_INTERVAL, [mid, period_us, 0, 0, 0, 0, 0]))
            out.append(self.neutral_setpoint())
            self._set_phase(Phase.PRESTREAM)
            return
        if (f.sysid, f.compid) != self.target:
            if f.sysid not in self.other_vehicles and f.sysid != self.target[0]:
                self.other_vehicles.add(f.sysid)
                self._event("other_vehicle", f"second vehicle {f.sysid} on the link: ignored")
            return
        cm = int(m.custom_mode)
        mode = ((cm >> 16) & 0xFF, (cm >> 24) & 0xFF)
        armed = bool(m.base_mode & 128)
        if self.phase == Phase.FLY:
            if not armed:
                self._event("disarmed", "vehicle disarmed in flight")
                self._set_phase(Phase.END)
            elif mode[0] != OFFBOARD_MAIN:
                self._event("left_offboard", f"vehicle left OFFBOARD (mode {mode[0]}/{mode[1]})")
                if self.o.failsafe_recovery == "resume":
                    self._set_phase(Phase.RECOVER)
                    self.recover_from = None
                else:
                    self._set_phase(Phase.END)
            elif self.mode_unconfirmed:
                self.mode_unconfirmed = False
                self._event("offboard_confirmed", "vehicle still in OFFBOARD after the gap")
        elif self.phase == Phase.RECOVER and not armed:
            self._event("disarmed", "vehicle disarmed while recovering")
            self._set_phase(Phase.END)
        self.vehicle_armed = armed

    def _on_ack(self, m: Any, out: list[Any]) -> None:
        p = self.pending
        if p is None or int(m.command) != p.command:
            return
        self.pending = None
        ok = int(m.result) == MAV_RESULT_ACCEPTED
        if p.command == CMD_SET_MODE and self.phase == Phase.OFFBOARD:
            if not ok:
                # PX4 refuses OFFBOARD while its view of the setpoint stream is too young
                # (a hiccup on either side resets it): stream another pre-stream period and
                # ask again, a few times, before giving up.
                self.offboard_denials += 1
                if self.offboard_denials > OFFBOARD_RETRIES:
                    self._fail(
                        f"vehicle refused OFFBOARD {self.offboard_denials} times "
                        f"(MAV_RESULT {int(m.result)})"
                    )
                    return
                self._event("offboard_denied", f"OFFBOARD denied (MAV_RESULT {int(m.result)})")
                self._set_phase(Phase.PRESTREAM)
                return
            self._event("offboard", "OFFBOARD accepted")
            self._set_phase(Phase.ARM)
            out.append(self._command(CMD_ARM, [1, 0, 0, 0, 0, 0, 0]))
        elif p.command == CMD_SET_MODE and self.phase == Phase.RECOVER:
            if not ok:
                self._event("offboard_denied", f"OFFBOARD denied (MAV_RESULT {int(m.result)})")
                self.recover_from = self.vt  # stream another pre-stream period, then ask
                return
            self.recoveries += 1
            self._event("offboard_resumed", "OFFBOARD accepted again: flight resumes")
            self.mode_unconfirmed = False
            self.t_prev = None
            self._resync_next = True
            self._set_phase(Phase.FLY)
        elif p.command == CMD_ARM and self.phase == Phase.ARM:
            if not ok:
                self._fail(f"vehicle refused to arm (MAV_RESULT {int(m.result)})")
                return
            self._event("armed", "armed; flight starts at the next ATTITUDE")
            self._set_phase(Phase.FLY)

    def _fail(self, why: str) -> None:
        self.error = why
        self._event("error", why)
        self._set_phase(Phase.FAILED)

    def _on_attitude(self, m: Any, wall: float, out: list[Any]) -> None:
        vt = float(m.time_boot_ms) / 1000.0
        if self.last_att_wall is not None and self.link_lost_since is not None:
            gap = wall - self.link_lost_since
            self.lost_s += gap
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
        if vt + 1.0 < self.vt:
            self._event("time_reset", f"vehicle time jumped back {self.vt:.3f} -> {vt:.3f} s")
            self.t_prev = None
        self.vt = vt
        if self.vt - self.last_hb_vt >= 1.0:
            out.append(self._heartbeat())
            self.last_hb_vt = self.vt
            self.last_hb_wall = wall
        self._retry(out)
        ph = self.phase
        if ph in (Phase.PRESTREAM, Phase.OFFBOARD, Phase.ARM):
            rest = self._meas(m)
            if rest is not None:
                self.rest_sum += rest
                self.rest_n += 1
        if ph == Phase.PRESTREAM:
            out.append(self.neutral_setpoint())
            if self.vt - self.phase_t >= self.o.prestream_s:
                self._set_phase(Phase.OFFBOARD)
                out.append(self._command(CMD_SET_MODE, [1, OFFBOARD_MAIN, 0, 0, 0, 0, 0]))
        elif ph == Phase.OFFBOARD:
            out.append(self.neutral_setpoint())
        elif ph == Phase.ARM:
            # Silent while the ACK is on its way (the flight's first setpoint answers its
            # first sample: a lockstep vehicle would otherwise fly a period on a neutral
            # one), but a lost ACK must not starve the vehicle's OFFBOARD stream into its
            # failsafe (COM_OF_LOSS_T): past ARM_QUIET_S, neutral setpoints until the
            # ACK or the command's retry.
            if self.pending is not None and self.vt - self.pending.sent_at > ARM_QUIET_S:
                out.append(self.neutral_setpoint())
        elif ph == Phase.FLY:
            self._fly(m, out)
        elif ph == Phase.RECOVER:
            self._recover(out)
        elif ph == Phase.END:
            out.append(self.neutral_setpoint())  # keeps a lockstep vehicle's clock going
            if not self.vehicle_armed or self.vt - self.phase_t > 15.0:
                self._set_phase(Phase.DONE)

    def _recover(self, out: list[Any]) -> None:
        """Stream level-hover setpoints (valid the instant OFFBOARD engages) for a
        pre-stream period, then ask for OFFBOARD; the flight's clock keeps running."""
        out.append(self.level_hover_setpoint())
        if self.flight_time() >= self.duration_s:
            self._end_flight(out)
            return
        # The stream starts with this sample (the phase may have begun on a heartbeat,
        # before any sample after a gap: its vehicle time would be stale).
        if self.recover_from is None:
            self.recover_from = self.vt
        if self.pending is None and self.vt - self.recover_from >= self.o.prestream_s:
            out.append(self._command(CMD_SET_MODE, [1, OFFBOARD_MAIN, 0, 0, 0, 0, 0]))

    def level_hover_setpoint(self) -> Any:
        """Weight-balancing thrust and a level attitude (or zero torques)."""
        assert self.target is not None
        f = self.cfg.plant.mass_kg * self.cfg.plant.g_mps2
        if self.o.output == "actuator":
            return self.setpoint_from(np.array([f, 0.0, 0.0, 0.0]), int(self.vt * 1000))
        thrust = signals.normalised_thrust(f, self.cfg.vehicle.thrust_max_n)
        ts, tc = self.target
        return self.mav.set_attitude_target_encode(
            int(self.vt * 1000), ts, tc, 7, [1.0, 0, 0, 0], 0, 0, 0, thrust
        )

    def _retry(self, out: list[Any]) -> None:
        p = self.pending
        if p is None or self.vt - p.sent_at < self.o.command_timeout_s:
            return
        if p.tries >= self.o.command_retries:
            self.pending = None
            self._fail(f"no COMMAND_ACK for command {p.command} after {p.tries} tries")
            return
        p.tries += 1
        p.sent_at = self.vt
        out.append(self._command_msg(p.command, p.params))

    def _meas(self, m: Any) -> np.ndarray | None:
        meas = signals.measurement(m, self.z_up, self.vz_up)
        if not np.all(np.isfinite(meas)):
            self.meas_rejected += 1
            return None
        return meas

    def rest_state(self, first: np.ndarray) -> np.ndarray:
        """Where the reference models start: the vehicle at rest before arming, its noisy
        attitude averaged over the pre-arm stream (rates taken as 0), not one noisy sample
        (a 0.08 rad noise sample would otherwise become a reference-model transient)."""
        if self.rest_n == 0:
            return first
        rest = self.rest_sum / self.rest_n
        rest[1::2] = 0.0  # at rest: no angular rates, no climb
        rest[6] = first[6]
        return rest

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
            return
        dt = self.cfg.run.control_period_s if self.t_prev is None else self.vt - self.t_prev
        if dt < self.o.dt_min_s and self.t_prev is not None:
            self.dt_rejected += 1  # duplicate or reordered sample: keep the last setpoint
            if self.last_setpoint is not None:
                out.append(self.last_setpoint)
            return
        dt = min(dt, self.o.dt_max_s)
        self.t_prev = self.vt
        if meas is None:
            if self.last_setpoint is not None:
                out.append(self.last_setpoint)
            return
        if self._resync_next:
            self._resync_next = False
            self.ctrl.resync(meas)
        if not self.mode_unconfirmed and self.freezes and "theta_at_resume" not in self.freezes[-1]:
            self.freezes[-1]["theta_at_resume"] = self.ctrl.theta_hat.tolist()
            self.freezes[-1]["resumed_t_s"] = t
        self.commands.at(t, self.r4)
        u = self.ctrl.step(meas, self.r4, dt, freeze=self.mode_unconfirmed)
        self.live.h_s = dt
        self.last_meas = meas
        if self.o.diagnostics_hz > 0 and self.vt >= self.next_diag_vt - 1e-9:
            self.gcs_out.extend(self.live.diagnostics(round(self.vt * 1000)))
            self.next_diag_vt = self.vt + 1.0 / self.o.diagnostics_hz
        sp = self.setpoint_from(u, round(self.vt * 1000))
        self.last_setpoint = sp
        out.append(sp)
        self._account(t, meas, u)

    def _account(self, t: float, meas: np.ndarray, u: np.ndarray) -> None:
        d = self.ctrl.diag
        past_sup = t >= self.cfg.metrics.sup_after_s - 1e-9
        accumulate_sample(self.metrics, d, self.theta_ideal, self.r4[3] - meas[6], past_sup)
        en = [float(d[i * N_DA + D_ENORM]) for i in range(3)]
        th = [float(d[i * N_DA + D_THETA]) for i in range(3)]
        row = [t, *meas.tolist(), *self.r4.tolist(), *u.tolist()]
        row += [float(d[i * N_DA + D_XM0]) for i in range(3)] + th + en
        row.append(1.0 if self.frozen else 0.0)
        self.trace.append(row)

    def _end_flight(self, out: list[Any]) -> None:
        self.z_end = self.z_up
        self._event("flight_end", f"flight of {self.duration_s:g} s complete")
        self._set_phase(Phase.END)
        if self.o.land_at_end:
            out.append(self._command_msg(CMD_SET_MODE, [1, AUTO_MAIN, LAND_SUB, 0, 0, 0, 0]))
        else:
            out.append(self._command_msg(CMD_SET_MODE, [1, 3, 0, 0, 0, 0, 0]))  # POSCTL
        out.append(self.neutral_setpoint())

    # ------------------------------------------------------------------ wall clock
    def on_tick(self, wall: float) -> list[Any]:
        """Heartbeat without telemetry, the telemetry watchdog, and giving up on a vehicle
        that never appears."""
        out: list[Any] = []
        if self.first_tick_wall is None:
            self.first_tick_wall = wall
        if (
            self.phase == Phase.WAIT_VEHICLE
            and wall - self.first_tick_wall > self.o.connect_timeout_s
        ):
            self._fail(
                f"no autopilot heartbeat in {self.o.connect_timeout_s:g} s "
                "(is the vehicle sending to this address? offboard.connect_timeout_s)"
            )
            return out
        if (
            self.target is not None
            and wall - self.last_hb_wall >= 1.0
            and (self.last_att_wall is None or wall - self.last_att_wall > 1.0)
        ):
            out.append(self._heartbeat())
            self.last_hb_wall = wall
        if (
            self.phase == Phase.FLY
            and self.last_att_wall is not None
            and self.link_lost_since is None
            and wall - self.last_att_wall > self.o.telemetry_timeout_s
        ):
            self.link_lost_since = self.last_att_wall
            self.losses += 1
            self.loss_detect_s.append(wall - self.last_att_wall)
            self.freezes.append({"theta_at_loss": self.ctrl.theta_hat.tolist()})
            self._event(
                "link_lost",
                f"no ATTITUDE for {wall - self.last_att_wall:.3f} s "
                f"(timeout {self.o.telemetry_timeout_s:g} s)",
            )
        if self.link_lost_since is not None and self.phase == Phase.FLY:
            pol = self.o.loss_policy
            if pol == "hold_last" and self.last_setpoint is not None:
                out.append(self.last_setpoint)
            elif pol == "level_hover" and self.target is not None:
                out.append(self.level_hover_setpoint())
        return out

    @property
    def frozen(self) -> bool:
        """Adaptation is off: telemetry lost, or OFFBOARD not confirmed since a gap."""
        return self.link_lost_since is not None or self.mode_unconfirmed

    @property
    def samples(self) -> int:
        return int(self.metrics[MT_N])

    # ------------------------------------------------------------------ results
    def summary(self) -> dict[str, Any]:
        norms = metrics_from_vector(self.metrics, self.theta_ideal, self.cfg.run.control_period_s)
        axes = {}
        for i, ax in enumerate(AXES):
            b = self.bounds[ax]
            a = norms.axes[ax]
            axes[ax] = {
                "e_rms": a.e_rms,
                "e_norm_discrete": a.e_norm_discrete,
                "e_sup": a.e_sup,
                "theta_err_norm_discrete": a.theta_err_norm_discrete,
                "theta_hat_final": float(self.ctrl.state[6 + i]),
                "theta_ideal": float(self.theta_ideal[i]),
                "c1": b.c1,
                "c2": b.c2,
            }
        return {
            "duration_s": self.samples * self.cfg.run.control_period_s,
            "control_rate_hz": 1.0 / self.cfg.run.control_period_s,
            "output": self.o.output,
            "axes": axes,
            "altitude": {
                "e_rms": norms.altitude_e_rms,
                "final_m": self.z_up if self.z_end is None else self.z_end,
            },
            "samples": self.samples,
            "phase": self.phase.name,
            "error": self.error,
            "events": self.events,
            "recoveries": self.recoveries,
            "loss_detect_s": self.loss_detect_s,
            "freezes": self.freezes,
            "dt_rejected": self.dt_rejected,
            "measurements_rejected": self.meas_rejected,
        }
