"""The compiled clean-file scanner behind :func:`tlog_reader.read_attitude`: tlog records
framed by length, every frame CRC-checked, ATTITUDE payloads unpacked. It gives up (returns
ok = False) at anything unexpected; the careful reader then handles the file."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _x25(data: np.ndarray, start: int, end: int, crc: int) -> int:
    for k in range(start, end):
        tmp = data[k] ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@njit(cache=True)
def _u32(data: np.ndarray, k: int) -> np.uint32:
    return np.uint32(
        data[k]
        | (np.uint32(data[k + 1]) << 8)
        | (np.uint32(data[k + 2]) << 16)
        | (np.uint32(data[k + 3]) << 24)
    )


@njit(cache=True)
def scan_attitude(
    data: np.ndarray,
    extra: np.ndarray,
    sysid: int,
    ts_min: int,
    ts_max: int,
    out: np.ndarray,
    sys_count: np.ndarray,
) -> tuple[int, int, bool]:
    """(rows written to out, records, ok). out rows: t_us, time_boot_ms, 6 floats."""
    n = data.shape[0]
    i = 0
    rows = 0
    recs = 0
    pay = np.zeros(28, dtype=np.uint8)
    words = pay.view(np.uint32)
    floats = pay.view(np.float32)
    tmp = np.zeros(1, dtype=np.uint8)
    while i < n:
        if i + 8 + 10 > n:
            return rows, recs, False
        t = 0
        for k in range(8):
            t = (t << 8) | data[i + k]
        if t < ts_min or t > ts_max:
            return rows, recs, False
        j = i + 8
        if data[j] != 0xFD or (data[j + 2] & 0xFE) != 0:
            return rows, recs, False  # MAVLink 1 or an unknown flag: the careful path
        mlen = data[j + 1]
        signed = data[j + 2] & 1
        end = j + 10 + mlen + 2 + (13 if signed else 0)
        if end > n:
            return rows, recs, False
        msgid = data[j + 7] | (data[j + 8] << 8) | (data[j + 9] << 16)
        if msgid >= extra.shape[0] or extra[msgid] < 0:
            return rows, recs, False
        crc = _x25(data, j + 1, j + 10 + mlen, 0xFFFF)
        tmp[0] = extra[msgid]
        crc = _x25(tmp, 0, 1, crc)
        if crc != (data[j + 10 + mlen] | (data[j + 11 + mlen] << 8)):
            return rows, recs, False
        if end < n and (data[end] == 0xFD or data[end] == 0xFE):
            return rows, recs, False  # frames sharing a record: the careful path
        recs += 1
        sid = data[j + 5]
        sys_count[sid * 256 + data[j + 6]] += 1
        if msgid == 30:
            if sysid < 0:
                sysid = sid
            if sid == sysid:
                pay[:] = 0
                for k in range(min(mlen, 28)):
                    pay[k] = data[j + 10 + k]
                out[rows, 0] = t
                out[rows, 1] = words[0]
                for k in range(6):
                    out[rows, 2 + k] = floats[1 + k]
                rows += 1
        i = end
    return rows, recs, True
