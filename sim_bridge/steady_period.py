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
from quadmrac_offboard.common.tlog import K_ANCHORED, anchored_stamp, put_record
from sim_bridge import telemetry as tm
from sim_bridge.disturbances import measure

BAIL = -1  # not this path's: nothing was changed

_ACT = mavlink.MAVLink_set_actuator_control_target_message
ACTUATOR_ID, ACTUATOR_EXTRA, ACTUATOR_NAME = _ACT.id, _ACT.crc_extra, _ACT.msgname
_EXTRA = {
    mid: mavlink.mavlink_map[mid].crc_extra
    for mid in (tm.LOCAL_POSITION_NED, tm.HIGHRES_IMU, tm.ATTITUDE_QUATERNION, tm.ATTITUDE)
}
LOCAL_POSITION_EXTRA, HIGHRES_IMU_EXTRA = _EXTRA[tm.LOCAL_POSITION_NED], _EXTRA[tm.HIGHRES_IMU]
QUATERNION_EXTRA, ATTITUDE_EXTRA = _EXTRA[tm.ATTITUDE_QUATERNION], _EXTRA[tm.ATTITUDE]
# The per-period streams this path packs, in the order the vehicle emits them
# (telemetry.EMIT_ORDER), and their bits in the mask pack_state_frames is given.
PACKED = (tm.LOCAL_POSITION_NED, tm.HIGHRES_IMU, tm.ATTITUDE_QUATERNION, tm.ATTITUDE)
P_LPN, P_IMU, P_ATTQ, P_ATT = 1, 2, 4, 8
# every due list the path packs (a stream subset in emission order) -> its mask
MASKS = {
    tuple(mid for k, mid in enumerate(PACKED) if mask & (1 << k)): mask
    for mask in range(1, 1 << len(PACKED))
}
MASK_FRAMES = {mask: bin(mask).count("1") for mask in MASKS.values()}
PAYLOADS = (28, 63, 48, 28)  # their payloads' lengths, untrimmed
FRAMES_MAX = sum(PAYLOADS) + len(PACKED) * (HEADER_V2 + 2)
RECORDS_MAX = FRAMES_MAX + 8 * len(PACKED)  # the frames' tlog records
T_MS_MAX = 2**32 - 1  # time_boot_ms is uint32
T_US_MAX = 2**53  # time_usec is carried in the float64 row: exact up to here (285 years)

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
    VS_T_US,  # ... and time_usec, the rotors' thrust (N), the mass and the home's altitude:
    VS_THRUST,  # HIGHRES_IMU's (telemetry.highres_imu)
    VS_MASS,
    VS_HOME_ALT,
    VS_TLOG,  # 1: the frames' tlog records too, stamped on the anchored clock at VS_NOW
    VS_NOW,  # the vehicle's time (s): the tlog clock's source (SimServer's sim_clock)
    VS_LEN0,  # written: the frames' lengths, in PACKED's order (0: not packed)
    VS_LEN1,
    VS_LEN2,
    VS_LEN3,
    VS_TL_BYTES,  # written: the records' bytes in ``tl``, and their stamp
    VS_TL_STAMP,
) = range(20)
N_VS = 20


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
def _all_fit(vals: tuple, f32: np.ndarray) -> bool:  # type: ignore[type-arg]
    """Whether struct's 'f' packs every value of ``vals`` (a loop: compiled without
    reference counting, a generator for all() is not available)."""
    for v in vals:  # noqa: SIM110
        if not _fits_f32(v, f32):
            return False
    return True


@hot
def _floats(out: np.ndarray, at: int, vals: tuple, f32: np.ndarray, b4: np.ndarray) -> int:  # type: ignore[type-arg]
    """float32s from ``out[at]`` on; the offset after them."""
    for v in vals:
        put_f32(out, at, v, f32, b4)
        at += 4
    return at


@hot
def pack_state_frames(
    mask: int,
    x: np.ndarray,
    dr: np.ndarray,
    meas: np.ndarray,
    hx: np.ndarray,
    vs: np.ndarray,
    out: np.ndarray,
    f32: np.ndarray,
    b4: np.ndarray,
    clk: np.ndarray,
    tl: np.ndarray,
) -> int:
    """The streams of ``mask`` (P_* bits) of the plant's present state into ``out``, in
    PACKED's order, as telemetry.local_position, highres_imu, attitude_quaternion and
    attitude give them and MavCodec packs them (sequence numbers from VS_SEQ on): their
    total length, each one's in VS_LEN*; BAIL if a value does not fit a float32 (the
    general path clamps and counts it). With VS_TLOG, a tlog record of each frame in
    ``tl`` (common/tlog.py), stamped as the server's clock() would stamp them."""
    tlog = vs[VS_TLOG] != 0.0
    if tlog and clk[K_ANCHORED] == 0:
        return BAIL
    measure(x, dr, meas)
    d = tm.attitude_fields(meas)
    gyro = (d[tm.AF_P], d[tm.AF_Q], d[tm.AF_R])
    lpn = (hx[0], hx[1], -meas[6], hx[2], hx[3], -meas[7])
    az = alt = press = 0.0
    if mask & P_IMU:  # as telemetry.highres_imu computes them
        az = -vs[VS_THRUST] / vs[VS_MASS]
        alt = vs[VS_HOME_ALT] + meas[6]
        press = 1013.25 * max(0.0, 1 - 2.25577e-5 * alt) ** 5.25588
    imu = (0.0, 0.0, az, gyro[0], gyro[1], gyro[2], 0.21, 0.0, 0.42, press, 0.0, alt, 25.0)
    quat = (d[tm.AF_QW], d[tm.AF_QX], d[tm.AF_QY], d[tm.AF_QZ], gyro[0], gyro[1], gyro[2])
    att = (d[tm.AF_ROLL], d[tm.AF_PITCH], d[tm.AF_YAW], gyro[0], gyro[1], gyro[2])
    if mask & P_LPN and not _all_fit(lpn, f32):
        return BAIL
    if mask & P_IMU and not _all_fit(imu, f32):
        return BAIL
    # (a quaternion's parts are within [-1, 1] or NaN)
    if mask & (P_ATTQ | P_ATT) and not _all_fit(gyro, f32):
        return BAIL
    if mask & P_ATT and not _all_fit(att[:3], f32):
        return BAIL
    t_ms = int(vs[VS_T_MS])
    seq, sysid, compid = int(vs[VS_SEQ]), int(vs[VS_SYSID]), int(vs[VS_COMPID])
    at = 0
    for k in range(4):
        vs[VS_LEN0 + k] = 0
        if not mask & (1 << k):
            continue
        p = at + HEADER_V2
        if k == 0:
            put_uint(out, p, t_ms, 4)
            _floats(out, p + 4, lpn, f32, b4)
            n = finish_frame(
                out, at, 28, seq, sysid, compid, tm.LOCAL_POSITION_NED, LOCAL_POSITION_EXTRA
            )
        elif k == 1:
            put_uint(out, p, int(vs[VS_T_US]), 8)
            q = _floats(out, p + 8, imu, f32, b4)
            put_uint(out, q, 0x1FFF, 2)  # fields_updated
            out[q + 2] = 0  # id
            n = finish_frame(out, at, 63, seq, sysid, compid, tm.HIGHRES_IMU, HIGHRES_IMU_EXTRA)
        elif k == 2:
            put_uint(out, p, t_ms, 4)
            q = _floats(out, p + 4, quat, f32, b4)
            _floats(out, q, (0.0, 0.0, 0.0, 0.0), f32, b4)  # repr_offset_q
            n = finish_frame(
                out, at, 48, seq, sysid, compid, tm.ATTITUDE_QUATERNION, QUATERNION_EXTRA
            )
        else:
            put_uint(out, p, t_ms, 4)
            _floats(out, p + 4, att, f32, b4)
            n = finish_frame(out, at, 28, seq, sysid, compid, tm.ATTITUDE, ATTITUDE_EXTRA)
        vs[VS_LEN0 + k] = n
        at += n
        seq += 1
    if tlog:
        stamp = anchored_stamp(clk, int(np.rint(vs[VS_NOW] * 1e6)), 0)
        q = 0
        start = 0
        for k in range(4):
            n = int(vs[VS_LEN0 + k])
            if n:
                q = put_record(tl, q, stamp, out, start, start + n)
                start += n
        vs[VS_TL_BYTES] = q
        vs[VS_TL_STAMP] = stamp
    return at


class SteadyPeriod:
    """The compiled calls' arrays for one vehicle link, and the calls through their
    compiled entry points (common/jit.py: the dispatcher's matching of argument types
    skipped; every argument here keeps its type). ``clock``: the tlog's anchored clock's
    state (common/tlog.py: AnchoredClock.st), if the vehicle writes one: the packer then
    writes the frames' records too."""

    def __init__(
        self, sysid: int, compid: int, plant: Any, clock: np.ndarray | None = None
    ) -> None:
        self.plant = plant
        self.vs = np.zeros(N_VS)
        self.vs[VS_SYSID], self.vs[VS_COMPID] = sysid, compid
        self.vs[VS_TLOG] = 1.0 if clock is not None else 0.0
        self.clk = clock if clock is not None else np.zeros(4, dtype=np.int64)
        self.tl = np.zeros(RECORDS_MAX, dtype=np.uint8)
        self._tl = self.tl.data  # a memoryview: its slices are what the tlog appends
        self.vals = np.zeros(4)
        self.meas = np.zeros(8)
        self.out = np.zeros(FRAMES_MAX, dtype=np.uint8)
        self.b4 = np.zeros(4, dtype=np.uint8)
        self.f32 = self.b4.view(np.float32)
        self._v: Any = None
        # compiled now (or loaded from the cache), not at the first steady period
        self._accept = entry_for(accept_actuator, (b"", self.vs, self.vals, self.f32, self.b4))
        self._pack = entry_for(pack_state_frames, (P_ATT, *self._pack_args()))
        self.taken = 0  # datagrams this path took
        self.n_frames = 0  # the last packed datagram's frames
        self.records: memoryview = self._tl[:0]  # ... and their tlog records
        self.last_stamp = 0

    def _pack_args(self) -> tuple[Any, ...]:
        p = self.plant
        return (p.x, p.dr, self.meas, p.hx, self.vs, self.out, self.f32, self.b4, self.clk, self.tl)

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

    def pack(
        self,
        mask: int,
        now: float,
        t_ms: int,
        seq: int,
        imu: tuple[int, float, float, float] | None = None,
    ) -> bytes | None:
        """The instant's streams of ``mask`` (MASKS' values) as one datagram (its frames:
        :meth:`frames`, their count :attr:`n_frames`, their tlog records :attr:`records`),
        or None (general path). ``now``: the vehicle's time (s), the tlog clock's source;
        ``imu``: HIGHRES_IMU's time_usec, thrust (N), mass and home altitude, if the mask
        has it."""
        if not 0 <= t_ms <= T_MS_MAX:
            return None
        vs = self.vs
        vs[VS_T_MS], vs[VS_SEQ], vs[VS_NOW] = t_ms, seq, now
        if mask & P_IMU:
            assert imu is not None
            if not 0 <= imu[0] <= T_US_MAX:
                return None
            vs[VS_T_US], vs[VS_THRUST], vs[VS_MASS], vs[VS_HOME_ALT] = imu
        n = self._pack(mask, *self._pack_args())
        if n == BAIL:
            return None
        self.n_frames = MASK_FRAMES[mask]
        if vs[VS_TLOG]:
            self.records = self._tl[: int(vs[VS_TL_BYTES])]
            self.last_stamp = int(vs[VS_TL_STAMP])
        return self.out[:n].tobytes()

    def frames(self) -> list[bytes]:
        """The last packed datagram's frames, one by one."""
        out, at = [], 0
        for k in range(len(PACKED)):
            m = int(self.vs[VS_LEN0 + k])
            if m:
                out.append(self.out[at : at + m].tobytes())
                at += m
        return out
