"""The batch kernel's command shapes: the square wave is the sine's sign, edges included."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from quadmrac_offboard.control.reference import square_high as _square_high


@given(tau=st.floats(0.0, 1e4), period=st.floats(0.01, 100.0))
def test_square_wave_is_the_sign_of_the_sine(tau: float, period: float) -> None:
    assert _square_high(tau, period) == (math.sin(2.0 * math.pi * tau / period) >= 0.0)


def test_square_wave_at_its_edges_and_on_a_grid() -> None:
    """Every sample of a 1 kHz and a 5 kHz run of 200 s, edges among them."""
    for dt, period in ((0.001, 40.0), (0.0002, 40.0), (0.001, 3.0), (0.0002, 0.7)):
        for k in range(int(200.0 / dt)):
            tau = k * dt
            want = math.sin(2.0 * math.pi * tau / period) >= 0.0
            if _square_high(tau, period) != want:
                raise AssertionError(f"dt {dt} period {period} k {k}: {not want} != {want}")
