"""The vehicle's navigation wired to its state: the navigator's flight tasks
(:mod:`sim_bridge.navigator`) started on mode changes and ticked at 50 Hz, their events
turned into mode changes and MISSION_CURRENT / MISSION_ITEM_REACHED, the compiled position
controller's parameters kept current, and the mission protocol's messages
(:mod:`sim_bridge.missions`) answered on the link they came on.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common.codec import Frame
from sim_bridge import modes
from sim_bridge import navigator as nv
from sim_bridge.inner_loops import SP_TRAJECTORY
from sim_bridge.position_control import params_vector

if TYPE_CHECKING:
    from sim_bridge.autopilot import Autopilot

M = mavlink


class Navigation:
    """Navigation and missions of one vehicle."""

    def __init__(self, ap: Autopilot) -> None:
        self.ap = ap

    def navigating(self) -> bool:
        return self.ap.armed and self.ap.mode in modes.NAVIGATOR

    def position_control_ready(self) -> None:
        """Parameters into the compiled controller when they changed; its integrators
        cleared when it takes over from another kind of control."""
        if self.ap._pc_dirty:
            hover = self.ap.plant.hover_thrust_n() / self.ap.v.thrust_max_n
            self.ap.plant.set_position_control(
                params_vector(self.ap.params.value, self.ap.v.thrust_max_n, hover)
            )
            self.ap._pc_dirty = False
        if self.ap._last_kind != SP_TRAJECTORY:
            self.ap.plant.reset_position_control()

    def nav_state(self) -> nv.State:
        x = self.ap.plant.truth()
        h = self.ap.plant.horizontal()
        return nv.State(
            pos=np.array([h[0], h[1], -x[6]]),
            vel=np.array([h[2], h[3], -x[7]]),
            yaw=float(x[4]),
            landed=self.ap.landed,
            t_s=self.ap.now,
            armed_s=self.ap.now - self.ap.armed_at_s if self.ap.armed else 0.0,
            xy_valid=self.ap.readiness().local_position,
        )

    def tick(self) -> None:
        """The navigator's and the mission manager's tick (50 Hz)."""
        for msg in self.ap.missions.timer(self.ap.now):
            self.ap._broadcast(msg)
        if not self.navigating():
            return
        self.ap.nav_sp = self.ap.nav.update(self.nav_state())
        for kind, seq in self.ap.nav.take_events():
            self.nav_event(kind, seq)

    def nav_event(self, kind: str, seq: int) -> None:
        if kind == "takeoff_done":
            after = modes.HOLD
            if self.ap.params.value("COM_TAKEOFF_ACT") == 1 and self.ap.missions.valid():
                after = modes.MISSION
            self.ap._enter(after, user=True)
        elif kind == "current":
            self.ap.missions.current = seq
            self.ap._broadcast(self.make_mission_current())
        elif kind == "reached":
            self.ap._broadcast(self.ap.mav.mission_item_reached_encode(seq))
        elif kind == "finished":
            self.ap.mission_complete = True
            self.ap._broadcast(self.make_mission_current())
            if not self.ap.landed and self.ap.mode == modes.MISSION:
                self.ap._enter(modes.HOLD, user=True)
        elif kind == "rtl":
            self.ap.mission_complete = True
            self.ap._broadcast(self.make_mission_current())
            self.ap._enter(modes.RTL, user=True)

    def make_mission_current(self) -> Any:
        n = len(self.ap.missions.mission)
        if n == 0:
            state = M.MISSION_STATE_NO_MISSION
        elif self.ap.mission_complete:
            state = M.MISSION_STATE_COMPLETE
        elif self.ap.mode == modes.MISSION and self.ap.armed:
            state = M.MISSION_STATE_ACTIVE
        else:
            state = M.MISSION_STATE_NOT_STARTED
        mode = 1 if self.ap.mode == modes.MISSION else 2
        return self.ap.mav.mission_current_encode(self.ap.missions.current, n, state, mode)

    def start_task(self) -> None:
        """Begin the flight task of the present mode (on entering it, or arming in it)."""
        s = self.nav_state()
        mode = self.ap.mode
        if mode == modes.HOLD:
            self.ap.nav.hold(s)
        elif mode == modes.TAKEOFF:
            alt, xy = self.ap.takeoff_request or (-self.ap.params.value("MIS_TAKEOFF_ALT"), None)
            self.ap.takeoff_request = None
            self.ap.nav.takeoff(s, alt, xy)
        elif mode == modes.LAND:
            self.ap.nav.land(s)
        elif mode == modes.RTL:
            self.ap.nav.rtl(s)
        elif mode == modes.MISSION:
            self.ap.mission_complete = False
            self.ap.nav.mission(s, self.ap.missions.mission, self.ap.missions.current)
            for kind, seq in self.ap.nav.take_events():
                self.nav_event(kind, seq)
        else:
            self.ap.nav.task = "idle"
        self.ap.nav_sp = self.ap.nav.update(s) if self.navigating() else None

    def mission_reply(self, msgs: list[Any]) -> None:
        for m in msgs:
            self.ap._reply(m)

    def on_mission_count(self, f: Frame) -> None:
        m = f.msg
        if self.ap._for_us(f, m.target_system, m.target_component):
            self.mission_reply(
                self.ap.missions.on_count(
                    f.sysid, f.compid, int(m.count), m.mission_type, self.ap.now
                )
            )

    def on_mission_item_int(self, f: Frame) -> None:
        m = f.msg
        if self.ap._for_us(f, m.target_system, m.target_component):
            self.mission_reply(self.ap.missions.on_item(f.sysid, f.compid, m, self.ap.now, False))

    def on_mission_item(self, f: Frame) -> None:
        m = f.msg
        if self.ap._for_us(f, m.target_system, m.target_component):
            self.mission_reply(self.ap.missions.on_item(f.sysid, f.compid, m, self.ap.now, True))

    def on_mission_request_list(self, f: Frame) -> None:
        m = f.msg
        if self.ap._for_us(f, m.target_system, m.target_component):
            self.mission_reply(self.ap.missions.on_request_list(f.sysid, f.compid, m.mission_type))

    def on_mission_request_int(self, f: Frame) -> None:
        m = f.msg
        if self.ap._for_us(f, m.target_system, m.target_component):
            self.mission_reply(self.ap.missions.on_request_item(f.sysid, f.compid, m, False))

    def on_mission_request(self, f: Frame) -> None:
        m = f.msg
        if self.ap._for_us(f, m.target_system, m.target_component):
            self.mission_reply(self.ap.missions.on_request_item(f.sysid, f.compid, m, True))

    def on_mission_clear_all(self, f: Frame) -> None:
        m = f.msg
        if self.ap._for_us(f, m.target_system, m.target_component):
            self.mission_reply(self.ap.missions.on_clear_all(f.sysid, f.compid, m.mission_type))

    def on_mission_set_current(self, f: Frame) -> None:
        m = f.msg
        if self.ap._for_us(f, m.target_system, m.target_component):
            if self.ap.missions.set_current(int(m.seq)) and self.ap.mode == modes.MISSION:
                self.start_task()
            self.ap._broadcast(self.make_mission_current())

    def on_mission_ack(self, f: Frame) -> None:
        pass  # the end of a download: nothing to do
