"""``quadmrac fly``: the session over a real UDP socket (pymavlink's dialect for the bytes).

Event-driven: every datagram is decoded and handed to the session at once, and what it
returns is sent before the next datagram is read; one timer, armed at the session's
``next_deadline()``, runs the telemetry watchdog, the heartbeat fallback and the connect
timeout.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from quadmrac_offboard.common.codec import MavCodec, Signing
from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.fault_profile import FaultProfile
from quadmrac_offboard.common.links import LinkSpec, parse_link
from quadmrac_offboard.common.tlog import AnchoredClock, TlogWriter
from quadmrac_offboard.common.udp import Addr, UdpEndpoint
from quadmrac_offboard.faults.runtime import FaultyEndpoint, endpoint_for
from quadmrac_offboard.offboard.session import WANTED_MSGIDS, FlightSession, Phase
from quadmrac_offboard.results import write_trace_csv

LOG = logging.getLogger(__name__)
# Session events shown as warnings (the rest as information).
WARN_EVENTS = frozenset(
    {"error", "link_lost", "left_offboard", "offboard_denied", "disarmed", "other_vehicle"}
)


class FlyApp:
    def __init__(
        self,
        cfg: ExperimentConfig,
        connect: LinkSpec | str = "udpin:0.0.0.0:14540",
        tlog: str | Path | None = None,
        duration_s: float | None = None,
        progress: bool = True,
        wall_timeout_s: float = 600.0,
        signing: Signing | None = None,
        require_signed: bool = False,
        link_faults: FaultProfile | None = None,
    ) -> None:
        self.cfg = cfg
        self.link = parse_link(connect) if isinstance(connect, str) else connect
        if self.link.kind not in ("udpin", "udpout"):
            raise ValueError(f"--connect {self.link.text}: {self.link.kind} is not available yet")
        self.mode, self.addr = self.link.kind, (self.link.host, self.link.port)
        self.session = FlightSession(cfg, duration_s)
        self.codec = MavCodec(
            cfg.offboard.sysid, cfg.offboard.compid, signing=signing, require_signed=require_signed
        )
        # Stamped on the vehicle's clock once an ATTITUDE has given it (wall time then +
        # vehicle time since): a lockstep flight's tlog shows its real duration, and in
        # real time the two clocks agree (common/tlog.py: AnchoredClock).
        vehicle_clock = AnchoredClock(
            lambda: self.session.vt if self.session.last_att_wall is not None else None,
            "the vehicle's time since boot (ATTITUDE.time_boot_ms)",
        )
        self.tlog = TlogWriter(tlog, vehicle_clock) if tlog else None
        self.tlog_path = str(tlog) if tlog else None
        # With a fault profile, the link faults act on this socket (in-process injection).
        self.endpoint: UdpEndpoint = endpoint_for(link_faults, keep_corrupted=True)
        self.fault_profile = link_faults.name if link_faults is not None else None
        self.vehicle: Addr | None = self.addr if self.mode == "udpout" else None
        self.latencies: list[float] = []
        self.rx = 0
        self.tx = 0
        self.progress = progress
        self.wall_timeout_s = wall_timeout_s
        self._done = asyncio.Event()
        self._bar: Any = None
        self._bar_t = 0.0
        self._fly_t0: float | None = None  # wall time of the first and last flight step
        self._fly_t1 = 0.0
        self.gcs_peers: dict[Addr, float] = {}
        self._timer: asyncio.TimerHandle | None = None
        self._timer_at = math.inf
        self._said = 0  # session events already shown

    def _send(self, msgs: list[Any]) -> None:
        if not msgs or self.vehicle is None:
            return
        for m in msgs:
            self.endpoint.send(self._pack(m), self.vehicle)

    def _pack(self, m: Any) -> bytes:
        """One outgoing frame, logged and counted."""
        raw = self.codec.pack(m)
        if self.tlog is not None:
            self.tlog.write(raw)
        self.tx += 1
        return raw

    def _send_gcs(self) -> None:
        """What the session queued for ground stations, to every other peer heard in the
        last 10 s (a GCS talks to the controller's port directly, or via a router)."""
        box = self.session.gcs.outbox
        if not box:
            return
        msgs = box[:]
        box.clear()
        now = time.monotonic()
        peers = [a for a, seen in self.gcs_peers.items() if now - seen < 10.0 and a != self.vehicle]
        for m in msgs:
            raw = self._pack(m)
            for a in peers:
                self.endpoint.send(raw, a)

    def _on_datagram(self, data: bytes, addr: Addr) -> None:
        t_in = time.perf_counter()
        if self.tlog is not None:
            self.tlog.write_datagram(data)
        s = self.session
        for f in self.codec.feed(data, WANTED_MSGIDS):
            self.rx += 1
            out = s.on_frame(f, time.monotonic())
            if s.target is not None and (f.sysid, f.compid) == s.target:
                self.vehicle = addr  # reply where the vehicle speaks from (it may move)
            self._send(out)
            if out and f.msgid == 30 and s.phase == Phase.FLY:
                self.latencies.append(time.perf_counter() - t_in)
                if self._fly_t0 is None:
                    self._fly_t0 = t_in
                self._fly_t1 = time.perf_counter()
        if addr != self.vehicle:
            self.gcs_peers[addr] = time.monotonic()
        self._send_gcs()
        self._after_input()

    def _after_input(self) -> None:
        """After anything the session handled: what it says, the end, the progress bar,
        the timer."""
        self._say()
        if self.session.finished:
            self._done.set()
        self._tick_bar()
        self._rearm()

    def _say(self) -> None:
        """The session's new events and the vehicle's STATUSTEXTs, as they happen."""
        s = self.session
        while self._said < len(s.events):
            e = s.events[self._said]
            self._said += 1
            level = logging.WARNING if e["kind"] in WARN_EVENTS else logging.INFO
            LOG.log(level, "%s", e["text"])
        while s.vehicle_texts:
            severity, text = s.vehicle_texts.popleft()
            # MAV_SEVERITY: 0-4 emergency..warning, 5 notice, 6 info, 7 debug
            level = logging.WARNING if severity <= 4 else logging.INFO
            LOG.log(level if severity < 7 else logging.DEBUG, "vehicle: %s", text)

    def _rearm(self) -> None:
        """Arm the one timer at the session's next deadline (an armed earlier one stays:
        it fires, finds nothing due, and re-arms)."""
        d = self.session.next_deadline()
        if d is None or d >= self._timer_at:
            return
        if self._timer is not None:
            self._timer.cancel()
        self._timer_at = d
        self._timer = asyncio.get_running_loop().call_at(d, self._fire)

    def _fire(self) -> None:
        self._timer = None
        self._timer_at = math.inf
        # the loop's clock is time.monotonic(), the session's wall clock
        self._send(self.session.on_timer(time.monotonic()))
        self._send_gcs()
        self._after_input()

    def _tick_bar(self) -> None:
        if self._bar is None:
            return
        t = self.session.flight_time()
        n = min(round(t, 1), self._bar.total)
        if n - self._bar_t >= 0.5 or (
            self.session.phase in (Phase.DONE, Phase.FAILED) and n != self._bar.n
        ):
            self._bar.n = n
            self._bar.set_postfix_str(self.session.phase.value)
            self._bar.refresh()
            self._bar_t = n

    def _start_timers(self) -> asyncio.TimerHandle:
        """The session's clock starts now; the wall-clock limit of the whole run."""
        loop = asyncio.get_running_loop()
        self.session.start(time.monotonic())
        self._rearm()

        def give_up() -> None:
            if not self.session.finished:
                self.session.abort(f"wall-clock timeout of {self.wall_timeout_s:g} s")
            self._done.set()

        return loop.call_later(self.wall_timeout_s, give_up)

    def _stop_timers(self, limit: asyncio.TimerHandle) -> None:
        limit.cancel()
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    async def run(self) -> dict[str, Any]:
        bind = self.addr if self.mode == "udpin" else ("0.0.0.0", 0)
        if self.progress:
            from tqdm import tqdm

            self._bar = tqdm(
                total=self.session.duration_s,
                unit="s",
                desc="fly",
                file=sys.stderr,
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s {postfix}",
            )
        await self.endpoint.open(bind, self._on_datagram)
        self.endpoint.set_busy_poll(self.cfg.offboard.busy_poll_s)
        if self.mode == "udpin":
            LOG.info("waiting for a heartbeat on %s", self.link)
        else:
            LOG.info("calling the vehicle at %s", self.link)
        if self.mode == "udpout":
            self._send([self.session.heartbeat()])  # a udpout partner waits to hear us
        limit = self._start_timers()
        try:
            await self._done.wait()
        finally:
            self._stop_timers(limit)
            self.endpoint.close()
            if self.tlog is not None:
                self.tlog.close()
            if self._bar is not None:
                self._tick_bar()
                self._bar.close()
        return self.summary()

    def summary(self) -> dict[str, Any]:
        s = self.session
        doc = s.summary()
        lat = np.array(self.latencies) * 1e6 if self.latencies else np.zeros(1)
        doc["clock"] = "vehicle"
        doc["link"] = {
            "rx": self.rx,
            "tx": self.tx,
            "lost_s": s.record.lost_s,
            "losses": s.record.losses,
            "rejected": dict(self.codec.rejects),
            "loss_detect_s": s.record.loss_detect_s,
        }
        if isinstance(self.endpoint, FaultyEndpoint):
            doc["link"]["faults"] = {"profile": self.fault_profile, **self.endpoint.stats()}
        doc["latency_us"] = {
            "p50": float(np.percentile(lat, 50)),
            "p99": float(np.percentile(lat, 99)),
        }
        wall = self._fly_t1 - self._fly_t0 if self._fly_t0 is not None else 0.0
        doc["flight_wall_s"] = wall
        doc["speed_vs_real_time"] = s.flight_time() / wall if wall > 0 else 0.0
        doc["failsafes"] = [
            e for e in s.events if e["kind"] in ("left_offboard", "link_lost", "vehicle")
        ]
        doc["tlogs"] = [self.tlog_path] if self.tlog_path else []
        return doc

    def write_trace(self, path: str | Path) -> None:
        write_trace_csv(path, self.session.record.trace_array())


def write_summary(doc: dict[str, Any], path: str | Path) -> None:
    Path(path).write_text(json.dumps(doc, indent=2) + "\n")
