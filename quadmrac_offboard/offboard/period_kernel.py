"""The in-flight control period in one compiled call: a datagram from the vehicle in, the
setpoint frame out. No I/O (bytes in, bytes into a caller's array).

It covers the steady state of a flight only: unsigned MAVLink 2 frames of the vehicle
(``target``) with good CRCs, at most one ATTITUDE, LOCAL_POSITION_NED, and frames the
controller does not read (skipped, as the codec's ``wanted`` skips them); the vehicle's
clock advancing by less than the time-jump limit, no heartbeat due, the flight not at its
end, the sample interval not below dt_min, every measured value finite. Anything else
(a heartbeat, an ACK, a bad CRC, junk, a gap, the flight's end...) returns BAIL before
anything is changed, and the session's general path handles the datagram as it always
has. Within its cover it computes what that path computes, with the same compiled pieces:
the measurement (kinematics.body_to_euler_rates), r(t) (reference.command_at), the step
(step.control_step_into), the score and trace row (flight_record's _sample_into), the
setpoint's fields (signals.setpoint_fields), and packs the frame as common/codec.py's
packer does (tests/test_fast_period.py: the same frames, trace and summary as the general
path, flight against flight).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common.codec import HEADER_V2, IFLAG_SIGNED, SIGNATURE_LEN, STX_V2
from quadmrac_offboard.common.jit import hot
from quadmrac_offboard.common.kinematics import body_to_euler_rates
from quadmrac_offboard.common.mav_pack import crc_ok, finish_frame, get_uint, put_uint
from quadmrac_offboard.common.tlog import K_ANCHORED, anchored_stamp, put_record
from quadmrac_offboard.control.layout import C_FREEZE, S_INIT
from quadmrac_offboard.control.reference import N_R, command_at
from quadmrac_offboard.control.step import control_step_into
from quadmrac_offboard.offboard.flight_record import _sample_into
from quadmrac_offboard.offboard.rate import rate_add
from quadmrac_offboard.offboard.signals import OUT_ACTUATOR, setpoint_fields

BAIL = -1  # not this path's datagram: nothing was changed

MAX_SPANS = 32  # frames per datagram (a 1400-byte datagram holds at most ~25 ATTITUDEs)
FRAME_MAX = 64  # the longest setpoint frame (43-byte payload + header + CRC)

_ATT = mavlink.MAVLink_attitude_message
_LPN = mavlink.MAVLink_local_position_ned_message
_ACT = mavlink.MAVLink_set_actuator_control_target_message
_ATT_SP = mavlink.MAVLink_set_attitude_target_message
ATTITUDE_ID, ATTITUDE_EXTRA = _ATT.id, _ATT.crc_extra
LOCAL_POSITION_ID, LOCAL_POSITION_EXTRA = _LPN.id, _LPN.crc_extra
ACTUATOR_ID, ACTUATOR_EXTRA = _ACT.id, _ACT.crc_extra
ATTITUDE_TARGET_ID, ATTITUDE_TARGET_EXTRA = _ATT_SP.id, _ATT_SP.crc_extra

# The float64 row of the session's scalars: read (the state before the datagram, the
# limits) and written (what the datagram gave).
(
    F_VT,  # the vehicle's latest time (s)
    F_T0,  # its time at the flight's t = 0 (NaN: not started)
    F_T_PREV,  # its time at the last step (NaN: none)
    F_LAST_HB_VT,  # its time when our last heartbeat went out
    F_Z_UP,  # altitude and climb rate (z up) from LOCAL_POSITION_NED
    F_VZ_UP,
    F_ROW,  # the trace block's next row
    F_SEQ,  # our next sequence number
    F_DURATION,
    F_DT_MIN,
    F_DT_MAX,
    F_SUP_AFTER,
    F_HB_PERIOD,
    F_TIME_JUMP,
    F_TARGET_SYS,  # the vehicle's ids
    F_TARGET_COMP,
    F_SYSID,  # ours
    F_COMPID,
    F_KIND,  # signals.OUT_*
    F_MASK,  # SET_ATTITUDE_TARGET's type_mask
    # written
    F_DT,  # the interval stepped over
    F_T,  # the flight's time of the step
    F_RX,  # frames decoded (ATTITUDE, LOCAL_POSITION_NED)
    F_SKIPPED,  # frames not wanted
    F_ALT,  # 1: LOCAL_POSITION_NED gave the altitude
    F_T_MS,  # the setpoint's time (ms)
    F_TLOG,  # read: 1 to stamp and record the datagram and its answer for the tlog
    F_TL_BYTES,  # written: the records' bytes in ``tl``, how many, the last one's stamp
    F_TL_RECORDS,
    F_TL_STAMP,
) = range(30)
N_FS = 30
TL_MAX = 4096  # the tlog records' buffer: a longer datagram is the general path's


@hot
def _payload(data: bytes, i: int, mlen: int, scratch: np.ndarray) -> None:
    """A 28-byte payload into ``scratch``, zero-extended (MAVLink 2 trims trailing zeros)."""
    for k in range(32):
        scratch[k] = data[i + HEADER_V2 + k] if k < mlen else 0


@hot
def _pack_setpoint(
    fs: np.ndarray, t_ms: int, fields: np.ndarray, scratch: np.ndarray, out: np.ndarray
) -> int:
    """The setpoint frame into ``out`` as codec.MavCodec packs it (wire order, trailing
    zeros trimmed, our ids and sequence number, CRC with CRC_EXTRA); its length."""
    kind = int(fs[F_KIND])
    ts, tc = int(fs[F_TARGET_SYS]), int(fs[F_TARGET_COMP])
    f32 = scratch.view(np.float32)
    for k in range(8):
        f32[k] = fields[k]  # float64 -> float32, rounded to nearest as struct's 'f'
    p = HEADER_V2
    if kind == OUT_ACTUATOR:
        mid, extra = ACTUATOR_ID, ACTUATOR_EXTRA
        put_uint(out, p, t_ms * 1000, 8)  # time_usec
        for k in range(32):
            out[p + 8 + k] = scratch[k]
        out[p + 40] = 0  # group_mlx
        out[p + 41] = ts
        out[p + 42] = tc
        plen = 43
    else:
        mid, extra = ATTITUDE_TARGET_ID, ATTITUDE_TARGET_EXTRA
        put_uint(out, p, t_ms, 4)  # time_boot_ms
        for k in range(32):
            out[p + 4 + k] = scratch[k]
        out[p + 36] = ts
        out[p + 37] = tc
        out[p + 38] = int(fs[F_MASK])
        plen = 39
    return finish_frame(
        out, 0, plen, int(fs[F_SEQ]), int(fs[F_SYSID]), int(fs[F_COMPID]), mid, extra
    )


@hot
def fly_period(
    data: bytes,
    wanted: np.ndarray,
    fs: np.ndarray,
    cp: np.ndarray,
    r4: np.ndarray,
    axp: np.ndarray,
    alt: np.ndarray,
    state: np.ndarray,
    meas: np.ndarray,
    cmd: np.ndarray,
    u: np.ndarray,
    diag: np.ndarray,
    metrics: np.ndarray,
    theta_ideal: np.ndarray,
    block: np.ndarray,
    lim: np.ndarray,
    fields: np.ndarray,
    scratch: np.ndarray,
    spans: np.ndarray,
    out: np.ndarray,
    rate: np.ndarray,
    ring: np.ndarray,
    clk: np.ndarray,
    tl: np.ndarray,
) -> int:
    """One datagram of the flight: BAIL, or the length of the setpoint frame written to
    ``out`` (0: no ATTITUDE in it, nothing to answer). See the module docstring. Besides:
    the sample counted in the flight's rate meter (``rate``, ``ring``: offboard/rate.py),
    and with F_TLOG the tlog's records of the datagram and the answer in ``tl``, stamped
    on the anchored clock ``clk`` (common/tlog.py) before and after the step."""
    n = len(data)
    tlog = fs[F_TLOG] != 0.0
    if tlog and (clk[K_ANCHORED] == 0 or n + 8 * MAX_SPANS + 8 + FRAME_MAX > tl.size):
        return BAIL  # the clock is not on the vehicle's time yet, or a long datagram
    vt_in = fs[F_VT]
    i = 0
    nspan = 0
    rx = 0
    skipped = 0
    att = -1
    z, vz = fs[F_Z_UP], fs[F_VZ_UP]
    z_att, vz_att = z, vz
    got_alt = 0
    ts, tc = int(fs[F_TARGET_SYS]), int(fs[F_TARGET_COMP])
    f32 = scratch.view(np.float32)
    while i < n:
        if data[i] != STX_V2 or i + HEADER_V2 > n or nspan == MAX_SPANS:
            return BAIL  # MAVLink 1, junk, a truncated frame: the codec counts them
        mlen = data[i + 1]
        flags = data[i + 2]
        end = i + HEADER_V2 + mlen + 2 + (SIGNATURE_LEN if flags & IFLAG_SIGNED else 0)
        if end > n:
            return BAIL
        spans[2 * nspan] = i
        spans[2 * nspan + 1] = end
        nspan += 1
        mid = get_uint(data, i + 7, 3)
        if mid >= wanted.size or wanted[mid] == 0:
            skipped += 1
        elif flags != 0 or data[i + 5] != ts or data[i + 6] != tc:
            return BAIL  # signed, or not the vehicle's: the general path decides
        elif mid == ATTITUDE_ID:
            if att >= 0 or not crc_ok(data, i, mlen, ATTITUDE_EXTRA):
                return BAIL
            att = i
            z_att, vz_att = z, vz  # the altitude as it is when ATTITUDE is handled
            _payload(data, i, mlen, scratch)
            rx += 1
        elif mid == LOCAL_POSITION_ID:
            if not crc_ok(data, i, mlen, LOCAL_POSITION_EXTRA):
                return BAIL
            _payload(data, i, mlen, scratch[32:])
            lz, lvz = np.float64(f32[8 + 3]), np.float64(f32[8 + 6])
            if math.isfinite(lz) and math.isfinite(lvz):
                z, vz = -lz, -lvz
                got_alt = 1
            rx += 1
        else:
            return BAIL  # a heartbeat, an ACK, a parameter...
        i = end
    if att >= 0:
        w = scratch.view(np.uint32)
        vt = float(w[0]) / 1000.0
        old = fs[F_VT]
        t0 = fs[F_T0]
        t_prev = fs[F_T_PREV]
        if not vt > old or (old > 0.0 and vt - old > fs[F_TIME_JUMP]):
            return BAIL
        if vt - fs[F_LAST_HB_VT] >= fs[F_HB_PERIOD] or math.isnan(t0) or math.isnan(t_prev):
            return BAIL
        t = vt - t0
        if t >= fs[F_DURATION] - 1e-9:
            return BAIL
        dt = vt - t_prev
        if dt < fs[F_DT_MIN]:
            return BAIL
        if fs[F_DT_MAX] < dt:  # min(dt, dt_max), as Python picks
            dt = fs[F_DT_MAX]
        # widened as struct's 'f' widens them (numba's float() keeps a float32 a float32)
        phi, theta, psi = np.float64(f32[1]), np.float64(f32[2]), np.float64(f32[3])
        p, q, r = np.float64(f32[4]), np.float64(f32[5]), np.float64(f32[6])
        dphi, dth, dpsi = body_to_euler_rates(phi, theta, p, q, r)
        fin = math.isfinite
        if not (fin(phi) and fin(dphi) and fin(theta) and fin(dth) and fin(psi) and fin(dpsi)):
            return BAIL
        if not (fin(z_att) and fin(vz_att)) or state[S_INIT] == 0.0:
            return BAIL
        row = int(fs[F_ROW])
        if row < 0 or row >= block.shape[0]:  # the row write below is not bounds-checked
            return BAIL
        # from here on the datagram is this path's
        meas[0], meas[1], meas[2], meas[3] = phi, dphi, theta, dth
        meas[4], meas[5], meas[6], meas[7] = psi, dpsi, z_att, vz_att
        command_at(cp, t, r4)
        for c in range(N_R):
            cmd[c] = r4[c]
        cmd[C_FREEZE] = 0.0
        control_step_into(axp, alt, state, meas, cmd, dt, u, diag)
        past_sup = t >= fs[F_SUP_AFTER] - 1e-9
        _sample_into(metrics, theta_ideal, past_sup, block, row, t, vt, meas, r4, u, diag, 0.0)
        t_ms = int(np.rint(vt * 1000.0))  # Python's round(): half to even
        setpoint_fields(int(fs[F_KIND]), u, meas, diag, lim, fields)
        size = _pack_setpoint(fs, t_ms, fields, scratch, out)
        fs[F_VT] = vt
        fs[F_T_PREV] = vt
        fs[F_DT] = dt
        fs[F_T] = t
        fs[F_T_MS] = t_ms
        rate_add(rate, ring, vt)
    else:
        size = 0
    if tlog:  # stamped as the adapter's clock() before the datagram and after the step
        stamp = anchored_stamp(clk, int(np.rint(vt_in * 1e6)), 0)
        at = 0
        for k in range(nspan):
            at = put_record(tl, at, stamp, data, spans[2 * k], spans[2 * k + 1])
        records = nspan
        if size:
            stamp = anchored_stamp(clk, int(np.rint(fs[F_VT] * 1e6)), 0)
            at = put_record(tl, at, stamp, out, 0, size)
            records += 1
        fs[F_TL_BYTES] = at
        fs[F_TL_RECORDS] = records
        fs[F_TL_STAMP] = stamp
    fs[F_Z_UP], fs[F_VZ_UP] = z, vz
    fs[F_ALT] = got_alt
    fs[F_RX] = rx
    fs[F_SKIPPED] = skipped
    return size
