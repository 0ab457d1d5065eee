"""The vehicle's in-flight path: a lockstep OFFBOARD flight on actuator setpoints, with the
setpoint decoded and the period's telemetry packed by compiled calls. No I/O (bytes in,
bytes into a caller's array).

What it covers is the steady state of such a flight (the server's ``_receive_steady``
says when): a datagram holding exactly one SET_ACTUATOR_CONTROL_TARGET, unsigned MAVLink
2 with a good CRC, from another system, addressed to this vehicle, group 0, finite and in
range; and the telemetry of an instant whose only streams due are LOCAL_POSITION_NED and
ATTITUDE, every value within float32's range. Anything else returns BAIL (nothing
changed) and the general path handles it as it always has: the codec and
``Autopilot.handle`` for the setpoint (which count what they reject), ``make_message``
and ``MavCodec.pack`` for the telemetry (which clamp and count what does not fit).
Within its cover it computes what the general path computes, with the same pieces: the
measurement (disturbances.measure), the attitude streams' values
(telemetry.attitude_fields), and frames as common/codec.py packs them (common/mav_pack.py;
tests/test_steady_period.py: the same datagrams, tlog and report, flight against
flight).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common.codec import HEADER_V2, STX_V2
from quadmrac_offboard.common.jit import entry_for, hot
from quadmrac_offboard.common.mav_pack import crc_ok, finish_frame, get_uint, put_f32, put_uint
from sim_bridge import telemetry as tm
from sim_bridge.disturbances import measure

BAIL = -1  # not this path's: nothing was changed

_ACT = mavlink.MAVLink_set_actuator_control_target_message
_ATT = mavlink.MAVLink_attitude_message
_LPN = mavlink.MAVLink_local_position_ned_message
ACTUATOR_ID, ACTUATOR_EXTRA, ACTUATOR_NAME = _ACT.id, _ACT.crc_extra, _ACT.msgname
ATTITUDE_EXTRA, LOCAL_POSITION_EXTRA = _ATT.crc_extra, _LPN.crc_extra
# The streams this path packs, in the order the vehicle emits them (telemetry.EMIT_ORDER).
STEADY_STREAMS = [tm.LOCAL_POSITION_NED, tm.ATTITUDE]
FRAMES_MAX = 2 * (HEADER_V2 + 28 + 2)  # the two frames, 28-byte payloads
T_MS_MAX = 2**32 - 1  # time_boot_ms is uint32

# The float64 row: the link's constants, refreshed per call, and what the calls give.
(
    VS_SYSID,  # the vehicle's ids
    VS_COMPID,
    VS_THRUST_MAX,  # VehicleConfig.thrust_max_n and torque_max (actuator_target's scales)
    VS_TAU_X,
    VS_TAU_Y,
    VS_TAU_Z,
    VS_SEQ,  # the link's next sequence number
    VS_T_MS,  # the instant's time_boot_ms
    VS_FIRST,  # written: the first frame's length
) = range(9)
N_VS = 9


@hot
def _f32_at(data: bytes, at: int, mlen: int, f32: np.ndarray, b4: np.ndarray) -> float:
    """The float32 at payload offset ``at`` (zero past ``mlen``: MAVLink 2's trim)."""
    for k in range(4):
        b4[k] = data[HEADER_V2 + at + k] if at + k < mlen else 0
    return float(f32[0])


@hot
def _byte_at(data: bytes, at: int, mlen: int) -> int:
    return int(data[HEADER_V2 + at]) if at < mlen else 0


@hot
def accept_actuator(
    data: bytes, vs: np.ndarray, vals: np.ndarray, f32: np.ndarray, b4: np.ndarray
) -> int:
    """``data`` as one SET_ACTUATOR_CONTROL_TARGET the vehicle accepts: 0 and ``vals`` its
    setpoint [F, τx, τy, τz] (offboard_setpoints.actuator_target's), else BAIL."""
    n = len(data)
    if n < HEADER_V2 + 2 or data[0] != STX_V2 or data[2] != 0:  # signed, or unknown flags
        return BAIL
    mlen = int(data[1])
    if n != HEADER_V2 + mlen + 2 or get_uint(data, 7, 3) != ACTUATOR_ID:
        return BAIL
    sysid, compid = int(vs[VS_SYSID]), int(vs[VS_COMPID])
    if data[5] == sysid and data[6] == compid:  # a frame with our own ids
        return BAIL
    if not crc_ok(data, 0, mlen, ACTUATOR_EXTRA):
        return BAIL
    group, ts, tc = _byte_at(data, 40, mlen), _byte_at(data, 41, mlen), _byte_at(data, 42, mlen)
    if group != 0 or (ts != 0 and ts != sysid) or (tc != 0 and tc != compid):
        return BAIL
    roll = _f32_at(data, 8, mlen, f32, b4)
    pitch = _f32_at(data, 12, mlen, f32, b4)
    yaw = _f32_at(data, 16, mlen, f32, b4)
    thrust = _f32_at(data, 20, mlen, f32, b4)
    for c in (roll, pitch, yaw, thrust):
        if not math.isfinite(c):
            return BAIL
    lim = 1.0 + 1e-6
    if abs(roll) > lim or abs(pitch) > lim or abs(yaw) > lim or not -1e-6 <= thrust <= lim:
        return BAIL
    vals[0] = thrust * vs[VS_THRUST_MAX]
    vals[1] = roll * vs[VS_TAU_X]
    vals[2] = pitch * vs[VS_TAU_Y]
    vals[3] = yaw * vs[VS_TAU_Z]
    return 0


@hot
def _fits_f32(v: float, f32: np.ndarray) -> bool:
    """Whether struct's 'f' packs ``v`` (it refuses a finite value that rounds to inf)."""
    f32[0] = v
    return not math.isfinite(v) or math.isfinite(f32[0])


@hot
def pack_state_frames(
    x: np.ndarray,
    dr: np.ndarray,
    meas: np.ndarray,
    hx: np.ndarray,
    vs: np.ndarray,
    out: np.ndarray,
    f32: np.ndarray,
    b4: np.ndarray,
) -> int:
    """LOCAL_POSITION_NED then ATTITUDE of the plant's present state into ``out`` as
    telemetry.local_position and telemetry.attitude give them and MavCodec packs them
    (sequence numbers VS_SEQ and the next): their total length, the first's in VS_FIRST;
    BAIL if a value does not fit a float32 (the general path clamps and counts it)."""
    measure(x, dr, meas)
    d = tm.attitude_fields(meas)
    lpn = (hx[0], hx[1], -meas[6], hx[2], hx[3], -meas[7])
    att = (d[tm.AF_ROLL], d[tm.AF_PITCH], d[tm.AF_YAW], d[tm.AF_P], d[tm.AF_Q], d[tm.AF_R])
    for v in lpn:
        if not _fits_f32(v, f32):
            return BAIL
    for v in att:
        if not _fits_f32(v, f32):
            return BAIL
    t_ms = int(vs[VS_T_MS])
    seq, sysid, compid = int(vs[VS_SEQ]), int(vs[VS_SYSID]), int(vs[VS_COMPID])
    p = HEADER_V2
    put_uint(out, p, t_ms, 4)
    for k in range(6):
        put_f32(out, p + 4 + 4 * k, lpn[k], f32, b4)
    n1 = finish_frame(out, 0, 28, seq, sysid, compid, tm.LOCAL_POSITION_NED, LOCAL_POSITION_EXTRA)
    p = n1 + HEADER_V2
    put_uint(out, p, t_ms, 4)
    for k in range(6):
        put_f32(out, p + 4 + 4 * k, att[k], f32, b4)
    n2 = finish_frame(out, n1, 28, seq + 1, sysid, compid, tm.ATTITUDE, ATTITUDE_EXTRA)
    vs[VS_FIRST] = n1
    return n1 + n2


class SteadyPeriod:
    """The compiled calls' arrays for one vehicle link, and the calls through their
    compiled entry points (common/jit.py: the dispatcher's matching of argument types
    skipped; every argument here keeps its type)."""

    def __init__(self, sysid: int, compid: int, plant: Any) -> None:
        self.plant = plant
        self.vs = np.zeros(N_VS)
        self.vs[VS_SYSID], self.vs[VS_COMPID] = sysid, compid
        self.vals = np.zeros(4)
        self.meas = np.zeros(8)
        self.out = np.zeros(FRAMES_MAX, dtype=np.uint8)
        self.b4 = np.zeros(4, dtype=np.uint8)
        self.f32 = self.b4.view(np.float32)
        self._v: Any = None
        # compiled now (or loaded from the cache), not at the first steady period
        self._accept = entry_for(accept_actuator, (b"", self.vs, self.vals, self.f32, self.b4))
        self._pack = entry_for(pack_state_frames, self._pack_args())
        self.taken = 0  # datagrams this path took

    def _pack_args(self) -> tuple[Any, ...]:
        p = self.plant
        return (p.x, p.dr, self.meas, p.hx, self.vs, self.out, self.f32, self.b4)

    def accept(self, data: bytes, v: Any) -> np.ndarray | None:
        """The setpoint [F, τx, τy, τz] of ``data`` if it is one this path takes (``v``:
        the vehicle's VehicleConfig, whose scales it applies), else None."""
        if v is not self._v:  # a frozen dataclass: a new one when it changes
            self._v = v
            t = v.torque_max
            self.vs[VS_THRUST_MAX] = v.thrust_max_n
            self.vs[VS_TAU_X], self.vs[VS_TAU_Y], self.vs[VS_TAU_Z] = t[0], t[1], t[2]
        if self._accept(data, self.vs, self.vals, self.f32, self.b4) == BAIL:
            return None
        return self.vals.copy()  # the setpoint keeps its own array

    def pack(self, t_ms: int, seq: int) -> tuple[bytes, list[bytes]] | None:
        """The instant's LOCAL_POSITION_NED and ATTITUDE frames as one datagram and as
        its two frames, or None (general path)."""
        if not 0 <= t_ms <= T_MS_MAX:
            return None
        self.vs[VS_T_MS], self.vs[VS_SEQ] = t_ms, seq
        n = self._pack(*self._pack_args())
        if n == BAIL:
            return None
        first = int(self.vs[VS_FIRST])
        datagram = self.out[:n].tobytes()
        return datagram, [datagram[:first], datagram[first:]]
