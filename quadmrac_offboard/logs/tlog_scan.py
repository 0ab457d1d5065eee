"""The compiled pass over a clean tlog behind :func:`tlog_reader.read_tlog`: every record
framed by its length and CRC-checked, its place and ids written to an array. It gives up
(ok = False) at anything it does not expect (junk, a bad CRC, an unknown id, frames
sharing a record, a torn end); the careful reader then takes the whole file and counts
what it skips. Replay reads every log through here first."""

from __future__ import annotations

import numpy as np
from numba import njit

from quadmrac_offboard.common.mav_crc import x25_byte, x25_span

# Columns of a scanned record.
SC_T_US, SC_START, SC_END, SC_MSGID, SC_SYSID, SC_COMPID, SC_VERSION = range(7)
N_SC = 7


@njit(cache=True)
def scan_records(
    data: np.ndarray, extra: np.ndarray, ts_min: int, ts_max: int, out: np.ndarray
) -> tuple[int, int, int, bool]:
    """(records written to ``out``, signed frames, timestamps that went back, ok)."""
    n = data.shape[0]
    i = 0
    recs = 0
    signed_n = 0
    backwards = 0
    last_t = -1
    while i < n:
        if i + 8 + 8 > n:
            return recs, signed_n, backwards, False
        t = 0
        for k in range(8):
            t = (t << 8) | data[i + k]
        if t < ts_min or t > ts_max:
            return recs, signed_n, backwards, False
        j = i + 8
        stx = data[j]
        mlen = data[j + 1]
        if stx == 0xFD:
            if j + 10 > n or (data[j + 2] & 0xFE) != 0:
                return recs, signed_n, backwards, False  # an unknown incompat flag
            signed = data[j + 2] & 1
            hl = 10
            end = j + hl + mlen + 2 + (13 if signed else 0)
            msgid = data[j + 7] | (data[j + 8] << 8) | (data[j + 9] << 16)
            sid, cid, ver = data[j + 5], data[j + 6], 2
        elif stx == 0xFE:
            signed = 0
            hl = 6
            end = j + hl + mlen + 2
            msgid, sid, cid, ver = data[j + 5], data[j + 3], data[j + 4], 1
        else:
            return recs, signed_n, backwards, False
        if end > n or msgid >= extra.shape[0] or extra[msgid] < 0:
            return recs, signed_n, backwards, False
        crc = x25_byte(x25_span(data, j + 1, j + hl + mlen, 0xFFFF), extra[msgid])
        if crc != (data[j + hl + mlen] | (data[j + hl + mlen + 1] << 8)):
            return recs, signed_n, backwards, False
        if end < n and (data[end] == 0xFD or data[end] == 0xFE):
            return recs, signed_n, backwards, False  # frames sharing a record
        if t < last_t:
            backwards += 1
        last_t = t
        signed_n += signed
        row = out[recs]
        row[SC_T_US] = t
        row[SC_START] = j
        row[SC_END] = end
        row[SC_MSGID] = msgid
        row[SC_SYSID] = sid
        row[SC_COMPID] = cid
        row[SC_VERSION] = ver
        recs += 1
        i = end
    return recs, signed_n, backwards, True


@njit(cache=True)
def copy_payloads(
    data: np.ndarray, starts: np.ndarray, versions: np.ndarray, out: np.ndarray
) -> None:
    """Each frame's payload into a row of ``out`` (zero-padded: MAVLink 2 truncates
    trailing zeros), for a vectorised view of one message type's fields."""
    size = out.shape[1]
    for k in range(starts.shape[0]):
        s = starts[k]
        hl = 10 if versions[k] == 2 else 6
        m = min(data[s + 1], size)
        for b in range(m):
            out[k, b] = data[s + hl + b]
