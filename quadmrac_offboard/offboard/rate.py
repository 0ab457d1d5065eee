"""The telemetry rate as it is, not as requested: intervals between samples on the
vehicle's clock, counted in fixed memory (a ring of the latest for the median).

The meter's state is two arrays, so that the in-flight path (offboard/period_kernel.py)
counts a sample with the same compiled call as :meth:`RateMeter.add`, without a Python
object per sample.
"""

from __future__ import annotations

import math

import numpy as np

from quadmrac_offboard.common.jit import entry_for, hot

KEEP = 2048  # latest intervals kept for the median

# The state row: samples, first and last time (NaN before any), the interval extremes,
# the ring's next slot and how many of its slots hold an interval.
R_N, R_FIRST, R_LAST, R_DT_MIN, R_DT_MAX, R_HEAD, R_KEPT = range(7)
N_R = 7


@hot
def rate_add(st: np.ndarray, ring: np.ndarray, t: float) -> None:
    """One sample at vehicle time ``t`` (s); a time at or before the last is not an
    interval (a duplicate or a reordered sample)."""
    if st[R_N] == 0:
        st[R_FIRST] = t
        st[R_LAST] = t
    elif t > st[R_LAST]:
        dt = t - st[R_LAST]
        h = int(st[R_HEAD])
        ring[h] = dt
        st[R_HEAD] = h + 1 if h + 1 < ring.size else 0
        if st[R_KEPT] < ring.size:
            st[R_KEPT] += 1
        if dt < st[R_DT_MIN]:
            st[R_DT_MIN] = dt
        if dt > st[R_DT_MAX]:
            st[R_DT_MAX] = dt
        st[R_LAST] = t
    st[R_N] += 1


class RateMeter:
    def __init__(self) -> None:
        self.st = np.array([0.0, math.nan, math.nan, math.inf, 0.0, 0.0, 0.0])
        self.ring = np.zeros(KEEP)
        self._add = entry_for(rate_add, (self.st, self.ring, 0.0))

    def add(self, t: float) -> None:
        self._add(self.st, self.ring, float(t))

    @property
    def n(self) -> int:
        return int(self.st[R_N])

    @property
    def first(self) -> float | None:
        return float(self.st[R_FIRST]) if self.n else None

    @property
    def last(self) -> float | None:
        return float(self.st[R_LAST]) if self.n else None

    @property
    def dt_min(self) -> float:
        return float(self.st[R_DT_MIN])

    @property
    def dt_max(self) -> float:
        return float(self.st[R_DT_MAX])

    @property
    def _kept(self) -> int:
        return int(self.st[R_KEPT])

    @property
    def span_s(self) -> float:
        return 0.0 if not self.n else float(self.st[R_LAST] - self.st[R_FIRST])

    @property
    def rate_hz(self) -> float:
        """Mean rate over the span (0 with fewer than two samples)."""
        return (self.n - 1) / self.span_s if self.n > 1 and self.span_s > 0 else 0.0

    @property
    def median_dt_s(self) -> float:
        k = self._kept
        return float(np.median(self.ring[:k])) if k else math.nan

    def as_dict(self) -> dict[str, float]:
        kept = self._kept
        return {
            "samples": self.n,
            "span_s": self.span_s,
            "rate_hz": self.rate_hz,
            "dt_median_s": self.median_dt_s if kept else 0.0,
            "dt_min_s": self.dt_min if kept else 0.0,
            "dt_max_s": self.dt_max,
        }
