"""The controller's latency (telemetry in, setpoint out) in fixed memory: a histogram of
1 µs bins up to 100 ms (an hour at 250 Hz as a list of floats would be ~30 MB)."""

from __future__ import annotations

from array import array

import numpy as np

BIN_S = 1e-6
N_BINS = 100_000  # the last bin holds everything at or past 100 ms


class LatencyHistogram:
    def __init__(self) -> None:
        # an array.array, not numpy: add() runs every period, and a numpy element's
        # increment costs twice an array's
        self.counts = array("q", bytes(8 * N_BINS))
        self.n = 0
        self.max_s = 0.0

    def __len__(self) -> int:
        return self.n

    def add(self, seconds: float) -> None:
        k = int(seconds / BIN_S) if seconds > 0 else 0
        self.counts[k if k < N_BINS - 1 else N_BINS - 1] += 1
        self.n += 1
        if seconds > self.max_s:  # max() without the call (it runs every period)
            self.max_s = seconds

    def percentile_us(self, q: float) -> float:
        """The ``q``-th percentile (µs, the bin's middle); 0 before any sample."""
        if not self.n:
            return 0.0
        rank = q / 100.0 * (self.n - 1)
        cum = np.cumsum(np.frombuffer(self.counts, dtype=np.int64))
        k = int(np.searchsorted(cum, rank, side="right"))
        return (min(k, N_BINS - 1) + 0.5) * BIN_S * 1e6
