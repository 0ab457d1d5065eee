"""A PX4-like vehicle without I/O: modes, arming, OFFBOARD rules, failsafe, parameters,
commands and telemetry, on the simulation clock.

The server feeds it decoded frames (:meth:`Autopilot.handle`, with the link they came on)
and advances it (:meth:`Autopilot.advance`); it queues outgoing messages per link in
:attr:`Autopilot.outbox` (the onboard link, PX4's 14580) and :attr:`Autopilot.gcs_outbox`
(the ground-station link, PX4's 18570). Time is the count of physics steps since boot, so a
test drives it on a virtual clock and two lockstep runs are identical.

What PX4 does is decided in small modules: :mod:`sim_bridge.modes` (mode rules),
:mod:`sim_bridge.offboard_setpoints` (setpoint decoding), :mod:`sim_bridge.streams`
(per-link rates), :mod:`sim_bridge.vehicle_params` (the parameter table),
:mod:`sim_bridge.failure_injection` (MAV_CMD_INJECT_FAILURE). This class holds the state
and wires them.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common import px4
from quadmrac_offboard.common.codec import Frame
from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.params import ParamReply, ParamServer
from quadmrac_offboard.common.px4 import AUTO, OFFBOARD, POSCTL, SUB_LAND, SUB_RTL, Mode
from sim_bridge import failure_injection as fi
from sim_bridge import modes
from sim_bridge import navigator as nv
from sim_bridge import offboard_setpoints as osp
from sim_bridge import telemetry as tm
from sim_bridge.geo import MapProjection
from sim_bridge.inner_loops import (
    N_SP,
    SP_ACTUATOR,
    SP_ATTITUDE,
    SP_NAMES,
    SP_OFF,
    SP_TRAJECTORY,
)
from sim_bridge.missions import MissionManager
from sim_bridge.offboard_setpoints import Setpoint
from sim_bridge.plant_backend import PREFLIGHT_STREAM, PlantBackend
from sim_bridge.position_control import TS_POS, TS_VEL
from sim_bridge.streams import GCS_RATES, StreamSchedule, onboard_rates
from sim_bridge.truth_log import TruthLog
from sim_bridge.vehicle_commands import Commands
from sim_bridge.vehicle_faults import VehicleFaults
from sim_bridge.vehicle_navigation import Navigation
from sim_bridge.vehicle_params import make_table
from sim_bridge.vehicle_report import Reports

M = mavlink
# the setpoint the in-flight path takes (fly_steady counts it as handle() would)
STEADY_SETPOINT_NAME = M.MAVLink_set_actuator_control_target_message.msgname
MODE_NAMES = modes.MODE_NAMES
ACCEPTED = M.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = M.MAV_RESULT_DENIED
UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED
FAILED = M.MAV_RESULT_FAILED
SEV_CRITICAL, SEV_WARNING, SEV_INFO = (
    M.MAV_SEVERITY_CRITICAL,
    M.MAV_SEVERITY_WARNING,
    M.MAV_SEVERITY_INFO,
)
LANDED_ON_GROUND = M.MAV_LANDED_STATE_ON_GROUND
LANDED_IN_AIR = M.MAV_LANDED_STATE_IN_AIR
LANDED_LANDING = M.MAV_LANDED_STATE_LANDING
LINK_ONBOARD, LINK_GCS = 0, 1
MAX_RATE_HZ = 1000.0
STATE_STREAMS = tm.STATE_STREAMS
GLOBAL_STREAMS = frozenset({tm.GLOBAL_POSITION_INT})  # need a global position estimate


@dataclass
class FlightEvent:
    t_s: float
    kind: str
    text: str


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


class Autopilot:
    """The vehicle's logic over a :class:`PlantBackend`; no sockets, no wall clock."""

    def __init__(
        self,
        cfg: ExperimentConfig,
        plant: PlantBackend,
        faults: VehicleFaults | None = None,
        gcs_link: bool = False,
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
        self.outbox: list[Any] = []  # onboard link
        self.gcs_outbox: list[Any] = []  # ground-station link (when gcs_link)
        self.links = [StreamSchedule(onboard_rates(self.v), self.dt)]
        if gcs_link:
            self.links.append(StreamSchedule(GCS_RATES, self.dt))
        self._rx_link = LINK_ONBOARD
        # With a TruthLog here, each ATTITUDE of a flight adds (time_boot_ms, true state):
        # what the sensors reported beside what the plant did (``sim --truth``).
        self.truth_log: TruthLog | None = None
        self.rejects: Counter[str] = Counter()
        self.handled: Counter[str] = Counter()
        self._handlers: dict[int, tuple[str, Callable[[Frame], None] | None]] = {}
        self.events: list[FlightEvent] = []
        self.armed = False
        self.mode: Mode = modes.BOOT_MODE
        self.mode_after_disarm: Mode = modes.BOOT_MODE
        self.in_failsafe = False
        self.flights = 0
        self.offboard_sp = Setpoint()
        self.landed = True
        self.took_off = False
        self.landed_for_s = 0.0
        self.armed_at_s = 0.0
        self.used_mah = 0.0
        self.terminated = False
        self.injected = fi.Injected(seed=cfg.run.seed)
        self.home = MapProjection(self.v.home_lat_deg, self.v.home_lon_deg)
        self.commands = Commands(self)
        self.reports = Reports(self)
        self.navigation = Navigation(self)
        self.params = make_table(cfg, self.dt, self._param_changed)
        self.param_server = ParamServer(self.params, self.mav, px4=True)
        self.missions = MissionManager(self.mav)
        self.nav = nv.Navigator(self.params.value, self.home, self.v.home_alt_m)
        self.nav_sp: np.ndarray | None = None
        self.nav_every = max(1, round(nv.TICK_S / self.dt))
        self.takeoff_request: tuple[float, np.ndarray | None] | None = None
        self.mission_complete = False
        self._pc_dirty = True
        self._last_kind = SP_OFF
        self._params_untransmitted: list[Any] = []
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
        return modes.mode_name(self.mode)

    def custom_mode(self) -> int:
        return px4.custom_mode(self.mode)

    def base_mode(self) -> int:
        return modes.base_mode_flags(self.mode, self.armed, self.offboard_sp.attitude_controlled)

    @property
    def intervals(self) -> dict[int, int]:
        """The onboard link's stream intervals (physics steps; 0 = off)."""
        return self.links[LINK_ONBOARD].intervals

    def offboard_signal(self) -> bool:
        """A setpoint newer than COM_OF_LOSS_T (offboardCheck.cpp: no minimum duration or
        rate; one fresh setpoint is enough)."""
        sp = self.offboard_sp
        if sp.kind == SP_OFF or self.now - sp.t_s > self.params.value("COM_OF_LOSS_T"):
            return False
        if sp.kind == SP_TRAJECTORY and (self.injected.gps_off or self.injected.estimator_off):
            # a position or velocity setpoint needs that estimate valid (offboardCheck.cpp)
            return not any(np.isfinite(sp.values[TS_POS : TS_VEL + 3]))
        return True

    def readiness(self) -> modes.Readiness:
        inj = self.injected
        return modes.Readiness(
            local_position=not (inj.gps_off or inj.estimator_off),
            global_position=not (inj.gps_off or inj.estimator_off),
            altitude=not inj.estimator_off,
            home=True,
            offboard_signal=self.offboard_signal(),
            mission_valid=self.missions.valid(),
        )

    def arming_denied(self) -> str | None:
        """Why arming would be refused now (PX4's HealthAndArmingChecks), or None."""
        if self.terminated:
            return "flight termination active"
        if not self.landed:
            return "vehicle not landed"
        if self.battery_remaining() < 10:
            return "battery low"
        inj = self.injected
        if inj.unhealthy & (tm.GYRO | tm.ACCEL | tm.MAG | tm.BARO):
            return "sensor failure"
        if inj.gps_off and self.params.value("COM_ARM_WO_GPS") == 0:
            return "no GPS fix"
        if self.mode in modes.PREVENTS_ARMING:
            return "mode not suitable for arming"
        why = modes.why_cannot_run(self.mode, self.readiness())
        return why

    def armable(self) -> tuple[bool, str]:
        why = self.arming_denied()
        return why is None, why or ""

    def _event(self, kind: str, text: str, severity: int = SEV_INFO) -> None:
        self.events.append(FlightEvent(self.now, kind, text))
        self._statustext(severity, text)

    def _statustext(self, severity: int, text: str) -> None:
        self._broadcast(self.mav.statustext_encode(severity, text.encode()[:50]))

    # ------------------------------------------------------------------ links
    def _box(self, link: int) -> list[Any]:
        return self.outbox if link == LINK_ONBOARD else self.gcs_outbox

    def _reply(self, msg: Any) -> None:
        """To the link the message being handled came on."""
        self._box(self._rx_link).append(msg)

    def _broadcast(self, msg: Any) -> None:
        for i in range(len(self.links)):
            self._box(i).append(msg)

    # ------------------------------------------------------------------ parameters
    def _param_changed(self, name: str, value: float) -> None:
        self._pc_dirty = True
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

    # ------------------------------------------------------------------ physics + telemetry
    def control_kind(self) -> tuple[int, np.ndarray]:
        """What the motors are driven by now."""
        if not self.armed or self.terminated:
            return SP_OFF, np.zeros(N_SP)
        if self.mode == modes.OFFBOARD_MODE and self.offboard_sp.kind != SP_OFF:
            sp = self.offboard_sp
            if not sp.complete:
                # mc_pos_control's failsafe for an incomplete setpoint: stop and wait
                return SP_TRAJECTORY, self._stop_setpoint()
            return sp.kind, sp.values
        if self.nav_sp is not None:
            return SP_TRAJECTORY, self.nav_sp
        return SP_OFF, np.zeros(N_SP)

    def _stop_setpoint(self) -> np.ndarray:
        sp = np.full(N_SP, math.nan)
        sp[TS_VEL : TS_VEL + 3] = 0.0
        return sp

    def advance(self, n_steps: int, emit_end: bool = True) -> bool:
        """Run ``n_steps`` physics steps, emitting telemetry at its instants (at the last
        one only with ``emit_end``). False if the plant's state blew up (the vehicle then
        reports a crash and disarms)."""
        end = self.steps + n_steps
        ok = True
        while self.steps < end:
            nxt = end
            for s in self.links:
                d = s.next_instant(self.steps)
                if d is not None and d < nxt:
                    nxt = d
            ticking = self.navigation.navigating() or self.missions.upload is not None
            if ticking:
                nxt = min(nxt, (self.steps // self.nav_every + 1) * self.nav_every)
            m = max(1, nxt - self.steps)
            kind, sp = self.control_kind()
            if kind == SP_TRAJECTORY:
                self.navigation.position_control_ready()
            self._last_kind = kind
            if not self.plant.step(kind, sp, m):
                ok = False
                self._crash()
            self.steps += m
            if self.faults is not None and self.armed:
                self._plant_events()
            self._battery(m * self.dt)
            self._supervise(m * self.dt)
            if ticking and self.steps % self.nav_every == 0:
                self.navigation.tick()
            if emit_end or self.steps < end:
                self._emit_due()
        return ok

    def steady_flight(self) -> bool:
        """Whether an actuator setpoint now would advance the next stretch as
        :meth:`fly_steady` does (the vehicle's in-flight path, sim_bridge/steady_period.py):
        armed in OFFBOARD on actuator setpoints, the last one from an earlier instant; no
        fault profile, injected failure, navigation, mission upload or parameter
        broadcast pending. What advance() and _emit_due() would do beyond that is then
        none of their branches."""
        inj = self.injected
        sp = self.offboard_sp
        if not self.armed or self.terminated or self.mode != modes.OFFBOARD_MODE:
            return False
        if sp.kind != SP_ACTUATOR or sp.t_s == self.now:
            return False
        if self.faults is not None or inj.faults_engine is not None:
            return False
        if inj.estimator_off or inj.gps_off or inj.mavlink_off:
            return False
        if self._params_untransmitted:
            return False
        return not (self.navigation.navigating() or self.missions.upload is not None)

    def fly_steady(self, values: np.ndarray, n: int) -> list[list[int]]:
        """The accepted actuator setpoint ``values`` handled, then ``n`` steps advanced,
        under :meth:`steady_flight`: the calls handle() and advance() make in that case,
        in their order. The streams due at the end are returned per link, not built (the
        caller packs them, or queues them with :meth:`queue_streams`). A stretch with a
        stream due within it (a ground station's, off the control period's grid) is
        advance()'s, which queues those."""
        self.handled[STEADY_SETPOINT_NAME] += 1
        self._setpoint(SP_ACTUATOR, values)
        steps = self.steps
        split = False
        for s in self.links:
            if not s.quiet_within(steps, steps + n):
                split = True
                break
        if split:
            self.advance(n, emit_end=False)
        else:
            self._last_kind = SP_ACTUATOR
            if not self.plant.step(SP_ACTUATOR, self.offboard_sp.values, n):
                self._crash()
            self.steps += n
            h = n * self.dt
            self._battery(h)
            self._supervise(h)
        return [s.due(self.steps) for s in self.links]

    def queue_streams(self, link: int, mids: list[int]) -> None:
        """The messages of streams ``mids`` for this instant, queued on ``link``."""
        box = self._box(link)
        for mid in mids:
            box.append(self.make_message(mid))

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
        """Queue every stream due at this instant on each link: the heartbeat first, then
        EMIT_ORDER. A message due on both links is built once."""
        if self._params_untransmitted:
            for msg in self._params_untransmitted:
                self._broadcast(msg)
            self._params_untransmitted = []
        f = self.faults
        drop = f is not None and f.dropped(self.steps, self.flight_t())
        inj = self.injected
        vf = inj.faults_engine
        drop = drop or (vf is not None and vf.dropped(self.steps, self.now))
        drop = drop or inj.estimator_off
        for i, sched in enumerate(self.links):
            box = self._box(i)
            for mid in sched.due(self.steps):
                if drop and mid in STATE_STREAMS:
                    continue
                if mid in GLOBAL_STREAMS and inj.gps_off:
                    continue  # no global position estimate: PX4 stops publishing it
                if inj.mavlink_off:
                    continue
                box.append(self.make_message(mid))

    def _last_thrust_n(self) -> float:
        """Thrust (N) of the last offboard setpoint: values[0] for actuator set-points
        ([F, τx, τy, τz]), values[3] for attitude and rates ([.., .., .., F])."""
        sp = self.offboard_sp
        if sp.kind == SP_OFF:
            return 0.0
        return float(sp.values[0] if sp.kind == SP_ACTUATOR else sp.values[3])

    def system_status(self) -> int:
        if self.terminated:
            return M.MAV_STATE_FLIGHT_TERMINATION
        if self.armed:
            return M.MAV_STATE_CRITICAL if self.in_failsafe else M.MAV_STATE_ACTIVE
        return M.MAV_STATE_STANDBY if self.arming_denied() is None else M.MAV_STATE_UNINIT

    def _heartbeat_msg(self) -> Any:
        return tm.heartbeat(self.mav, self.base_mode(), self.custom_mode(), self.system_status())

    def _heartbeat(self) -> None:
        """An extra heartbeat now (a mode or arming change is announced at once)."""
        if not self.injected.mavlink_off:
            self._broadcast(self._heartbeat_msg())

    def measurement(self) -> np.ndarray:
        """What the estimator reports: the plant's measurement with the profile's and the
        injected sensor faults applied."""
        meas = self.plant.measurement()
        if self.faults is not None:
            meas = self.faults.measurement(self.steps, self.flight_t(), meas)
        vf = self.injected.faults_engine
        if vf is not None:
            meas = vf.measurement(self.steps, self.now, meas)
        return meas

    def horizontal(self) -> np.ndarray:
        """[north, east, v_north, v_east] (m, m/s) from the plant."""
        return self.plant.horizontal()

    def latlon(self, h: np.ndarray) -> tuple[float, float]:
        return self.home.reproject(float(h[0]), float(h[1]))

    def make_message(self, mid: int) -> Any:
        """One telemetry message of id ``mid`` for the present instant."""
        return self.reports.make_message(mid)

    def landed_state(self) -> int:
        if self.landed and not (self.armed and self.mode == modes.TAKEOFF):
            return LANDED_ON_GROUND
        if self.armed and self.mode == modes.TAKEOFF:
            return M.MAV_LANDED_STATE_TAKEOFF
        if self.armed and (
            self.mode == modes.LAND or (self.mode == modes.RTL and self.nav.phase == "land")
        ):
            return LANDED_LANDING
        return LANDED_IN_AIR

    # ------------------------------------------------------------------ battery model
    def battery_va(self) -> tuple[float, float]:
        """A 4S LiPo: open-circuit voltage falling with use, sag with current."""
        frac = self.battery_remaining() / 100.0
        current = self.battery_current()
        v_cell = 3.5 + 0.7 * frac - 0.002 * current
        return v_cell * self.v.battery_cells, current

    def battery_current(self) -> float:
        """A: 0.5 idle, rising with thrust^1.5 in flight."""
        return 0.5 + 0.6 * self.plant.thrust_n() ** 1.5 / 10.0 if self.armed else 0.5

    def battery_remaining(self) -> int:
        return max(0, round(100.0 * (1.0 - self.used_mah / self.v.battery_capacity_mah)))

    def _battery(self, h: float) -> None:
        self.used_mah += self.battery_current() * h / 3.6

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
            # (each parameter read only where its rule can act: this runs every advance)
            if self.landed and self.took_off:
                dl = self.params.value("COM_DISARM_LAND")
                if dl >= 0 and self.landed_for_s >= dl + 0.5:
                    self._disarm("Disarmed by landing")
            if self.armed and not self.took_off:
                pf = self.params.value("COM_DISARM_PRFLT")
                if pf > 0 and self.now - self.armed_at_s >= pf:
                    self._disarm("Disarmed: no takeoff")
        # PX4's failsafes act while armed only; disarmed, OFFBOARD simply waits.
        if self.armed and self.mode == modes.OFFBOARD_MODE and not self.offboard_signal():
            self._offboard_lost()
        elif (
            self.armed
            and self.mode in (modes.HOLD, modes.MISSION, modes.RTL, modes.TAKEOFF)
            and not self.readiness().local_position
        ):
            # position estimate lost (GPS failed): land without it, i.e. descend
            self.in_failsafe = True
            self._event("failsafe", "Failsafe: no position estimate, landing", SEV_CRITICAL)
            self._enter(modes.LAND)

    def _offboard_lost(self) -> None:
        act = int(self.params.value("COM_OBL_RC_ACT"))
        rcl = int(self.params.value("NAV_RCL_ACT"))
        name, mode = modes.offboard_loss_target(act, rcl, self.readiness())
        self.failsafes.append(
            {
                "t_s": self.now,  # not rounded: age > timeout holds exactly as tested
                "last_setpoint_s": self.offboard_sp.t_s,
                "timeout_s": float(self.params.value("COM_OF_LOSS_T")),
                "action": name,
            }
        )
        self._event("offboard_lost", f"Failsafe: offboard lost, activating {name}", SEV_CRITICAL)
        self.in_failsafe = True
        if mode is None:
            self._disarm("Failsafe: " + name)
            return
        if mode == modes.TERMINATED:
            self._terminate()
            return
        self._enter(mode)

    def reboot(self) -> None:
        """A reboot of the autopilot (disarmed only): boot mode, no termination, no failsafe,
        no offboard signal, injected failures cleared; parameters and stored missions kept
        (PX4 keeps them in flash). Simplified: time_boot_ms goes on (PX4's restarts)."""
        self.terminated = False
        self.in_failsafe = False
        self.mode = self.mode_after_disarm = modes.BOOT_MODE
        self.offboard_sp = Setpoint()
        self.injected = fi.Injected(seed=self.cfg.run.seed)
        self.nav.task = "idle"
        self.nav_sp = None
        self.plant.reset(PREFLIGHT_STREAM)
        self.reports.invalidate()
        self._event("reboot", "Rebooting autopilot", SEV_WARNING)
        self._heartbeat()

    def _terminate(self) -> None:
        self.terminated = True
        self.mode = modes.TERMINATED
        self._disarm("Flight termination")

    def _disarm(self, why: str) -> None:
        if not self.armed:
            return
        self.armed = False
        self.in_failsafe = False
        self.nav_sp = None
        self._event("disarmed", why, SEV_INFO)
        if self.mode != modes.TERMINATED and self.mode != self.mode_after_disarm:
            # PX4 (UserModeIntention::onDisarm): back to the last mode that does not
            # prevent arming, e.g. HOLD after an RTL or LAND that ended in a disarm.
            self.mode = self.mode_after_disarm
            self.events.append(FlightEvent(self.now, "mode_restored", f"Mode {self.mode_name}"))
        self._heartbeat()

    def _arm(self) -> None:
        self.armed = True
        self.flights += 1
        self.took_off = False
        self.landed = True
        self.landed_for_s = 0.0
        self.armed_at_s = self.now
        # A new flight: the plant restarts from the configured initial state on a fresh
        # random stream, as a batch run with this seed does (flight n: stream n - 1).
        self.plant.reset(self.flights - 1)
        self.reports.invalidate()
        self._pc_dirty = True
        self._last_kind = SP_OFF
        self._apply_motor_failures()
        if self.faults is not None:
            self.faults.on_arm(self.flights - 1)
        self._event("armed", "Armed by external command")
        self.mission_complete = False
        self.navigation.start_task()
        self._heartbeat()
        # The flight's first sample, at its t = 0, so a controller's first step sees it.
        for mid in tm.EMIT_ORDER[:6]:
            if self.intervals.get(mid) and not self.injected.mavlink_off:
                self.outbox.append(self.make_message(mid))

    def _apply_motor_failures(self) -> None:
        for i, eta in self.injected.motors.items():
            try:
                self.plant.set_physical(f"motor{i + 1}_efficiency", eta)
            except ValueError as exc:
                self._statustext(SEV_WARNING, str(exc)[:50])

    # ------------------------------------------------------------------ mode changes
    def _enter(self, mode: Mode, user: bool = False) -> None:
        """Switch to ``mode`` now (announced by a HEARTBEAT)."""
        if mode != self.mode:
            self.mode = mode
            if user:
                self.in_failsafe = False
                self._event("mode", f"Mode {modes.mode_name(mode)}")
            self.navigation.start_task()
            self._heartbeat()
        if user and mode not in modes.PREVENTS_ARMING and mode != modes.TAKEOFF:
            self.mode_after_disarm = mode

    def request_mode(self, mode: Mode) -> tuple[int, str]:
        """A user's mode change (UserModeIntention::change): disarmed, every mode is
        accepted; armed, only one that can run; nothing leaves TERMINATION."""
        if self.mode == modes.TERMINATED:
            return TEMPORARILY_REJECTED, "flight termination active"
        if self.armed and mode != self.mode:
            why = modes.why_cannot_run(mode, self.readiness())
            if why is not None:
                return TEMPORARILY_REJECTED, why
        self._enter(mode, user=True)
        return ACCEPTED, ""

    # ------------------------------------------------------------------ input
    def handle(self, f: Frame, link: int = LINK_ONBOARD) -> None:
        """Act on one decoded frame from a client, received on ``link``."""
        entry = self._handlers.get(f.msgid)
        if entry is None:
            entry = self._handlers[f.msgid] = self._handler_of(f.msg.get_type())
        name, h = entry
        if h is None:
            self.rejects[f"unhandled {name}"] += 1
            return
        self.handled[name] += 1
        self._rx_link = link if link < len(self.links) else LINK_ONBOARD
        try:
            h(f)
        except Exception as exc:  # a field no check foresaw: count it, keep flying
            self.rejects[f"error handling {name}: {type(exc).__name__}"] += 1
        finally:
            self._rx_link = LINK_ONBOARD

    def _handler_of(self, name: str) -> tuple[str, Callable[[Frame], None] | None]:
        """(message name, its handler or None), looked up once per message id."""
        h = getattr(self, "_on_" + name.lower(), None)
        if h is None:  # the mission protocol's messages
            h = getattr(self.navigation, "on_" + name.lower(), None)
        return name, h

    def _for_us(self, f: Frame, ts: int, tc: int | None) -> bool:
        if ts not in (0, self.sysid) or (tc is not None and tc not in (0, self.compid)):
            self.rejects["addressed to another system/component"] += 1
            return False
        return True

    def _on_heartbeat(self, f: Frame) -> None:
        pass

    def _accept_setpoint(self, f: Frame, decode: Callable[[], tuple[int, np.ndarray]]) -> None:
        try:
            kind, values = decode()
        except osp.Rejected as exc:
            self.rejects[str(exc)] += 1
            return
        self._setpoint(kind, values)

    def _on_set_actuator_control_target(self, f: Frame) -> None:
        m = f.msg
        if self._for_us(f, m.target_system, m.target_component):
            self._accept_setpoint(f, lambda: osp.actuator_target(m, self.v))

    def _on_set_attitude_target(self, f: Frame) -> None:
        m = f.msg
        if self._for_us(f, m.target_system, m.target_component):
            self._accept_setpoint(f, lambda: osp.attitude_target(f, self.v, self._last_thrust_n()))

    def _on_set_position_target_local_ned(self, f: Frame) -> None:
        m = f.msg
        if self._for_us(f, m.target_system, m.target_component):
            yaw = float(self.plant.truth()[4])
            self._accept_setpoint(f, lambda: osp.position_target(m, yaw))

    def _on_set_position_target_global_int(self, f: Frame) -> None:
        m = f.msg
        if self._for_us(f, m.target_system, m.target_component):
            yaw = float(self.plant.truth()[4])
            self._accept_setpoint(f, lambda: osp.position_target(m, yaw, self._global_to_local))

    def _global_to_local(self, lat: float, lon: float, alt: float, frame: int) -> Any:
        """NED about home, or None without a global reference (no GPS)."""
        if self.injected.gps_off:
            return None
        return self.nav.local_of(lat, lon, alt, frame)

    def _setpoint(self, kind: int, values: np.ndarray) -> None:
        complete = kind != SP_TRAJECTORY or osp.trajectory_valid(values)
        self.offboard_sp = Setpoint(
            kind, values, self.now, kind in (SP_ATTITUDE, SP_TRAJECTORY), complete
        )

    @property
    def setpoint_kind(self) -> str:
        return SP_NAMES[self.offboard_sp.kind]

    # ------------------------------------------------------------------ commands
    def _on_command_long(self, f: Frame) -> None:
        self.commands.on_command_long(f)

    def _on_command_int(self, f: Frame) -> None:
        self.commands.on_command_int(f)

    def _on_set_mode(self, f: Frame) -> None:
        self.commands.on_set_mode(f)

    def _ack(self, f: Frame, command: int, result: int) -> None:
        self._reply(self.mav.command_ack_encode(command, result, 0, 0, f.sysid, f.compid))

    # ------------------------------------------------------------------ other messages
    def _param_reply(self, r: ParamReply, broadcast: bool = False) -> None:
        for m in r.messages:
            (self._broadcast if broadcast else self._reply)(m)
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
            r = self.param_server.set(f.msg)
            self._param_reply(r)
            if r.reject is None and r.messages:
                # PX4 answers the set on its link, then sends the changed parameter again
                # on every link (mavlink_parameters.cpp send_untransmitted): how a GCS
                # learns what a companion set, and what MAVSDK's param subscriptions see.
                self._params_untransmitted.append(r.messages[0])

    def _on_timesync(self, f: Frame) -> None:
        m = f.msg
        if m.tc1 == 0:
            self._reply(self.mav.timesync_encode(self.t_us() * 1000, m.ts1))

    def _on_ping(self, f: Frame) -> None:
        # PX4 answers a broadcast ping (MAVSDK measures link latency with them) and
        # ignores the replies addressed to others.
        m = f.msg
        if m.target_system == 0 and m.target_component == 0:
            self._reply(self.mav.ping_encode(m.time_usec, m.seq, f.sysid, f.compid))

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
        self._reply(self.mav.file_transfer_protocol_encode(0, f.sysid, f.compid, list(nak)))

    def _on_request_data_stream(self, f: Frame) -> None:
        pass  # PX4 ignores this ArduPilot-era request; rates come from SET_MESSAGE_INTERVAL

    def _on_system_time(self, f: Frame) -> None:
        pass

    def _on_manual_control(self, f: Frame) -> None:
        pass  # not a manual control source here (docs/vehicle.md: no RC)


# Re-exported for tests and callers that name modes through this module.
__all__ = [
    "AUTO",
    "OFFBOARD",
    "POSCTL",
    "SUB_LAND",
    "SUB_RTL",
    "Autopilot",
    "FlightEvent",
    "Setpoint",
]
