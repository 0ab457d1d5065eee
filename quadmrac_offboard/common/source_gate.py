"""Who else may use the controller's time: a budget per source for everything that is not
the vehicle's stream, and a total one past which the shared socket stops being read for a
moment (a flood is shed by the kernel, counted here, and costs the flight nothing)."""

from __future__ import annotations

from collections import Counter

from quadmrac_offboard.common.udp import Addr

WINDOW_S = 0.1
PER_SOURCE = 50  # datagrams per window per source (500/s: a ground station sends ~50/s)
TOTAL = 200  # datagrams per window from all other sources before the socket is paused
MAX_SOURCES = 64  # sources tracked per window; a scan of many ports is shed as a flood


class SourceGate:
    def __init__(
        self, per_source: int = PER_SOURCE, total: int = TOTAL, window_s: float = WINDOW_S
    ) -> None:
        self.per_source = per_source
        self.total = total
        self.window_s = window_s
        self._window_start = -1e9
        self._counts: Counter[Addr] = Counter()
        self._n = 0
        self.admitted = 0
        self.shed = 0
        self.flood_shed = 0

    def admit(self, addr: Addr, now: float) -> str:
        """ "ok", "shed" (over this source's budget) or "pause" (a flood: stop reading)."""
        if now - self._window_start >= self.window_s:
            self._window_start = now
            self._counts.clear()
            self._n = 0
        self._n += 1
        if self._n > self.total or (addr not in self._counts and len(self._counts) >= MAX_SOURCES):
            self.flood_shed += 1
            return "pause"
        self._counts[addr] += 1
        if self._counts[addr] > self.per_source:
            self.shed += 1
            return "shed"
        self.admitted += 1
        return "ok"

    def stats(self) -> dict[str, int]:
        return {"admitted": self.admitted, "shed": self.shed, "flood_shed": self.flood_shed}
