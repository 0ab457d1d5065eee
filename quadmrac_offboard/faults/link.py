"""One direction of a faulty link, without I/O or clock: datagrams go in with their send
time, come out with their delivery time. The proxy, the controller's in-process injector
and the report's virtual-time runs all push through this same pipeline.

Seeded per (profile seed, direction), so a run replays exactly from its profile; each stage
draws from the generator only when it is configured, so adding a stage to a profile does
not change the draws of the others... except through the datagrams it removes.
"""

from __future__ import annotations

import heapq
import random
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from quadmrac_offboard.common.fault_profile import LinkFaults


@dataclass
class LinkStats:
    """What the pipeline did, by stage (datagram counts unless stated)."""

    offered: int = 0
    delivered: int = 0
    lost_outage: int = 0
    lost_random: int = 0  # Bernoulli
    lost_burst: int = 0  # Gilbert-Elliott
    lost_queue: int = 0  # bandwidth queue overflow
    duplicated: int = 0
    corrupted: int = 0
    reordered: int = 0  # held back on purpose
    overtaken: int = 0  # delivered after a datagram offered later (measured at the output)
    bytes_delivered: int = 0
    delay_sum_s: float = 0.0
    delay_sq_sum_s2: float = 0.0
    bad_periods: int = 0  # Gilbert-Elliott entries into Bad
    corrupted_payloads: list[bytes] = field(default_factory=list)  # kept for the suite's check

    @property
    def lost(self) -> int:
        return self.lost_outage + self.lost_random + self.lost_burst + self.lost_queue

    def as_dict(self) -> dict[str, float]:
        n = max(1, self.delivered)
        mean = self.delay_sum_s / n
        var = max(0.0, self.delay_sq_sum_s2 / n - mean * mean)
        return {
            "offered": self.offered,
            "delivered": self.delivered,
            "lost_outage": self.lost_outage,
            "lost_random": self.lost_random,
            "lost_burst": self.lost_burst,
            "lost_queue": self.lost_queue,
            "duplicated": self.duplicated,
            "corrupted": self.corrupted,
            "reordered": self.reordered,
            "overtaken": self.overtaken,
            "bytes_delivered": self.bytes_delivered,
            "delay_mean_s": mean,
            "delay_std_s": var**0.5,
            "bad_periods": self.bad_periods,
        }


@dataclass
class Origin:
    """The link's t = 0 (its first datagram, either way), shared by its two directions so a
    scheduled outage cuts both at the same instant."""

    t0: float | None = None


class FaultPipe:
    """push(t, data) datagrams in; pop_due(t) those whose delivery time has come."""

    def __init__(
        self,
        spec: LinkFaults,
        seed: int,
        direction: str,
        keep_corrupted: bool = False,
        origin: Origin | None = None,
    ) -> None:
        self.spec = spec
        self.rng = random.Random(f"quadmrac-link:{seed}:{direction}")
        self.stats = LinkStats()
        self.keep_corrupted = keep_corrupted
        self.origin = origin if origin is not None else Origin()
        self.bad = False  # Gilbert-Elliott state
        self.link_free_at = 0.0  # bandwidth: when the link finishes its current datagram
        self.queued: deque[tuple[float, int]] = deque()  # (leaves the queue at, bytes)
        self.backlog = 0  # bytes in the queue
        self.last_fifo = 0.0  # latest delivery time of an in-order datagram
        self._heap: list[tuple[float, int, bytes, Any]] = []
        self._seq = 0  # offer order: ties and overtaking are judged by it
        self._max_seq_out = -1

    @property
    def pending(self) -> int:
        return len(self._heap)

    def next_due(self) -> float | None:
        return self._heap[0][0] if self._heap else None

    def in_outage(self, t: float) -> bool:
        if self.origin.t0 is None:
            return False
        rel = t - self.origin.t0
        return any(o.start_s <= rel < o.start_s + o.duration_s for o in self.spec.outages)

    def push(self, t: float, data: bytes, tag: Any = None) -> None:
        """Offer one datagram at time t; ``tag`` (e.g. its source address) travels with it."""
        s, st, rng = self.spec, self.stats, self.rng
        if self.origin.t0 is None:
            self.origin.t0 = t
        st.offered += 1
        if s.outages and self.in_outage(t):
            st.lost_outage += 1
            return
        if s.loss > 0.0 and rng.random() < s.loss:
            st.lost_random += 1
            return
        ge = s.gilbert_elliott
        if ge.p > 0.0:
            # The state moves first, then this datagram's fate is drawn in the new state.
            if self.bad:
                if rng.random() < ge.r:
                    self.bad = False
            elif rng.random() < ge.p:
                self.bad = True
                st.bad_periods += 1
            pl = ge.loss_bad if self.bad else ge.loss_good
            if pl > 0.0 and rng.random() < pl:
                st.lost_burst += 1
                return
        copies = 1
        if s.duplicate > 0.0 and rng.random() < s.duplicate:
            copies = 2
            st.duplicated += 1
        for _ in range(copies):
            self._transmit(t, data, tag)

    def _transmit(self, t: float, data: bytes, tag: Any) -> None:
        s, st, rng = self.spec, self.stats, self.rng
        if s.corrupt > 0.0 and rng.random() < s.corrupt and data:
            buf = bytearray(data)
            for _ in range(s.corrupt_bits):
                bit = rng.randrange(len(buf) * 8)
                buf[bit >> 3] ^= 1 << (bit & 7)
            data = bytes(buf)
            st.corrupted += 1
            if self.keep_corrupted:
                st.corrupted_payloads.append(data)
        depart = t
        if s.bandwidth_bps > 0.0:
            while self.queued and self.queued[0][0] <= t:
                self.backlog -= self.queued.popleft()[1]
            size = len(data) + s.overhead_bytes
            if self.backlog + size > s.queue_bytes:
                st.lost_queue += 1
                return
            depart = max(t, self.link_free_at) + size * 8.0 / s.bandwidth_bps
            self.link_free_at = depart
            self.queued.append((depart, size))
            self.backlog += size
        delay = s.delay_s
        if s.jitter_s > 0.0:
            if s.jitter_dist == "normal":
                delay += rng.gauss(0.0, s.jitter_s)
            elif s.jitter_dist == "uniform":
                delay += rng.uniform(-s.jitter_s, s.jitter_s)
            else:
                delay += rng.expovariate(1.0 / s.jitter_s)
            delay = max(0.0, delay)
        due = depart + delay
        held = s.reorder > 0.0 and rng.random() < s.reorder
        if held:
            st.reordered += 1
            due += s.reorder_delay_s
        elif s.keep_order or s.jitter_s == 0.0:
            due = max(due, self.last_fifo)
            self.last_fifo = due
        heapq.heappush(self._heap, (due, self._seq, data, tag))
        self._seq += 1
        st.delay_sum_s += due - t
        st.delay_sq_sum_s2 += (due - t) ** 2

    def pop_due(self, t: float) -> list[tuple[bytes, Any]]:
        """(datagram, tag) due by ``t``, in delivery order."""
        out: list[tuple[bytes, Any]] = []
        h, st = self._heap, self.stats
        while h and h[0][0] <= t:
            _, seq, data, tag = heapq.heappop(h)
            if seq < self._max_seq_out:
                st.overtaken += 1
            else:
                self._max_seq_out = seq
            st.delivered += 1
            st.bytes_delivered += len(data)
            out.append((data, tag))
        return out

    def flush(self) -> list[tuple[bytes, Any]]:
        """Everything still in flight, in delivery order (at shutdown)."""
        return self.pop_due(float("inf"))
