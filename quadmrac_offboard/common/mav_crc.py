"""MAVLink's frame CRC (x25 / MCRF4XX) for compiled code: the tlog scan and the in-flight
path check frames inside their kernels (codec.x25 is the same for Python callers)."""

from __future__ import annotations

import numpy as np

from quadmrac_offboard.common.jit import hot


@hot
def x25_span(buf: bytes | np.ndarray, a: int, b: int, crc: int) -> int:
    """The CRC of buf[a:b], continuing from ``crc`` (0xFFFF to start)."""
    for i in range(a, b):
        tmp = (buf[i] ^ crc) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@hot
def x25_byte(crc: int, b: int) -> int:
    """The CRC continued by one byte (a message's CRC_EXTRA)."""
    tmp = (b ^ crc) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
