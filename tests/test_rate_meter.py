"""The telemetry rate meter: intervals between samples on the vehicle's clock."""

from __future__ import annotations

import math

import numpy as np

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


def test_the_median_is_of_the_latest_intervals_only() -> None:
    """Past KEEP intervals the ring holds the latest KEEP (as a bounded deque would), the
    extremes stay those of the whole run."""
    import random
    from collections import deque

    from quadmrac_offboard.offboard.rate import KEEP

    rnd = random.Random(3)
    m = RateMeter()
    ref: deque[float] = deque(maxlen=KEEP)
    t, last = 0.0, None
    for k in range(3 * KEEP + 17):
        t += 0.02 if k < KEEP else rnd.choice((0.002, 0.004, 0.0041, 0.01))
        m.add(t)
        if last is not None:
            ref.append(t - last)
        last = t
    assert m.n == 3 * KEEP + 17
    assert m.median_dt_s == float(np.median(np.array(ref)))
    assert m.dt_min == min(ref) and m.dt_max > 0.0199 > max(ref)  # of the whole run
