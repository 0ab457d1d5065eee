"""The vehicle's telemetry messages, built from its state at the present instant: the
plant's measurement through the sensor faults, the horizontal state, the home position,
status and battery (the message layouts are :mod:`sim_bridge.telemetry`'s). A message due
on both links at one instant is built once.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sim_bridge import telemetry as tm
from sim_bridge.inner_loops import SP_TRAJECTORY

if TYPE_CHECKING:
    from sim_bridge.autopilot import Autopilot

M = mavlink


class Reports:
    """Telemetry of one vehicle."""

    def __init__(self, ap: Autopilot) -> None:
        self.ap = ap
        self._cache_step = -1
        self._truth_step = -1  # the instant whose true state was logged last
        self._cache: dict[int, Any] = {}
        self._att: tuple[float, ...] | None = None

    def invalidate(self) -> None:
        """The state changed within the instant (an arming restarted the plant): build
        afresh."""
        self._cache_step = -1
        self._truth_step = -1

    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        """This instant's estimate: measurement and horizontal state, computed once."""
        if self._cache_step != self.ap.steps:
            self._cache_step = self.ap.steps
            self._cache = {}
            self._meas = self.ap.measurement()
            self._h = self.ap.horizontal()
            self._att = None
        return self._meas, self._h

    def adopt(self, meas: np.ndarray, h: np.ndarray) -> None:
        """This instant's estimate as the in-flight path measured it for the frames it
        packed (sim_bridge/steady_period.py): later requests within the instant are built
        from it, as they would be from the general path's cache."""
        self._cache_step = self.ap.steps
        self._cache = {}
        # not copied: the path's own array, rewritten only when it packs its next instant
        # (by then this cache is stale: another step); h is the plant's, copied
        self._meas = meas
        self._h = h[:4].copy()
        self._att = None

    def _attitude(self) -> tuple[float, ...]:
        """The attitude streams' values this instant (tm.attitude_fields), computed once."""
        if self._att is None:
            self._att = tm.attitude_fields(self._meas)
        return self._att

    def make_message(self, mid: int) -> Any:
        """One telemetry message of id ``mid`` for the present instant (built once per
        instant: both links send the same bytes)."""
        self._state()
        msg = self._cache.get(mid)
        if msg is None:
            msg = self._build(mid)
            self._cache[mid] = msg
        return msg

    def note_truth(self) -> None:
        """The plant's true state beside this instant's ATTITUDE, in flight (``sim
        --truth``: what the estimate is compared with); once per instant, however many
        links send it and whoever builds it (the in-flight path packs its own)."""
        if self.ap.truth_log is not None and self.ap.armed and self._truth_step != self.ap.steps:
            self._truth_step = self.ap.steps
            self.ap.truth_log.append(self.ap.t_ms(), self.ap.plant.truth())

    def _build(self, mid: int) -> Any:
        if mid == tm.HEARTBEAT:
            return self.ap._heartbeat_msg()
        if mid == tm.SYS_STATUS:
            v, a = self.ap.battery_va()
            return tm.sys_status(
                self.ap.mav,
                self.ap.arming_denied() is None,
                self.ap.injected.unhealthy,
                int(v * 1000),
                int(a * 100),
                self.ap.battery_remaining(),
            )
        if mid == tm.EXTENDED_SYS_STATE:
            return self.ap.mav.extended_sys_state_encode(0, self.ap.landed_state())
        if mid == tm.BATTERY_STATUS:
            v, a = self.ap.battery_va()
            return tm.battery(
                self.ap.mav,
                self.ap.v.battery_cells,
                v,
                a,
                self.ap.used_mah,
                self.ap.battery_remaining(),
            )
        if mid == tm.HOME_POSITION:
            return self._home_position()
        if mid == tm.MISSION_CURRENT:
            return self.ap.navigation.make_mission_current()
        meas, h = self._state()
        home_alt = self.ap.v.home_alt_m
        if mid == tm.ATTITUDE:
            self.note_truth()
            return tm.attitude(self.ap.t_ms(), self._attitude())
        if mid == tm.LOCAL_POSITION_NED:
            return tm.local_position(self.ap.t_ms(), meas.tolist(), h.tolist())
        if mid == tm.ATTITUDE_QUATERNION:
            return tm.attitude_quaternion(self.ap.t_ms(), self._attitude())
        if mid == tm.GLOBAL_POSITION_INT:
            return tm.global_position(
                self.ap.mav, self.ap.t_ms(), meas, h, self.ap.latlon(h), home_alt
            )
        if mid == tm.ALTITUDE:
            return tm.altitude_msg(self.ap.mav, self.ap.t_us(), meas, home_alt)
        if mid == tm.HIGHRES_IMU:
            return tm.highres_imu(
                self.ap.t_us(),
                self._attitude(),
                float(meas[6]),
                self.ap.plant.thrust_n(),
                self.ap.params.value("SIM_MASS"),  # the plant's mass as set now
                home_alt,
            )
        if mid == tm.GPS_RAW_INT:
            x = self.ap.plant.truth()  # a GPS measures where the vehicle is, not the estimate
            ht = self.ap.plant.horizontal()
            return tm.gps_raw(
                self.ap.mav,
                self.ap.t_us(),
                self.ap.latlon(ht),
                home_alt + float(x[6]),
                ht,
                float(x[7]),
                not self.ap.injected.gps_off,
            )
        if mid == tm.VFR_HUD:
            thr = self.ap.plant.thrust_n() / self.ap.v.thrust_max_n
            return tm.vfr_hud(self.ap.mav, meas, h, home_alt + float(meas[6]), thr)
        if mid == tm.ODOMETRY:
            return tm.odometry(self.ap.mav, self.ap.t_us(), meas, h)
        if mid == tm.POSITION_TARGET_LOCAL_NED:
            return self._position_target()
        raise KeyError(mid)

    def _position_target(self) -> Any:
        """The trajectory setpoint the position controller flies (type_mask: the fields
        it does not control), as PX4's POSITION_TARGET_LOCAL_NED stream."""
        kind, sp = self.ap.control_kind()
        nan = math.nan
        vals = [nan] * 11 if kind != SP_TRAJECTORY else [float(v) for v in sp[:11]]
        mask = 0
        for i, v in enumerate(vals[:9]):
            if not math.isfinite(v):
                mask |= 1 << i
        if not math.isfinite(vals[9]):
            mask |= 1024
        if not math.isfinite(vals[10]):
            mask |= 2048
        return self.ap.mav.position_target_local_ned_encode(
            self.ap.t_ms(), M.MAV_FRAME_LOCAL_NED, mask, *vals
        )

    def _home_position(self) -> Any:
        v = self.ap.v
        return self.ap.mav.home_position_encode(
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
            self.ap.t_us(),
        )
