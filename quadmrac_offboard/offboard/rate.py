"""The telemetry rate as it is, not as requested: intervals between samples on the
vehicle's clock, counted in bounded memory (a reservoir of the latest for the median)."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

KEEP = 2048  # latest intervals kept for the median


class RateMeter:
    def __init__(self) -> None:
        self.n = 0
        self.first: float | None = None
        self.last: float | None = None
        self.dt_min = math.inf
        self.dt_max = 0.0
        self._recent: deque[float] = deque(maxlen=KEEP)

    def add(self, t: float) -> None:
        """One sample at vehicle time ``t`` (s); a time at or before the last is not an
        interval (a duplicate or a reordered sample)."""
        last = self.last
        if last is None:
            self.first = self.last = t
        elif t > last:
            dt = t - last
            self._recent.append(dt)
            if dt < self.dt_min:  # min() and max() without the calls (every period)
                self.dt_min = dt
            if dt > self.dt_max:
                self.dt_max = dt
            self.last = t
        self.n += 1

    @property
    def span_s(self) -> float:
        return 0.0 if self.first is None or self.last is None else self.last - self.first

    @property
    def rate_hz(self) -> float:
        """Mean rate over the span (0 with fewer than two samples)."""
        return (self.n - 1) / self.span_s if self.n > 1 and self.span_s > 0 else 0.0

    @property
    def median_dt_s(self) -> float:
        return float(np.median(np.array(self._recent))) if self._recent else math.nan

    def as_dict(self) -> dict[str, float]:
        return {
            "samples": self.n,
            "span_s": self.span_s,
            "rate_hz": self.rate_hz,
            "dt_median_s": self.median_dt_s if self._recent else 0.0,
            "dt_min_s": self.dt_min if self._recent else 0.0,
            "dt_max_s": self.dt_max,
        }
