"""MAVLink 2 frames read and written inside compiled code, as common/codec.py reads and
writes them in Python: a frame's CRC checked, little-endian fields read and written, and a
payload finished into a frame (trailing zeros trimmed, the header, the CRC with
CRC_EXTRA). The in-flight paths of both programs use these (offboard/period_kernel.py,
sim_bridge/steady_period.py); tests/test_fast_period.py and tests/test_steady_period.py
compare their frames with the codec's byte for byte."""

from __future__ import annotations

import numpy as np

from quadmrac_offboard.common.codec import HEADER_V2, STX_V2
from quadmrac_offboard.common.jit import hot
from quadmrac_offboard.common.mav_crc import x25_byte, x25_span


@hot
def crc_ok(data: bytes | np.ndarray, i: int, mlen: int, extra: int) -> bool:
    """Whether the MAVLink 2 frame at ``data[i]`` (payload ``mlen`` bytes) carries the
    CRC its bytes and CRC_EXTRA give."""
    crc = x25_byte(x25_span(data, i + 1, i + HEADER_V2 + mlen, 0xFFFF), extra)
    end = i + HEADER_V2 + mlen
    return crc == (data[end] | (data[end + 1] << 8))


@hot
def put_uint(out: np.ndarray, at: int, v: int, n: int) -> None:
    """``v`` as an n-byte little-endian unsigned integer at ``out[at]``."""
    for k in range(n):
        out[at + k] = (v >> (8 * k)) & 0xFF


@hot
def get_uint(data: bytes | np.ndarray, at: int, n: int) -> int:
    v = 0
    for k in range(n):
        v |= int(data[at + k]) << (8 * k)
    return v


@hot
def put_f32(out: np.ndarray, at: int, v: float, f32: np.ndarray, b4: np.ndarray) -> None:
    """``v`` as a little-endian float32 at ``out[at]``: rounded to nearest as struct's
    'f' (``f32`` a 1-element float32 view of the 4-byte ``b4``)."""
    f32[0] = v
    for k in range(4):
        out[at + k] = b4[k]


@hot
def finish_frame(
    out: np.ndarray, at: int, plen: int, seq: int, sysid: int, compid: int, mid: int, extra: int
) -> int:
    """The payload written at ``out[at + HEADER_V2:][:plen]`` made a frame at ``out[at]``:
    trailing zeros trimmed (MAVLink 2 keeps at least one byte), the header, the CRC with
    CRC_EXTRA. The frame's length."""
    p = at + HEADER_V2
    while plen > 1 and out[p + plen - 1] == 0:
        plen -= 1
    out[at] = STX_V2
    out[at + 1] = plen
    out[at + 2] = 0
    out[at + 3] = 0
    out[at + 4] = seq & 0xFF
    out[at + 5] = sysid
    out[at + 6] = compid
    put_uint(out, at + 7, mid, 3)
    crc = x25_byte(x25_span(out, at + 1, p + plen, 0xFFFF), extra)
    out[p + plen] = crc & 0xFF
    out[p + plen + 1] = crc >> 8
    return HEADER_V2 + plen + 2
