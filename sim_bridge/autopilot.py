"""A PX4-like vehicle without I/O: modes, arming, OFFBOARD rules, failsafe, parameters,
commands and telemetry, on the simulation clock.

The server feeds it decoded frames (:meth:`Autopilot.handle`) and advances it
(:meth:`Autopilot.advance`); it queues outgoing messages in :attr:`Autopilot.outbox`.
Time is the count of physics steps since boot, so a test drives it on a virtual clock
and two lockstep runs are identical.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common import px4
from quadmrac_offboard.common.codec import Frame, thrust_body
from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.kinematics import quaternion_to_euler
from quadmrac_offboard.common.params import INT32, REAL32, ParamReply, ParamServer, ParamTable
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
    SUB_RTL,
    SUB_TAKEOFF,
)
from sim_bridge import telemetry as tm
from sim_bridge.inner_loops import (
    N_SP,
    SP_ACTUATOR,
    SP_ATTITUDE,
    SP_HOLD,
    SP_LAND,
    SP_NAMES,
    SP_OFF,
    SP_RATES,
)
from sim_bridge.plant_backend import PREFLIGHT_STREAM, PlantBackend
from sim_bridge.vehicle_faults import VehicleFaults

M = mavlink
# The modes this vehicle flies (PX4's numbers: common/px4.py).
MODE_NAMES = {
    mode: px4.MODE_NAMES[mode]
    for mode in (
        (MANUAL, 0),
        (ALTCTL, 0),
        (POSCTL, 0),
        (AUTO, SUB_LOITER),
        (AUTO, SUB_LAND),
        (AUTO, SUB_RTL),
        (AUTO, SUB_TAKEOFF),
        (OFFBOARD, 0),
        (STABILIZED, 0),
        (ACRO, 0),
    )
}
NEEDS_RC = {MANUAL, STABILIZED, ACRO}
# Base-mode flags PX4 reports besides custom/armed (stabilise, guided, auto).
BASE_EXTRA = {MANUAL: 64, ALTCTL: 80, POSCTL: 80, AUTO: 92, OFFBOARD: 28, STABILIZED: 80, ACRO: 64}

MAV_RESULT_ACCEPTED = M.MAV_RESULT_ACCEPTED
MAV_RESULT_DENIED = M.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED
SEV_CRITICAL, SEV_WARNING, SEV_INFO = (
    M.MAV_SEVERITY_CRITICAL,
    M.MAV_SEVERITY_WARNING,
    M.MAV_SEVERITY_INFO,
)
LANDED_ON_GROUND = M.MAV_LANDED_STATE_ON_GROUND
LANDED_IN_AIR = M.MAV_LANDED_STATE_IN_AIR
LANDED_LANDING = M.MAV_LANDED_STATE_LANDING

# Offboard-loss actions (COM_OBL_RC_ACT) and what this vehicle does for each.
LOSS_ACTIONS = {
    0: ("Position", (POSCTL, 0)),
    1: ("Altitude", (ALTCTL, 0)),
    2: ("Manual", (POSCTL, 0)),  # no RC in simulation: PX4 falls back to a hold
    3: ("Return", (AUTO, SUB_RTL)),  # no horizontal model: RTL lands where it is
    4: ("Land", (AUTO, SUB_LAND)),
    5: ("Hold", (AUTO, SUB_LOITER)),
    6: ("Terminate", None),
    7: ("Disarm", None),
}

STREAM_RATE_FIELDS = {
    tm.ATTITUDE: "rate_attitude_hz",
    tm.ATTITUDE_QUATERNION: "rate_attitude_quaternion_hz",
    tm.LOCAL_POSITION_NED: "rate_local_position_hz",
    tm.GLOBAL_POSITION_INT: "rate_global_position_hz",
    tm.ALTITUDE: "rate_altitude_hz",
    tm.HIGHRES_IMU: "rate_highres_imu_hz",
}
FIXED_STREAMS = {
    tm.HEARTBEAT: 1.0,
    tm.SYS_STATUS: 1.0,
    tm.EXTENDED_SYS_STATE: 1.0,
    tm.BATTERY_STATUS: 1.0,
    tm.HOME_POSITION: 0.5,  # as PX4's default streams: a late subscriber still gets home
}
MAX_RATE_HZ = 1000.0
STREAM_GAP_S = 0.5  # a gap longer than this breaks the "≥ 2 Hz" setpoint stream
STREAM_MIN_S = 1.0  # the stream must have run this long before OFFBOARD is accepted
# Streams that carry the state estimate: an estimator dropout (a sensor fault) stops them.
STATE_STREAMS = frozenset(
    {
        tm.ATTITUDE,
        tm.ATTITUDE_QUATERNION,
        tm.LOCAL_POSITION_NED,
        tm.GLOBAL_POSITION_INT,
        tm.ALTITUDE,
        tm.HIGHRES_IMU,
    }
)


@dataclass
class FlightEvent:
    t_s: float
    kind: str
    text: str


@dataclass
class Setpoint:
    kind: int = SP_OFF
    values: np.ndarray = field(default_factory=lambda: np.zeros(N_SP))
    t_s: float = -1e9


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


class Autopilot:
    """The vehicle's logic over a :class:`PlantBackend`; no sockets, no wall clock."""

    def __init__(
        self, cfg: ExperimentConfig, plant: PlantBackend, faults: VehicleFaults | None = None
    ) -> None:
        self.cfg = cfg
        self.faults = faults if faults is not None and not faults.empty else None
        self.failsafes: list[dict[str, Any]] = []  # each offboard-loss failsafe, timed
        self.v = cfg.vehicle
        self.plant = plant
        self.dt = plant.dt
        self.sysid = self.v.sysid
        self.compid = self.v.compid
        self.mav = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        self.steps = 0  # physics steps since boot: the clock
        self.outbox: list[Any] = []
        # With a list here, each ATTITUDE of a flight adds (time_boot_ms, true state): what
        # the sensors reported beside what the plant did (``sim --truth``).
        self.truth_log: list[tuple[float, ...]] | None = None
        self.rejects: Counter[str] = Counter()
        self.handled: Counter[str] = Counter()
        self.events: list[FlightEvent] = []
        self.armed = False
        self.mode: tuple[int, int] = (POSCTL, 0)
        self.flights = 0
        self.offboard_sp = Setpoint()
        self.stream_start_s = -1e9
        self.stream_last_s = -1e9
        self.hold_z = 0.0
        self.hold_psi = 0.0
        self.landed = True
        self.took_off = False
        self.landed_for_s = 0.0
        self.armed_at_s = 0.0
        self.used_mah = 0.0
        self.terminated = False
        self.intervals: dict[int, int] = {}
        self.next_due: dict[int, int] = {}
        for mid in (*STREAM_RATE_FIELDS, *FIXED_STREAMS):
            self._set_rate(mid, self._default_rate(mid))
        self.params = self._make_params()
        self.param_server = ParamServer(self.params, self.mav)
        self._emit_due()

    # ------------------------------------------------------------------ clock and state
    @property
    def now(self) -> float:
        return self.steps * self.dt

    def t_ms(self) -> int:
        return round(self.now * 1000.0)

    def t_us(self) -> int:
        return round(self.now * 1e6)

    @property
    def mode_name(self) -> str:
        return MODE_NAMES.get(self.mode, f"{self.mode}")

    def custom_mode(self) -> int:
        return px4.custom_mode(self.mode)

    def base_mode(self) -> int:
        return (
            px4.CUSTOM_MODE_ENABLED
            | BASE_EXTRA.get(self.mode[0], 0)
            | (px4.ARMED if self.armed else 0)
        )

    def stream_ok(self) -> bool:
        """A setpoint stream at ≥ 2 Hz has been running for ≥ 1 s (PX4's OFFBOARD rule)."""
        t = self.now
        return t - self.stream_last_s <= STREAM_GAP_S and t - self.stream_start_s >= STREAM_MIN_S

    def armable(self) -> tuple[bool, str]:
        if self.terminated:
            return False, "flight termination active"
        if not self.landed:
            return False, "vehicle not landed"
        if self.battery_remaining() < 10:
            return False, "battery low"
        if self.mode[0] == OFFBOARD and not self.stream_ok():
            return False, "no offboard setpoints"
        if self.mode[0] in NEEDS_RC:
            return False, "no manual control input"
        return True, ""

    def _event(self, kind: str, text: str, severity: int = SEV_INFO) -> None:
        self.events.append(FlightEvent(self.now, kind, text))
        self._statustext(severity, text)

    def _statustext(self, severity: int, text: str) -> None:
        self.outbox.append(self.mav.statustext_encode(severity, text.encode()[:50]))

    # ------------------------------------------------------------------ parameters
    def _make_params(self) -> ParamTable:
        v, p = self.v, self.cfg.plant
        t = ParamTable(on_change=self._param_changed)
        t.add("COM_OF_LOSS_T", REAL32, v.offboard_loss_s, 0.1, 60.0, "offboard loss timeout (s)")
        t.add("COM_OBL_RC_ACT", INT32, v.offboard_loss_action, 0, 7, "offboard loss action")
        t.add("COM_DISARM_LAND", REAL32, v.disarm_land_s, -1.0, 20.0, "disarm after land (s)")
        t.add("COM_DISARM_PRFLT", REAL32, v.disarm_preflight_s, -1.0, 60.0, "preflight disarm")
        t.add("MPC_LAND_SPEED", REAL32, v.land_speed_mps, 0.1, 3.0, "landing speed (m/s)")
        for i, ax in enumerate(("ROLL", "PITCH", "YAW")):
            t.add(f"MC_{ax}_P", REAL32, v.attitude_p[i], 0.0, 20.0, "attitude P gain (1/s)")
        for i, ax in enumerate(("ROLL", "PITCH", "YAW")):
            t.add(f"MC_{ax}RATE_P", REAL32, v.rate_p[i], 0.0, 200.0, "rate loop 1/τ (1/s)")
        t.add("MAV_SYS_ID", INT32, self.sysid, 1, 255, "system id", readonly=True)
        t.add("MAV_TYPE", INT32, 2, 0, 50, "vehicle type (quadrotor)", readonly=True)
        t.add("SYS_AUTOSTART", INT32, 4001, 0, 1e7, "airframe", readonly=True)
        t.add("SIM_MASS", REAL32, p.mass_kg, 0.1, 20.0, "plant mass (kg)")
        t.add("SIM_JX", REAL32, p.jx_kgm2, 1e-4, 1.0, "plant inertia Jx (kg m2)")
        t.add("SIM_JY", REAL32, p.jy_kgm2, 1e-4, 1.0, "plant inertia Jy (kg m2)")
        t.add("SIM_JZ", REAL32, p.jz_kgm2, 1e-4, 1.0, "plant inertia Jz (kg m2)")
        t.add("SIM_ARM_L", REAL32, p.arm_m, 0.01, 2.0, "arm length (m)", readonly=True)
        t.add(
            "SIM_THRUST_MAX",
            REAL32,
            v.thrust_max_n,
            1.0,
            500.0,
            "thrust full scale (N)",
            readonly=True,
        )
        t.add(
            "SIM_NOISE_ANG",
            REAL32,
            self.cfg.sensor.angle_std_rad,
            0,
            1,
            "angle noise std before the per-axis factors (rad)",
            readonly=True,
        )
        t.add("SIM_DT", REAL32, self.dt, 1e-5, 0.01, "physics step (s)", readonly=True)
        return t

    def _param_changed(self, name: str, value: float) -> None:
        physical = {
            "SIM_MASS": "mass_kg",
            "SIM_JX": "jx_kgm2",
            "SIM_JY": "jy_kgm2",
            "SIM_JZ": "jz_kgm2",
        }
        if name in physical:
            try:
                self.plant.set_physical(physical[name], value)
            except ValueError as exc:  # a backend whose physics cannot change in flight
                self._statustext(SEV_WARNING, str(exc)[:50])

    def _param_value(self, name: str) -> Any:
        return self.param_server.value_msg(name)

    # ------------------------------------------------------------------ stream rates
    def _set_rate(self, msgid: int, hz: float) -> None:
        if hz <= 0:
            self.intervals[msgid] = 0
            return
        n = max(1, round(1.0 / (min(hz, MAX_RATE_HZ) * self.dt)))
        self.intervals[msgid] = n
        # on the stream's grid; at boot (nothing scheduled yet) the first sample is at t = 0
        self.next_due[msgid] = (self.steps // n + 1) * n if msgid in self.next_due else 0

    # ------------------------------------------------------------------ physics + telemetry
    def control_kind(self) -> tuple[int, np.ndarray]:
        """What the motors are driven by now."""
        if not self.armed or self.terminated:
            return SP_OFF, np.zeros(N_SP)
        main, sub = self.mode
        if main == OFFBOARD and self.offboard_sp.kind != SP_OFF:
            return self.offboard_sp.kind, self.offboard_sp.values
        if main == AUTO and sub in (SUB_LAND, SUB_RTL):
            return SP_LAND, np.array([0.0, self.hold_psi, 0.0, 0.0])
        return SP_HOLD, np.array([self.hold_z, self.hold_psi, 0.0, 0.0])

    def advance(self, n_steps: int) -> bool:
        """Run ``n_steps`` physics steps, emitting telemetry at its instants. False if the
        plant's state blew up (the vehicle then reports a crash and disarms)."""
        end = self.steps + n_steps
        ok = True
        while self.steps < end:
            nxt = min(
                [end]
                + [d for m, d in self.next_due.items() if self.intervals.get(m) and d > self.steps]
            )
            m = max(1, nxt - self.steps)
            kind, sp = self.control_kind()
            if not self.plant.step(kind, sp, m):
                ok = False
                self._crash()
            self.steps += m
            if self.faults is not None and self.armed:
                self._plant_events()
            self._battery(m * self.dt)
            self._supervise(m * self.dt)
            self._emit_due()
        return ok

    def flight_t(self) -> float:
        """Seconds since arming (-1 while disarmed): the clock of sensor and plant faults."""
        return self.now - self.armed_at_s if self.armed else -1.0

    def _plant_events(self) -> None:
        assert self.faults is not None
        t = self.flight_t()
        for e in self.faults.events_due(t):
            try:
                self.plant.set_physical(e.parameter, e.value)
            except ValueError as exc:
                self._event("fault", f"plant fault refused: {exc}"[:50], SEV_WARNING)
                continue
            self.faults.applied.append(
                {"t_s": round(t, 4), "parameter": e.parameter, "value": e.value}
            )
            self._event("fault", f"Fault: {e.parameter} = {e.value:g}", SEV_WARNING)

    def _crash(self) -> None:
        self.armed = False
        self.terminated = True
        self._event("crash", "Simulation diverged: vehicle lost", SEV_CRITICAL)
        self.plant.reset(PREFLIGHT_STREAM)

    def _emit_due(self) -> None:
        """Queue every stream due at this instant: the heartbeat first, then EMIT_ORDER."""
        f = self.faults
        drop = f is not None and f.dropped(self.steps, self.flight_t())
        for mid in (tm.HEARTBEAT, *tm.EMIT_ORDER):
            if self.intervals.get(mid) and self.next_due.get(mid, 0) <= self.steps:
                if not (drop and mid in STATE_STREAMS):
                    self.outbox.append(self.make_message(mid))
                self.next_due[mid] = self._next_slot(mid)

    def _default_rate(self, mid: int) -> float:
        """The configured (or fixed) rate of a stream in Hz; 0 for on-request messages."""
        if mid in STREAM_RATE_FIELDS:
            return float(getattr(self.v, STREAM_RATE_FIELDS[mid]))
        return FIXED_STREAMS.get(mid, 0.0)

    def _last_thrust_n(self) -> float:
        """Thrust (N) of the last offboard setpoint: values[0] for actuator set-points
        ([F, τx, τy, τz]), values[3] for attitude and rates ([.., .., .., F])."""
        sp = self.offboard_sp
        if sp.kind == SP_OFF:
            return 0.0
        return float(sp.values[0] if sp.kind == SP_ACTUATOR else sp.values[3])

    def _next_slot(self, mid: int) -> int:
        """The next instant of a stream on its own grid (multiples of its interval since
        boot), so emission instants never drift off the control-period grid."""
        n = self.intervals[mid]
        return (self.steps // n + 1) * n

    def _heartbeat_msg(self) -> Any:
        status = 4 if self.armed else 3  # MAV_STATE_ACTIVE / STANDBY
        if self.terminated:
            status = 6  # MAV_STATE_EMERGENCY
        return tm.heartbeat(self.mav, self.base_mode(), self.custom_mode(), status)

    def _heartbeat(self) -> None:
        """An extra heartbeat now (a mode or arming change is announced at once)."""
        self.outbox.append(self._heartbeat_msg())

    def make_message(self, mid: int) -> Any:
        """One telemetry message of id ``mid`` for the present instant."""
        if mid == tm.HEARTBEAT:
            return self._heartbeat_msg()
        meas = self.plant.measurement()
        if self.faults is not None:
            meas = self.faults.measurement(self.steps, self.flight_t(), meas)
        if mid == tm.ATTITUDE:
            if self.truth_log is not None and self.armed:
                self.truth_log.append((self.t_ms(), *self.plant.truth()))
            return tm.attitude(self.mav, self.t_ms(), meas)
        if mid == tm.ATTITUDE_QUATERNION:
            return tm.attitude_quaternion(self.mav, self.t_ms(), meas)
        if mid == tm.LOCAL_POSITION_NED:
            return tm.local_position(self.mav, self.t_ms(), meas)
        if mid == tm.GLOBAL_POSITION_INT:
            home = (self.v.home_lat_deg, self.v.home_lon_deg, self.v.home_alt_m)
            return tm.global_position(self.mav, self.t_ms(), meas, home)
        if mid == tm.ALTITUDE:
            return tm.altitude_msg(self.mav, self.t_us(), meas, self.v.home_alt_m)
        if mid == tm.HIGHRES_IMU:
            return tm.highres_imu(
                self.mav, self.t_us(), meas, self.plant.thrust_n(), self.cfg.plant.mass_kg
            )
        if mid == tm.SYS_STATUS:
            v, a = self.battery_va()
            return tm.sys_status(
                self.mav, self.armable()[0], int(v * 1000), int(a * 100), self.battery_remaining()
            )
        if mid == tm.EXTENDED_SYS_STATE:
            return self.mav.extended_sys_state_encode(0, self.landed_state())
        if mid == tm.BATTERY_STATUS:
            v, a = self.battery_va()
            return tm.battery(
                self.mav, self.v.battery_cells, v, a, self.used_mah, self.battery_remaining()
            )
        if mid == tm.HOME_POSITION:
            return self._home_position()
        raise KeyError(mid)

    def landed_state(self) -> int:
        if self.landed:
            return LANDED_ON_GROUND
        if self.armed and self.mode in ((AUTO, SUB_LAND), (AUTO, SUB_RTL)):
            return LANDED_LANDING
        return LANDED_IN_AIR

    def _home_position(self) -> Any:
        v = self.v
        return self.mav.home_position_encode(
            int(v.home_lat_deg * 1e7),
            int(v.home_lon_deg * 1e7),
            int(v.home_alt_m * 1000),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            self.t_us(),
        )

    # ------------------------------------------------------------------ battery model
    def battery_va(self) -> tuple[float, float]:
        """A 4S LiPo: open-circuit voltage falling with use, sag with current."""
        frac = self.battery_remaining() / 100.0
        current = 0.5 + 0.6 * self.plant.thrust_n() ** 1.5 / 10.0 if self.armed else 0.5
        v_cell = 3.5 + 0.7 * frac - 0.002 * current
        return v_cell * self.v.battery_cells, current

    def battery_remaining(self) -> int:
        return max(0, round(100.0 * (1.0 - self.used_mah / self.v.battery_capacity_mah)))

    def _battery(self, h: float) -> None:
        self.used_mah += self.battery_va()[1] * h / 3.6

    # ------------------------------------------------------------------ supervision
    def _supervise(self, h: float) -> None:
        x = self.plant.truth()
        z, vz = float(x[6]), float(x[7])
        if self.armed:
            if z > 0.15:
                self.took_off = True
                self.landed = False
                self.landed_for_s = 0.0
            elif z < 0.05 and abs(vz) < 0.3:
                self.landed_for_s += h
                if not self.landed and self.landed_for_s >= 0.5:
                    self.landed = True
                    self._event("landed", "Landing detected")
            t_arm = self.now - self.armed_at_s
            dl = self.params.value("COM_DISARM_LAND")
            if self.landed and self.took_off and dl >= 0 and self.landed_for_s >= dl + 0.5:
                self._disarm("Disarmed by landing")
            pf = self.params.value("COM_DISARM_PRFLT")
            if self.armed and not self.took_off and pf > 0 and t_arm >= pf:
                self._disarm("Disarmed: no takeoff")
        if self.mode[0] == OFFBOARD:
            loss_t = self.params.value("COM_OF_LOSS_T")
            if self.now - self.offboard_sp.t_s > loss_t:
                self._offboard_lost()

    def _offboard_lost(self) -> None:
        act = int(self.params.value("COM_OBL_RC_ACT"))
        name, mode = LOSS_ACTIONS.get(act, LOSS_ACTIONS[0])
        self.failsafes.append(
            {
                "t_s": self.now,  # not rounded: age > timeout holds exactly as tested
                "last_setpoint_s": self.offboard_sp.t_s,
                "timeout_s": float(self.params.value("COM_OF_LOSS_T")),
                "action": name,
            }
        )
        self._event("offboard_lost", f"Failsafe: offboard lost, activating {name}", SEV_CRITICAL)
        self.hold_z = max(0.0, float(self.plant.truth()[6]))
        self.hold_psi = float(self.plant.truth()[4])
        if mode is None:
            self.mode = (AUTO, SUB_LOITER)
            if act == 6:
                self.terminated = True
            self._disarm("Failsafe: " + name)
        else:
            self.mode = mode
        self._heartbeat()

    def _disarm(self, why: str) -> None:
        if not self.armed:
            return
        self.armed = False
        self._event("disarmed", why, SEV_INFO)
        self._heartbeat()

    def _arm(self) -> None:
        self.armed = True
        self.flights += 1
        self.took_off = False
        self.landed = True
        self.landed_for_s = 0.0
        self.armed_at_s = self.now
        self.hold_z = 0.0
        self.hold_psi = 0.0
        # A new flight: the plant restarts from the configured initial state on a fresh
        # random stream, as a batch run with this seed does (flight n: stream n - 1).
        self.plant.reset(self.flights - 1)
        if self.faults is not None:
            self.faults.on_arm(self.flights - 1)
        self._event("armed", "Armed by external command")
        self._heartbeat()
        # The flight's first sample, at its t = 0, so a controller's first step sees it.
        for mid in tm.EMIT_ORDER[:6]:
            if self.intervals.get(mid):
                self.outbox.append(self.make_message(mid))

    # ------------------------------------------------------------------ input
    def handle(self, f: Frame) -> None:
        """Act on one decoded frame from a client."""
        name = f.msg.get_type()
        h = getattr(self, "_on_" + name.lower(), None)
        if h is None:
            self.rejects[f"unhandled {name}"] += 1
            return
        self.handled[name] += 1
        try:
            h(f)
        except Exception as exc:  # a field no check foresaw: count it, keep flying
            self.rejects[f"error handling {name}: {type(exc).__name__}"] += 1

    def _for_us(self, f: Frame, ts: int, tc: int | None) -> bool:
        if ts not in (0, self.sysid) or (tc is not None and tc not in (0, self.compid)):
            self.rejects["addressed to another system/component"] += 1
            return False
        return True

    def _on_heartbeat(self, f: Frame) -> None:
        pass

    def _on_set_actuator_control_target(self, f: Frame) -> None:
        m = f.msg
        if not self._for_us(f, m.target_system, m.target_component):
            return
        if m.group_mlx != 0:
            self.rejects["actuator group other than 0"] += 1
            return
        c = [float(v) for v in m.controls[:4]]
        if not _finite(*c):
            self.rejects["non-finite setpoint"] += 1
            return
        if any(abs(v) > 1.0 + 1e-6 for v in c[:3]) or not -1e-6 <= c[3] <= 1.0 + 1e-6:
            self.rejects["actuator setpoint out of range"] += 1
            return
        tmax = self.v.torque_max
        u = np.array([c[3] * self.v.thrust_max_n, c[0] * tmax[0], c[1] * tmax[1], c[2] * tmax[2]])
        self._setpoint(SP_ACTUATOR, u)

    def _on_set_attitude_target(self, f: Frame) -> None:
        m = f.msg
        if not self._for_us(f, m.target_system, m.target_component):
            return
        mask = int(m.type_mask)
        q = [float(v) for v in m.q]
        rates = [float(m.body_roll_rate), float(m.body_pitch_rate), float(m.body_yaw_rate)]
        if mask & 32:  # THRUST_BODY_SET: the extension pymavlink's common.xml lacks
            tb = thrust_body(f)
            if not _finite(*tb):
                self.rejects["non-finite setpoint"] += 1
                return
            thrust = -tb[2]
        elif mask & 64:  # keep the thrust of the last setpoint, whatever its kind
            thrust = self._last_thrust_n() / self.v.thrust_max_n
        else:
            thrust = float(m.thrust)
        if not _finite(thrust, *rates, *(q if not mask & 128 else [])):
            self.rejects["non-finite setpoint"] += 1
            return
        if not -1e-6 <= thrust <= 1.0 + 1e-6:
            self.rejects["thrust out of range"] += 1
            return
        f_n = min(max(thrust, 0.0), 1.0) * self.v.thrust_max_n
        if not mask & 128:
            n = math.sqrt(sum(v * v for v in q))
            if not 0.9 < n < 1.1:
                self.rejects["attitude quaternion not unit"] += 1
                return
            phi, th, psi = quaternion_to_euler(*(v / n for v in q))
            self._setpoint(SP_ATTITUDE, np.array([phi, th, psi, f_n]))
            return
        if any(abs(r) > 50.0 for r in rates):
            self.rejects["body rate out of range"] += 1
            return
        for bit, i in ((1, 0), (2, 1), (4, 2)):
            if mask & bit:
                rates[i] = 0.0
        self._setpoint(SP_RATES, np.array([rates[0], rates[1], rates[2], f_n]))

    def _setpoint(self, kind: int, values: np.ndarray) -> None:
        t = self.now
        if t - self.stream_last_s > STREAM_GAP_S:
            self.stream_start_s = t
        self.stream_last_s = t
        self.offboard_sp = Setpoint(kind, values, t)

    @property
    def setpoint_kind(self) -> str:
        return SP_NAMES[self.offboard_sp.kind]

    # ------------------------------------------------------------------ commands
    def _ack(self, f: Frame, command: int, result: int) -> None:
        self.outbox.append(self.mav.command_ack_encode(command, result, 0, 0, f.sysid, f.compid))

    def _on_command_long(self, f: Frame) -> None:
        m = f.msg
        self._command(
            f,
            m.target_system,
            m.target_component,
            int(m.command),
            [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7],
        )

    def _on_command_int(self, f: Frame) -> None:
        m = f.msg
        self._command(
            f,
            m.target_system,
            m.target_component,
            int(m.command),
            [m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z],
        )

    def _command(self, f: Frame, ts: int, tc: int, cmd: int, p: list[float]) -> None:
        if not self._for_us(f, ts, tc):
            return
        handler = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            M.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_message_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda f, p: self._send_once(
                f, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            ),
            M.MAV_CMD_GET_HOME_POSITION: lambda f, p: self._send_once(
                f, M.MAV_CMD_GET_HOME_POSITION, M.MAVLINK_MSG_ID_HOME_POSITION
            ),
            M.MAV_CMD_NAV_LAND: self._cmd_land,
        }.get(cmd)
        if handler is None:
            self.rejects["unsupported command"] += 1
            self._ack(f, cmd, MAV_RESULT_UNSUPPORTED)
            return
        handler(f, p)

    def _cmd_arm(self, f: Frame, p: list[float]) -> None:
        if not _finite(p[0]) or p[0] not in (0.0, 1.0):
            self._ack(f, M.MAV_CMD_COMPONENT_ARM_DISARM, MAV_RESULT_DENIED)
            self.rejects["arm: param1 not 0 or 1"] += 1
            return
        force = _finite(p[1]) and int(p[1]) == px4.FORCE_MAGIC
        if p[0] == 1.0:
            if self.armed:
                self._ack(f, M.MAV_CMD_COMPONENT_ARM_DISARM, MAV_RESULT_ACCEPTED)
                return
            ok, why = self.armable()
            if not ok and not (force and self.landed):
                self._ack(f, M.MAV_CMD_COMPONENT_ARM_DISARM, MAV_RESULT_DENIED)
                self._event("arm_denied", f"Arming denied: {why}", SEV_CRITICAL)
                return
            self._ack(f, M.MAV_CMD_COMPONENT_ARM_DISARM, MAV_RESULT_ACCEPTED)
            self._arm()
        else:
            if not self.armed:
                self._ack(f, M.MAV_CMD_COMPONENT_ARM_DISARM, MAV_RESULT_ACCEPTED)
                return
            if not self.landed and not force:
                self._ack(f, M.MAV_CMD_COMPONENT_ARM_DISARM, MAV_RESULT_DENIED)
                self._event("disarm_denied", "Disarming denied: not landed", SEV_CRITICAL)
                return
            self._ack(f, M.MAV_CMD_COMPONENT_ARM_DISARM, MAV_RESULT_ACCEPTED)
            self._disarm("Disarmed by external command")

    def _try_mode(self, main: int, sub: int) -> tuple[int, str]:
        if (main, sub) not in MODE_NAMES:
            if main == AUTO and sub == 0:
                sub = SUB_LOITER
            else:
                return MAV_RESULT_DENIED, f"mode {main}/{sub} unknown"
        if main in NEEDS_RC:
            return MAV_RESULT_DENIED, "no manual control input"
        if main == OFFBOARD and not self.stream_ok():
            return MAV_RESULT_DENIED, "no offboard setpoint stream"
        if main == AUTO and sub == SUB_TAKEOFF:
            return MAV_RESULT_DENIED, "takeoff not supported, use OFFBOARD"
        if (main, sub) != self.mode:
            x = self.plant.truth()
            self.hold_z = max(0.0, float(x[6])) if not self.landed else 0.0
            self.hold_psi = float(x[4])
            self.mode = (main, sub)
            self._event("mode", f"Mode {MODE_NAMES[(main, sub)]}")
            self._heartbeat()
        return MAV_RESULT_ACCEPTED, ""

    def _cmd_set_mode(self, f: Frame, p: list[float]) -> None:
        if not _finite(p[0], p[1], p[2]) or not int(p[0]) & 1:
            self._ack(f, M.MAV_CMD_DO_SET_MODE, MAV_RESULT_DENIED)
            self.rejects["set mode without custom-mode bit"] += 1
            return
        res, why = self._try_mode(int(p[1]), int(p[2]))
        self._ack(f, M.MAV_CMD_DO_SET_MODE, res)
        if res != MAV_RESULT_ACCEPTED:
            self._statustext(SEV_CRITICAL, f"Switching mode denied: {why}")

    def _on_set_mode(self, f: Frame) -> None:
        m = f.msg
        if not self._for_us(f, m.target_system, None):
            return
        if not m.base_mode & 1:
            self.rejects["set mode without custom-mode bit"] += 1
            return
        cm = int(m.custom_mode)
        res, why = self._try_mode((cm >> 16) & 0xFF, (cm >> 24) & 0xFF)
        if res != MAV_RESULT_ACCEPTED:
            self._statustext(SEV_CRITICAL, f"Switching mode denied: {why}")

    def _cmd_land(self, f: Frame, p: list[float]) -> None:
        if not self.armed:
            self._ack(f, M.MAV_CMD_NAV_LAND, MAV_RESULT_DENIED)
            return
        res, _ = self._try_mode(AUTO, SUB_LAND)
        self._ack(f, M.MAV_CMD_NAV_LAND, res)

    def _cmd_message_interval(self, f: Frame, p: list[float]) -> None:
        if not _finite(p[0], p[1]):
            self._ack(f, M.MAV_CMD_SET_MESSAGE_INTERVAL, MAV_RESULT_DENIED)
            return
        mid, us = int(p[0]), p[1]
        if mid not in STREAM_RATE_FIELDS and mid not in FIXED_STREAMS and mid != tm.HOME_POSITION:
            self._ack(f, M.MAV_CMD_SET_MESSAGE_INTERVAL, MAV_RESULT_DENIED)
            return
        if us == 0:
            hz = self._default_rate(mid)
        elif us < 0:
            hz = 0.0
        else:
            hz = 1e6 / us
        if hz > MAX_RATE_HZ:
            self._ack(f, M.MAV_CMD_SET_MESSAGE_INTERVAL, MAV_RESULT_DENIED)
            self._statustext(SEV_WARNING, f"interval {us:.0f} us below 1000 us")
            return
        self._set_rate(mid, hz)
        self._ack(f, M.MAV_CMD_SET_MESSAGE_INTERVAL, MAV_RESULT_ACCEPTED)

    def _cmd_request_message(self, f: Frame, p: list[float]) -> None:
        if not _finite(p[0]):
            self._ack(f, M.MAV_CMD_REQUEST_MESSAGE, MAV_RESULT_DENIED)
            return
        self._send_once(f, M.MAV_CMD_REQUEST_MESSAGE, int(p[0]))

    def _send_once(self, f: Frame, cmd: int, mid: int) -> None:
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._ack(f, cmd, MAV_RESULT_ACCEPTED)
            self.outbox.append(self._autopilot_version())
            return
        if mid in tm.EMIT_ORDER or mid == tm.HEARTBEAT:
            self._ack(f, cmd, MAV_RESULT_ACCEPTED)
            self.outbox.append(self.make_message(mid))
            return
        self._ack(f, cmd, MAV_RESULT_UNSUPPORTED)

    def _autopilot_version(self) -> Any:
        # MAVLINK2 | PARAM_FLOAT | COMMAND_INT | SET_ATTITUDE_TARGET | SET_ACTUATOR_TARGET |
        # PARAM_ENCODE_BYTEWISE (PX4 sends INT32 parameters bytewise).
        caps = 0x2000 | 0x2 | 0x8 | 0x80 | 0x400 | 0x800
        sw = (1 << 24) | (14 << 16) | (0 << 8) | 0xFF  # reports itself as 1.14.0 release
        return self.mav.autopilot_version_encode(
            caps, sw, 0, 0, 0, b"quadmrac", b"\0" * 8, b"\0" * 8, 0, 0, 0x51D0
        )

    # ------------------------------------------------------------------ other messages
    def _param_reply(self, r: ParamReply) -> None:
        self.outbox.extend(r.messages)
        if r.reject is not None:
            self.rejects[r.reject] += 1
        if r.statustext is not None:
            self._statustext(SEV_WARNING, r.statustext)

    def _on_param_request_list(self, f: Frame) -> None:
        if self._for_us(f, f.msg.target_system, f.msg.target_component):
            self._param_reply(self.param_server.request_list())

    def _on_param_request_read(self, f: Frame) -> None:
        if self._for_us(f, f.msg.target_system, f.msg.target_component):
            self._param_reply(self.param_server.request_read(f.msg))

    def _on_param_set(self, f: Frame) -> None:
        if self._for_us(f, f.msg.target_system, f.msg.target_component):
            self._param_reply(self.param_server.set(f.msg))

    def _on_timesync(self, f: Frame) -> None:
        m = f.msg
        if m.tc1 == 0:
            self.outbox.append(self.mav.timesync_encode(self.t_us() * 1000, m.ts1))

    def _on_ping(self, f: Frame) -> None:
        # PX4 answers a broadcast ping (MAVSDK measures link latency with them) and
        # ignores the replies addressed to others.
        m = f.msg
        if m.target_system == 0 and m.target_component == 0:
            self.outbox.append(self.mav.ping_encode(m.time_usec, m.seq, f.sysid, f.compid))

    def _on_mission_request_list(self, f: Frame) -> None:
        if self._for_us(f, f.msg.target_system, f.msg.target_component):
            self.outbox.append(self.mav.mission_count_encode(f.sysid, f.compid, 0, 0))

    def _on_file_transfer_protocol(self, f: Frame) -> None:
        # No MAVFTP here: NAK(FileNotFound) makes MAVProxy fall back to PARAM_REQUEST_LIST.
        req = bytes(f.msg.payload)
        seq = req[0] | (req[1] << 8) if len(req) > 1 else 0
        # Header: seq u16, session, opcode (129 NAK), size, req_opcode, burst_complete,
        # padding, offset u32; then data[0] = error code 10 (FileNotFound).
        session = req[2] if len(req) > 2 else 0
        req_opcode = req[3] if len(req) > 3 else 0
        head = bytes([(seq + 1) & 0xFF, ((seq + 1) >> 8) & 0xFF, session, 129, 1, req_opcode])
        nak = head + bytes(6) + bytes([10]) + bytes(251 - 13)
        self.outbox.append(self.mav.file_transfer_protocol_encode(0, f.sysid, f.compid, list(nak)))

    def _on_request_data_stream(self, f: Frame) -> None:
        pass  # PX4 ignores this ArduPilot-era request; rates come from SET_MESSAGE_INTERVAL

    def _on_system_time(self, f: Frame) -> None:
        pass

    def _on_manual_control(self, f: Frame) -> None:
        pass
