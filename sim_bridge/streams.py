"""Telemetry stream schedules, one per MAVLink link, as PX4's mavlink instances keep them
(src/modules/mavlink/mavlink_main.cpp ``configure_streams_to_default``): each link has its
own rates, and SET_MESSAGE_INTERVAL changes the rates of the link it arrived on.

Instants are physics steps since boot; a stream of interval n steps is due at multiples of
n, so emission instants stay on the control-period grid and two runs are identical.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common.config import VehicleConfig
from sim_bridge import telemetry as tm

M = mavlink
MAX_RATE_HZ = 1000.0

# The onboard link's rates come from the [vehicle] config (configs/px4.toml holds PX4's
# ONBOARD set); stream id -> config field.
ONBOARD_FIELDS = {
    tm.ATTITUDE: "rate_attitude_hz",
    tm.ATTITUDE_QUATERNION: "rate_attitude_quaternion_hz",
    tm.LOCAL_POSITION_NED: "rate_local_position_hz",
    tm.GLOBAL_POSITION_INT: "rate_global_position_hz",
    tm.ALTITUDE: "rate_altitude_hz",
    tm.HIGHRES_IMU: "rate_highres_imu_hz",
    tm.GPS_RAW_INT: "rate_gps_raw_hz",
    tm.VFR_HUD: "rate_vfr_hud_hz",
    tm.ODOMETRY: "rate_odometry_hz",
    tm.SYS_STATUS: "rate_sys_status_hz",
    tm.EXTENDED_SYS_STATE: "rate_extended_sys_state_hz",
    tm.BATTERY_STATUS: "rate_battery_hz",
    tm.POSITION_TARGET_LOCAL_NED: "rate_position_target_hz",
}
FIXED = {
    tm.HEARTBEAT: 1.0,
    tm.HOME_POSITION: 0.5,  # as PX4's default streams: a late subscriber still gets home
    tm.MISSION_CURRENT: 1.0,  # the mission manager's periodic MISSION_CURRENT
}
# PX4's NORMAL mode (the GCS link on 18570 -> 14550), mavlink_main.cpp.
GCS_RATES = {
    tm.HEARTBEAT: 1.0,
    tm.SYS_STATUS: 1.0,
    tm.EXTENDED_SYS_STATE: 1.0,
    tm.ATTITUDE: 15.0,
    tm.GLOBAL_POSITION_INT: 5.0,
    tm.LOCAL_POSITION_NED: 1.0,
    tm.ALTITUDE: 1.0,
    tm.GPS_RAW_INT: 1.0,
    tm.HOME_POSITION: 0.5,
    tm.BATTERY_STATUS: 0.5,
    tm.VFR_HUD: 4.0,
    tm.POSITION_TARGET_LOCAL_NED: 1.5,
    tm.MISSION_CURRENT: 1.0,
}
STREAMABLE = frozenset({*ONBOARD_FIELDS, *FIXED, *GCS_RATES})


def onboard_rates(v: VehicleConfig) -> dict[int, float]:
    rates = {mid: float(getattr(v, name)) for mid, name in ONBOARD_FIELDS.items()}
    rates.update(FIXED)
    return rates


class StreamSchedule:
    """The rates of one link and when each stream is next due."""

    def __init__(self, defaults: dict[int, float], dt: float) -> None:
        self.defaults = dict(defaults)
        self.dt = dt
        self.intervals: dict[int, int] = {}
        self.next_due: dict[int, int] = {}
        self._soonest = 0  # the earliest next_due of an active stream (cached)
        # (msgid, interval) of the active streams in emission order, and the active ones
        # outside it (never emitted, as before, but counted in _soonest): due() runs every
        # physics step, and a pass over every known stream was a tenth of the vehicle's
        self._active: list[tuple[int, int]] = []
        self._unordered: list[int] = []
        for mid, hz in self.defaults.items():
            self.set_rate(mid, hz, 0)

    def set_rate(self, msgid: int, hz: float, steps: int) -> None:
        if hz <= 0:
            self.intervals[msgid] = 0
        else:
            n = max(1, round(1.0 / (min(hz, MAX_RATE_HZ) * self.dt)))
            self.intervals[msgid] = n
            # on the stream's grid; at boot (nothing scheduled) the first sample is at t = 0
            self.next_due[msgid] = (steps // n + 1) * n if msgid in self.next_due else 0
        self._update_soonest()

    def _update_soonest(self) -> None:
        order = (tm.HEARTBEAT, *tm.EMIT_ORDER)
        self._active = [(m, self.intervals[m]) for m in order if self.intervals.get(m)]
        self._unordered = [m for m in self.next_due if self.intervals.get(m) and m not in order]
        due = [d for m, d in self.next_due.items() if self.intervals.get(m)]
        self._soonest = min(due) if due else 1 << 62

    def default(self, msgid: int) -> float:
        return self.defaults.get(msgid, 0.0)

    def interval_us(self, msgid: int) -> float:
        """MESSAGE_INTERVAL's value: µs, -1 when off."""
        n = self.intervals.get(msgid, 0)
        return n * self.dt * 1e6 if n else -1.0

    def due(self, steps: int) -> list[int]:
        """Streams due at this instant (HEARTBEAT first, then EMIT_ORDER); each moves on."""
        if steps < self._soonest:
            return []
        out = []
        nd = self.next_due
        soonest = 1 << 62
        for mid, n in self._active:
            d = nd.get(mid, 0)
            if d <= steps:
                out.append(mid)
                d = nd[mid] = (steps // n + 1) * n
            if d < soonest:
                soonest = d
        for mid in self._unordered:
            soonest = min(soonest, nd[mid])
        self._soonest = soonest
        return out

    def quiet_within(self, steps: int, end: int) -> bool:
        """Whether no stream is due after ``steps`` and before ``end`` (an advance to
        ``end`` is one stretch; streams due at ``end`` itself are emitted there)."""
        return steps < self._soonest and self._soonest >= end

    def next_instant(self, steps: int) -> int | None:
        """The next step at which any stream is due (after ``steps``)."""
        if self._soonest > steps:
            return self._soonest if self._soonest < 1 << 62 else None
        pending = [d for m, d in self.next_due.items() if self.intervals.get(m) and d > steps]
        return min(pending) if pending else None
