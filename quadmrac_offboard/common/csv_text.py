"""Rows of floats as CSV text at 9 significant digits, compiled.

The text is byte for byte what Python's ``"%.9g" % v`` gives for every value (NaN, ±inf,
-0 and subnormals included): a 10-minute 250 Hz replay trace is 8 M values, 2.6 s through
Python's formatting and about a tenth of that here.

How a value is formatted: its nine digits are ``round(|v| * 10**(8 - e))`` for its decimal
exponent ``e``, scaled with a correctly rounded power of ten. That product is off by at
most 3e-7 from the exact one (two roundings of a number below 1e9), which changes the
rounding only when the exact fraction lies within that distance of one half; such values
(about one in a million) and the rare ones outside the scaled range (below 1e-300) are
handed back to Python's own formatting, so no tie is ever decided here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Powers of ten as Python parses them (correctly rounded): 10**k for k in 0..330.
POW10 = np.array([float(f"1e{k}") for k in range(331)])
_GUARD = 1e-6  # how near one half a scaled fraction may come before Python decides
_TINY = 1e-300  # below this the scale factor would leave the table
_ROW_BYTES_PER_VALUE = 17  # "-1.23456789e-100" and a comma
_LOG10_2 = 0.30102999566398120


# "00".."99": the tens' digits, then the units' (two digits per division by 100)
_PAIRS = np.array(
    [48 + i // 10 for i in range(100)] + [48 + i % 10 for i in range(100)], dtype=np.uint8
)


@njit(cache=True, nogil=True)
def _digits(out: np.ndarray, p: int, d: int, n: int) -> int:
    """Write the ``n`` decimal digits of ``d`` >= 0 (leading zeros kept) at ``out[p:]``,
    two at a time."""
    pairs = _PAIRS
    i = n
    while i >= 2:
        r = d % 100
        d //= 100
        out[p + i - 1] = pairs[100 + r]
        out[p + i - 2] = pairs[r]
        i -= 2
    if i == 1:
        out[p] = 48 + d % 10
    return p + n


@njit(cache=True, nogil=True)
def _value(out: np.ndarray, p: int, v: float, pow10: np.ndarray) -> int:
    """Append ``v`` as %.9g at ``out[p]``; the new end, or -1 where Python must decide."""
    if v != v:
        out[p], out[p + 1], out[p + 2] = 110, 97, 110  # nan
        return p + 3
    neg = v < 0.0 or (v == 0.0 and np.signbit(v))
    a = -v if neg else v
    if neg:
        out[p] = 45
        p += 1
    if a == np.inf:
        out[p], out[p + 1], out[p + 2] = 105, 110, 102  # inf
        return p + 3
    if a == 0.0:
        out[p] = 48
        return p + 1
    if a < _TINY:
        return -1
    # the decimal exponent from the binary one: floor(log10 a) or one below it (the loop
    # corrects it; a libm log10 was a tenth of the value's time)
    e = int(np.floor((math.frexp(a)[1] - 1) * _LOG10_2))
    m = 0.0
    for _ in range(4):
        k = 8 - e
        m = a * pow10[k] if k >= 0 else a / pow10[-k]
        if m < 1e8:
            e -= 1
        elif m >= 1e9:
            e += 1
        else:
            break
    if not 1e8 <= m < 1e9:  # no exponent settled (a rounding at the edge): Python decides
        return -1
    d = int(np.floor(m))
    frac = m - d
    if abs(frac - 0.5) < _GUARD:
        return -1
    if frac > 0.5:
        d += 1
    if d == 1_000_000_000:
        d = 100_000_000
        e += 1
    # Nine digits d, exponent e: strip the trailing zeros of the significand.
    nd = 9
    while nd > 1 and d % 10 == 0:
        d //= 10
        nd -= 1
    if -4 <= e < 9:
        if e >= 0:
            if nd <= e + 1:  # an integer: the digits, then zeros
                p = _digits(out, p, d, nd)
                for _ in range(e + 1 - nd):
                    out[p] = 48
                    p += 1
                return p
            scale = 1
            for _ in range(nd - (e + 1)):
                scale *= 10
            p = _digits(out, p, d // scale, e + 1)
            out[p] = 46
            return _digits(out, p + 1, d % scale, nd - (e + 1))
        out[p], out[p + 1] = 48, 46  # 0.
        p += 2
        for _ in range(-e - 1):
            out[p] = 48
            p += 1
        return _digits(out, p, d, nd)
    scale = 1
    for _ in range(nd - 1):
        scale *= 10
    p = _digits(out, p, d // scale, 1)
    if nd > 1:
        out[p] = 46
        p = _digits(out, p + 1, d % scale, nd - 1)
    out[p] = 101  # e
    out[p + 1] = 45 if e < 0 else 43
    x = -e if e < 0 else e
    return _digits(out, p + 2, x, 3 if x >= 100 else 2)


@njit(cache=True, nogil=True)
def _rows(
    rows: np.ndarray, start: int, out: np.ndarray, pow10: np.ndarray
) -> tuple[int, int, bool]:
    """Rows from ``start`` into ``out`` until it is nearly full or a row needs Python:
    (the first row not written, bytes written, whether that row needs Python)."""
    n, c = rows.shape
    need = c * _ROW_BYTES_PER_VALUE + 2
    p = 0
    i = start
    while i < n and len(out) - p >= need:
        q = p
        for j in range(c):
            if j:
                out[q] = 44
                q += 1
            q = _value(out, q, rows[i, j], pow10)
            if q < 0:
                return i, p, True
        out[q], out[q + 1] = 13, 10  # the csv module's line end
        p = q + 2
        i += 1
    return i, p, False


def rows_text(rows: np.ndarray, chunk_rows: int = 20_000) -> list[bytes]:
    """``rows`` (2-D floats) as CSV lines ending in CRLF, in pieces of about
    ``chunk_rows`` rows: the same bytes as ``",".join("%.9g" % v for v in row) + "\\r\\n"``
    per row."""
    a = np.ascontiguousarray(rows, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"rows must be 2-D, got shape {a.shape}")
    n, c = a.shape
    buf = np.empty(max(chunk_rows, 1) * (c * _ROW_BYTES_PER_VALUE + 2), dtype=np.uint8)
    fmt = ",".join(["%.9g"] * c) + "\r\n"
    parts: list[bytes] = []
    i = 0
    while i < n:
        i, nbytes, hard = _rows(a, i, buf, POW10)
        if nbytes:
            parts.append(buf[:nbytes].tobytes())
        if hard:  # a row with a value the kernel leaves to Python
            parts.append((fmt % tuple(a[i].tolist())).encode())
            i += 1
    return parts


__all__ = ["POW10", "rows_text"]
