"""The telemetry rate meter: intervals between samples on the vehicle's clock."""

from __future__ import annotations

import math

from quadmrac_offboard.offboard.rate import RateMeter


def test_intervals_skip_repeats_and_reordered_samples() -> None:
    m = RateMeter()
    assert m.rate_hz == 0.0 and math.isnan(m.median_dt_s)
    for t in (1.000, 1.004, 1.004, 1.002, 1.010, 1.012):  # a repeat, then one late
        m.add(t)
    assert m.n == 6
    assert m.first == 1.000 and m.last == 1.012
    assert m.dt_min == 1.012 - 1.010 and m.dt_max == 1.010 - 1.004
    assert m.median_dt_s == 1.004 - 1.000  # of 0.004, 0.006, 0.002
    assert math.isclose(m.rate_hz, 5 / 0.012)
    d = m.as_dict()
    assert d["samples"] == 6 and d["dt_max_s"] == m.dt_max
