"""The compiled CSV formatter writes exactly what Python's ``%.9g`` writes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from quadmrac_offboard.common.csv_text import rows_text


def python_text(a: np.ndarray) -> bytes:
    fmt = ",".join(["%.9g"] * a.shape[1]) + "\r\n"
    return "".join(fmt % tuple(r) for r in a.tolist()).encode()


EDGES = [
    0.0,
    -0.0,
    np.nan,
    -np.nan,
    np.inf,
    -np.inf,
    5e-324,
    -2.2250738585072014e-308,
    1e-300,
    1.7976931348623157e308,
    0.5,
    1e-4,
    9.9999999949e-5,
    9.99999999500001e-5,
    1e-5,
    1e9,
    999999999.5,
    999999998.5,
    123456789.5,
    1e16,
    1e23,
    0.1,
    1 / 3,
    2.5,
    100.0,
    1e8,
    12345.0,
    1.5e-7,
    123456789012.0,
    -0.000123456789,
]


def test_edges_and_near_ties() -> None:
    a = np.array(EDGES * 3).reshape(-1, 5)
    assert b"".join(rows_text(a)) == python_text(a)


def test_random_bit_patterns_and_magnitudes() -> None:
    """Every double is equally likely as a bit pattern (all exponents, subnormals, NaNs),
    then values of the sizes traces hold, and decimals with few digits (exact ties)."""
    rng = np.random.default_rng(7)
    bits = rng.integers(0, 2**63, size=(20_000, 6), dtype=np.int64)
    signs = np.where(rng.random((20_000, 6)) < 0.5, 0, np.int64(-(2**63)))  # the sign bit
    a = np.concatenate(
        [
            (bits | signs).view(np.float64),
            rng.standard_normal((20_000, 6)) * 10.0 ** rng.integers(-12, 14, (20_000, 6)),
            np.round(rng.standard_normal((20_000, 6)) * 1e6) / 10.0 ** rng.integers(0, 8, (1, 6)),
        ]
    )
    assert b"".join(rows_text(a, chunk_rows=777)) == python_text(a)


def test_powers_of_ten_and_their_neighbours() -> None:
    """Where the decimal exponent changes: every power of ten the kernel formats, the
    doubles either side of it, and the values that round up to it at nine digits (the
    exponent is estimated from the binary one and corrected, so these are its edges)."""
    p = np.array([float(f"1e{k}") for k in range(-300, 309)])
    a = np.concatenate(
        [p, np.nextafter(p, 0.0), np.nextafter(p, np.inf), p * (1 - 4e-10), p * (1 - 6e-10)]
    )
    a = np.concatenate([a, -a]).reshape(-1, 1)
    assert b"".join(rows_text(a)) == python_text(a)


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=40))
def test_any_float(values: list[float]) -> None:
    a = np.array(values).reshape(-1, 1)
    assert b"".join(rows_text(a)) == python_text(a)


def test_shape_is_checked() -> None:
    with pytest.raises(ValueError, match="2-D"):
        rows_text(np.zeros(3))
