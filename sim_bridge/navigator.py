"""The flight tasks of PX4's navigator modes, without I/O: HOLD, AUTO.TAKEOFF, AUTO.LAND,
AUTO.RTL, DO_REPOSITION (goto) and AUTO.MISSION turned into a trajectory setpoint for the
position controller, ticked by the autopilot on its clock.

Follows the structure of src/modules/navigator/ (loiter.cpp, takeoff.cpp, land.cpp,
rtl_direct.cpp, mission.cpp) and the flight tasks of src/modules/flight_mode_manager/
(FlightTaskAuto, Takeoff.cpp) with two simplifications (docs/vehicle.md): the trajectory
is a kinematic "carrot" that moves toward the target with PX4's speed and acceleration
limits (MPC_XY_CRUISE, MPC_ACC_HOR, MPC_Z_V_AUTO_*, MPC_TKO_SPEED) instead of PX4's
jerk-limited generator, and the carrot waits while the vehicle is more than MPC_XY_ERR_MAX
(2 m) behind it, as PX4's does.

Positions are local NED about home (the take-off point, where the plant starts each
flight); global targets are projected with PX4's map projection about home.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sim_bridge import missions as ms
from sim_bridge.geo import MapProjection
from sim_bridge.inner_loops import N_SP
from sim_bridge.position_control import TS_ACC, TS_POS, TS_TILT, TS_VEL, TS_YAW

TICK_S = 0.02  # the navigator and flight tasks run at 50 Hz (PX4: navigator 20 Hz, tasks
# at the estimator rate); the position controller below them at vehicle.position_period_s
XY_ERR_MAX = 2.0  # MPC_XY_ERR_MAX default: the carrot waits beyond this tracking error
ACC_Z = 3.0  # vertical acceleration of the carrot (MPC_ACC_DOWN_MAX default)
YAW_ALIGN_M = 2.0  # below this horizontal distance the heading is not turned to the target


@dataclass
class State:
    """What the navigator sees of the vehicle (NED, about home)."""

    pos: np.ndarray
    vel: np.ndarray
    yaw: float
    landed: bool
    t_s: float  # vehicle time
    armed_s: float  # seconds since arming
    xy_valid: bool = True  # a horizontal position estimate (no GPS: False)


@dataclass
class Carrot:
    """A point moving toward ``target`` within speed and acceleration limits; the setpoint
    is its position with its velocity as feed-forward."""

    pos: np.ndarray
    vel: np.ndarray
    target: np.ndarray
    v_xy: float
    v_up: float
    v_dn: float
    acc_xy: float
    ff: float = 1.0  # share of the velocity fed forward (0 while the carrot waits)

    def step(self, h: float, vehicle: np.ndarray) -> None:
        d = self.target - self.pos
        dxy = math.hypot(d[0], d[1])
        want = np.zeros(3)
        if dxy > 1e-6:
            sp = min(self.v_xy, math.sqrt(2.0 * self.acc_xy * dxy))
            want[0], want[1] = sp * d[0] / dxy, sp * d[1] / dxy
        dz = d[2]
        vmax = self.v_dn if dz > 0 else self.v_up
        want[2] = math.copysign(min(vmax, math.sqrt(2.0 * ACC_Z * abs(dz))), dz)
        dv = want[:2] - self.vel[:2]
        n = math.hypot(dv[0], dv[1])
        lim = self.acc_xy * h
        if n > lim:
            dv *= lim / n
        self.vel[:2] += dv
        dvz = want[2] - self.vel[2]
        self.vel[2] += max(-ACC_Z * h, min(ACC_Z * h, dvz))
        # PX4's trajectory waits for a vehicle that lags too far behind (MPC_XY_ERR_MAX).
        lag = math.hypot(self.pos[0] - vehicle[0], self.pos[1] - vehicle[1])
        scale = 1.0 if lag <= XY_ERR_MAX else max(0.0, 1.0 - (lag - XY_ERR_MAX))
        self.ff = scale  # a waiting carrot does not pull the vehicle on by feed-forward
        self.pos += self.vel * h * scale
        # never overshoot the target
        if math.hypot(*(self.target[:2] - self.pos[:2])) < 1e-3 and dxy < 0.05:
            self.pos[:2] = self.target[:2]
            self.vel[:2] = 0.0


@dataclass
class Limits:
    cruise: float
    acc: float
    up: float
    dn: float


Event = tuple[str, int]  # ("takeoff_done" | "reached" | "current" | "finished" |
# "rtl" | "landed_done", seq)


@dataclass
class Navigator:
    """Flight tasks of the navigator modes; ``param`` reads the vehicle's parameters."""

    param: Callable[[str], float]
    home: MapProjection
    home_alt_m: float
    task: str = "idle"
    carrot: Carrot | None = None
    yaw_sp: float = 0.0
    phase: str = ""
    phase_t: float = 0.0
    hold_until: float = -1.0
    land_xy: np.ndarray = field(default_factory=lambda: np.zeros(2))
    cruise_override: float = -1.0  # DO_CHANGE_SPEED / reposition speed
    takeoff_alt: float = 0.0  # NED z target of a takeoff
    events: list[Event] = field(default_factory=list)
    mission_seq: int = -1
    mission_items: list[ms.Item] = field(default_factory=list)
    jumps: dict[int, int] = field(default_factory=dict)
    next_hold: np.ndarray | None = None  # where HOLD holds after a takeoff

    # ------------------------------------------------------------------ helpers
    def limits(self) -> Limits:
        cruise = self.param("MPC_XY_CRUISE")
        if self.cruise_override > 0:
            cruise = min(self.cruise_override, self.param("MPC_XY_VEL_MAX"))
        return Limits(
            cruise, self.param("MPC_ACC_HOR"), self.param("MPC_Z_V_AUTO_UP"),
            self.param("MPC_Z_V_AUTO_DN"),
        )  # fmt: skip

    def _carrot(self, s: State, target: np.ndarray, lim: Limits) -> None:
        c = self.carrot
        if c is None:
            c = Carrot(s.pos.copy(), s.vel.copy(), target.copy(), 0, 0, 0, 1)
            self.carrot = c
        c.target = target.astype(float).copy()
        c.v_xy, c.v_up, c.v_dn, c.acc_xy = lim.cruise, lim.up, lim.dn, lim.acc

    def local_of(self, lat: float, lon: float, alt: float, frame: int) -> np.ndarray:
        """NED about home of a global point; ``frame`` GLOBAL* (AMSL) or *RELATIVE_ALT*."""
        n, e = self.home.project(lat, lon)
        rel = alt if frame in (3, 6) else alt - self.home_alt_m
        return np.array([n, e, -rel])

    def _sp(self, yaw: float, tilt: float = math.nan) -> np.ndarray:
        sp = np.full(N_SP, math.nan)
        assert self.carrot is not None
        sp[TS_POS : TS_POS + 3] = self.carrot.pos
        sp[TS_VEL : TS_VEL + 3] = self.carrot.vel * self.carrot.ff
        sp[TS_YAW] = yaw
        sp[TS_TILT] = tilt
        return sp

    def _turn_toward(self, s: State, target: np.ndarray) -> None:
        """Heading toward the target (MPC_YAW_MODE 0), at most MPC_YAWRAUTO_MAX."""
        d = target[:2] - s.pos[:2]
        if math.hypot(d[0], d[1]) < YAW_ALIGN_M:
            return
        want = math.atan2(d[1], d[0])
        err = (want - self.yaw_sp + math.pi) % (2 * math.pi) - math.pi
        step = math.radians(self.param("MPC_YAWRAUTO_MAX")) * TICK_S
        self.yaw_sp += max(-step, min(step, err))

    def stopping_point(self, s: State) -> np.ndarray:
        acc = self.param("MPC_ACC_HOR")
        v = s.vel
        p = s.pos.copy()
        p[:2] += v[:2] * math.hypot(v[0], v[1]) / (2.0 * acc)
        p[2] += v[2] * abs(v[2]) / (2.0 * ACC_Z)
        return p

    # ------------------------------------------------------------------ entering tasks
    def hold(self, s: State, at: np.ndarray | None = None) -> None:
        """Brake and hold the stopping point (or ``at``)."""
        self.task = "hold"
        self.phase = ""
        if at is None and self.next_hold is not None:
            at = self.next_hold
        else:
            self.carrot = None
        self.next_hold = None
        self.yaw_sp = s.yaw if self.carrot is None else self.yaw_sp
        self._carrot(s, self.stopping_point(s) if at is None else at, self.limits())

    def reposition(self, s: State, target: np.ndarray, speed: float, yaw: float) -> None:
        self.cruise_override = speed if speed > 0 else -1.0
        self.task = "goto"
        self.phase = ""
        self.carrot = None
        self.yaw_sp = s.yaw if math.isnan(yaw) else yaw
        self._carrot(s, target, self.limits())

    def takeoff(self, s: State, alt_ned: float, xy: np.ndarray | None = None) -> None:
        self.task = "takeoff"
        self.carrot = None
        self.yaw_sp = s.yaw
        self.takeoff_alt = alt_ned
        target = np.array([s.pos[0], s.pos[1], alt_ned]) if xy is None else np.r_[xy, alt_ned]
        self.phase = "spoolup"
        lim = self.limits()
        speed = min(self.param("MPC_TKO_SPEED"), lim.up)
        self._carrot(s, target, Limits(lim.cruise, lim.acc, speed, lim.dn))
        assert self.carrot is not None
        self.carrot.pos[2] = min(s.pos[2], 0.0)
        self.carrot.vel[:] = 0.0

    def land(self, s: State) -> None:
        self.task = "land"
        self.carrot = None
        self.yaw_sp = s.yaw
        self.land_xy = s.pos[:2].copy() if s.landed else self.stopping_point(s)[:2]
        self._carrot(s, np.r_[self.land_xy, s.pos[2]], self.limits())

    def rtl(self, s: State) -> None:
        """RTL_TYPE 0: climb to the return altitude (cone), fly home, descend to
        RTL_DESCEND_ALT, loiter RTL_LAND_DELAY (-1: forever), land (rtl_direct.cpp)."""
        self.task = "rtl"
        self.carrot = None
        self.yaw_sp = s.yaw
        self.cruise_override = -1.0
        dist = math.hypot(s.pos[0], s.pos[1])
        ret = self.param("RTL_RETURN_ALT")
        acc_rad = self.param("NAV_ACC_RAD")
        cone = self.param("RTL_CONE_ANG")
        if dist <= acc_rad:
            ret = min(ret, 2.0 * dist)
        elif cone > 0:
            ret = max(min(ret, dist / math.tan(math.radians(min(max(cone, 1), 89)))),
                      2.0 * acc_rad)  # fmt: skip
        ret = max(ret, -s.pos[2])  # never descend to the return altitude
        self.phase = "climb"
        stop = self.stopping_point(s)  # climb where the vehicle can stop, not behind it
        self._carrot(s, np.array([stop[0], stop[1], -ret]), self.limits())

    def mission(self, s: State, items: list[ms.Item], start: int) -> None:
        self.task = "mission"
        self.mission_items = items
        self.jumps = {}
        self.cruise_override = -1.0
        self.carrot = None
        self.yaw_sp = s.yaw
        self.mission_seq = -1
        self._begin_item(s, start)

    # ------------------------------------------------------------------ the tick
    def update(self, s: State) -> np.ndarray | None:
        """The trajectory setpoint for now (None: idle on the ground, motors at rest)."""
        t = self.task
        if t == "idle":
            return None
        if t == "takeoff":
            return self._tick_takeoff(s, done_event=True)
        if t == "land":
            return self._tick_land(s)
        if t == "rtl":
            return self._tick_rtl(s)
        if t == "mission":
            return self._tick_mission(s)
        if s.landed and t == "hold":
            return None  # HOLD on the ground idles (PX4: ready for takeoff, no thrust)
        assert self.carrot is not None
        self.carrot.step(TICK_S, s.pos)
        return self._sp(self.yaw_sp)

    def _tick_takeoff(self, s: State, done_event: bool) -> np.ndarray | None:
        c = self.carrot
        assert c is not None
        if self.phase == "spoolup":
            if s.armed_s < self.param("COM_SPOOLUP_TIME"):
                return None  # PX4: motors spin up before the climb
            self.phase = "climb"
            self.phase_t = s.t_s
        c.acc_xy = self.param("MPC_ACC_HOR")
        ramp = self.param("MPC_TKO_RAMP_T")
        # the climb rate ramps up over MPC_TKO_RAMP_T as PX4's takeoff state machine does
        c.step(TICK_S, s.pos)
        if ramp > 0 and c.vel[2] < 0:
            ramp_share = min(1.0, (s.t_s - self.phase_t + TICK_S) / max(ramp, 1e-3))
            c.vel[2] = max(c.vel[2], -c.v_up * ramp_share)
        tilt = math.radians(self.param("MPC_TILTMAX_LND"))
        if abs(s.pos[2] - self.takeoff_alt) < self.param("NAV_MC_ALT_RAD") and (
            abs(c.pos[2] - self.takeoff_alt) < 0.05
        ):
            if done_event:
                self.next_hold = c.target.copy()  # HOLD keeps the takeoff point
                self.events.append(("takeoff_done", 0))
            return self._sp(self.yaw_sp)
        return self._sp(self.yaw_sp, tilt)

    def land_speed(self, alt_up: float) -> float:
        """MPC_Z_V_AUTO_DN above MPC_LAND_ALT1, MPC_LAND_SPEED below MPC_LAND_ALT2,
        linear between (FlightTaskAuto's land speed)."""
        a1, a2 = self.param("MPC_LAND_ALT1"), self.param("MPC_LAND_ALT2")
        fast, slow = self.param("MPC_Z_V_AUTO_DN"), self.param("MPC_LAND_SPEED")
        if alt_up >= a1:
            return fast
        if alt_up <= a2 or a1 <= a2:
            return slow
        return slow + (fast - slow) * (alt_up - a2) / (a1 - a2)

    def _tick_land(self, s: State) -> np.ndarray | None:
        if s.landed:
            return None
        sp = np.full(N_SP, math.nan)
        if s.xy_valid:
            sp[TS_POS], sp[TS_POS + 1] = self.land_xy
        else:  # PX4's Descend: level, no horizontal control, down at the land speed
            sp[TS_ACC], sp[TS_ACC + 1] = 0.0, 0.0
        sp[TS_VEL + 2] = self.land_speed(-s.pos[2])
        sp[TS_YAW] = self.yaw_sp
        return sp

    def _tick_rtl(self, s: State) -> np.ndarray | None:
        c = self.carrot
        if self.phase == "land":
            if s.landed:
                return None
            return self._tick_land(s)
        assert c is not None
        c.step(TICK_S, s.pos)
        alt_rad = self.param("NAV_MC_ALT_RAD")
        if self.phase == "climb" and abs(s.pos[2] - c.target[2]) < alt_rad:
            self.phase = "return"
            c.target = np.array([0.0, 0.0, c.target[2]])
        elif self.phase == "return":
            self._turn_toward(s, c.target)
            if math.hypot(s.pos[0], s.pos[1]) < self.param("NAV_ACC_RAD") and (
                math.hypot(c.pos[0], c.pos[1]) < 0.05
            ):
                self.phase = "descend"
                z = max(c.target[2], -self.param("RTL_DESCEND_ALT"))
                c.target = np.array([0.0, 0.0, z])
        elif self.phase == "descend" and abs(s.pos[2] - c.target[2]) < alt_rad:
            self.phase = "loiter"
            self.phase_t = s.t_s
        elif self.phase == "loiter":
            delay = self.param("RTL_LAND_DELAY")
            if delay >= 0 and s.t_s - self.phase_t >= delay:
                self.phase = "land"
                self.land_xy = np.array([0.0, 0.0])
        return self._sp(self.yaw_sp)

    # ------------------------------------------------------------------ missions
    def _begin_item(self, s: State, seq: int) -> None:
        items = self.mission_items
        while True:
            if not 0 <= seq < len(items):
                self.events.append(("finished", seq))
                self.task = "hold"
                self.hold(s)
                return
            it = items[seq]
            if self.mission_seq != seq:
                self.mission_seq = seq
                self.events.append(("current", seq))
            c = it.command
            if c == ms.DO_CHANGE_SPEED:
                if it.param2 > 0:
                    self.cruise_override = it.param2
                self.events.append(("reached", seq))
                seq += 1
                continue
            if c == ms.DO_JUMP:
                left = self.jumps.get(seq, int(it.param2))
                if left != 0 and 0 <= int(it.param1) < len(items):
                    self.jumps[seq] = left - 1
                    seq = int(it.param1)
                    continue
                self.events.append(("reached", seq))
                seq += 1
                continue
            if c not in ms.NAV_COMMANDS:
                self.events.append(("reached", seq))  # accepted, nothing to fly here
                seq += 1
                continue
            break
        self.phase = "item"
        self.hold_until = -1.0
        if it.command == ms.NAV_RTL:
            self.events.append(("rtl", seq))
            return
        if it.command == ms.NAV_DELAY:
            self.phase = "delay"
            self.hold_until = s.t_s + max(it.param1, 0.0)
            self._carrot(s, s.pos.copy(), self.limits())
            return
        target = self.local_of(it.lat_deg, it.lon_deg, it.z, it.frame)
        if it.command == ms.NAV_TAKEOFF or s.landed:
            # PX4 climbs first when the mission starts on the ground (mission.cpp)
            alt = max(-target[2], self.param("MIS_TAKEOFF_ALT"))
            self.takeoff(s, -alt)
            self.task = "mission"
            self.phase = "takeoff" if it.command == ms.NAV_TAKEOFF else "climb_first"
            return
        if it.command == ms.NAV_LAND:
            if it.x == 0 and it.y == 0:
                target[:2] = s.pos[:2]
            target[2] = s.pos[2]  # fly over the landing point at the present altitude
        self._carrot(s, target, self.limits())

    def _tick_mission(self, s: State) -> np.ndarray | None:
        items = self.mission_items
        seq = self.mission_seq
        if not 0 <= seq < len(items):
            return None
        it = items[seq]
        if self.phase in ("takeoff", "climb_first"):
            sp = self._tick_takeoff(s, done_event=False)
            assert self.carrot is not None
            if abs(s.pos[2] - self.takeoff_alt) < self.param("NAV_MC_ALT_RAD") and (
                abs(self.carrot.pos[2] - self.takeoff_alt) < 0.05
            ):
                if self.phase == "takeoff":
                    self.events.append(("reached", seq))
                    self._begin_item(s, seq + 1)
                else:
                    self._begin_item(s, seq)  # now airborne: fly the item itself
                    self.phase = "item"
            return sp
        if self.phase == "landing":
            if s.landed:
                if self.task == "mission":
                    self.events.append(("reached", seq))
                    self.events.append(("finished", seq + 1))
                    self.task = "idle"
                return None
            return self._tick_land(s)
        assert self.carrot is not None
        self.carrot.step(TICK_S, s.pos)
        if self.phase == "delay":
            if s.t_s >= self.hold_until:
                self.events.append(("reached", seq))
                self._begin_item(s, seq + 1)
            return self._sp(self.yaw_sp)
        target = self.carrot.target
        if not math.isfinite(it.param4) or it.command != ms.NAV_WAYPOINT:
            self._turn_toward(s, target)
        else:
            self.yaw_sp = math.radians(it.param4)
        acc_rad = it.param2 if it.command == ms.NAV_WAYPOINT and it.param2 > 0 else None
        if acc_rad is None:
            acc_rad = self.param("NAV_ACC_RAD")
        d_xy = math.hypot(*(target[:2] - s.pos[:2]))
        d_z = abs(target[2] - s.pos[2])
        if self.hold_until < 0 and d_xy < acc_rad and d_z < self.param("NAV_MC_ALT_RAD"):
            if it.command == ms.NAV_LAND:
                self.phase = "landing"
                self.land_xy = target[:2].copy()
                return self._tick_land(s)
            if it.command == ms.NAV_LOITER_UNLIM:
                self.hold_until = math.inf
            else:
                wait = it.param1 if it.command in (ms.NAV_WAYPOINT, ms.NAV_LOITER_TIME) else 0
                self.hold_until = s.t_s + max(wait, 0.0)
        if self.hold_until >= 0 and s.t_s >= self.hold_until:
            self.events.append(("reached", seq))
            self._begin_item(s, seq + 1)
        return self._sp(self.yaw_sp)

    def take_events(self) -> list[Event]:
        ev, self.events = self.events, []
        return ev
