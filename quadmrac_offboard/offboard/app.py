"""``quadmrac fly``: the session over a real link (UDP, TCP or a serial port:
common/transports.py; pymavlink's dialect for the bytes).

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
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common.codec import MavCodec, Signing
from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.fault_profile import FaultProfile
from quadmrac_offboard.common.links import LinkSpec, parse_link
from quadmrac_offboard.common.source_gate import SourceGate
from quadmrac_offboard.common.tlog import AnchoredClock, TlogWriter
from quadmrac_offboard.common.transports import (
    StreamTransport,
    Transport,
    UdpTransport,
    transport_for,
)
from quadmrac_offboard.common.udp import Addr, UdpEndpoint
from quadmrac_offboard.faults.runtime import FaultyEndpoint, endpoint_for
from quadmrac_offboard.offboard import period_kernel as pk
from quadmrac_offboard.offboard.fast_period import FastPeriod
from quadmrac_offboard.offboard.latency import LatencyHistogram
from quadmrac_offboard.offboard.session import WANTED_MSGIDS, FlightSession, Phase
from quadmrac_offboard.results import TraceWriter, write_trace_csv

LOG = logging.getLogger(__name__)
# What is read from anyone but the vehicle: heartbeats (who the ground stations are) and
# the parameter protocol.
GCS_MSGIDS = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_HEARTBEAT,
        mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
        mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
        mavlink.MAVLINK_MSG_ID_PARAM_SET,
    }
)
FLOOD_PAUSE_S = 0.1
DRAIN_MAX = 256  # datagrams read per wake-up beyond the first (asyncio's way is one)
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
        wall_timeout_s: float | None = None,
        signing: Signing | None = None,
        require_signed: bool = False,
        link_faults: FaultProfile | None = None,
        trace: str | Path | None = None,
        keep_trace: bool = True,
        fast: bool = True,
    ) -> None:
        self.cfg = cfg
        self.link = parse_link(connect) if isinstance(connect, str) else connect
        self.mode = self.link.kind
        self.session = FlightSession(cfg, duration_s)
        # --trace: rows go to the file as they are made; kept in memory only if asked
        self.trace_writer = TraceWriter(trace) if trace else None
        if self.trace_writer is not None or not keep_trace:
            self.session.trace_to(self.trace_writer, keep=keep_trace)
        # light: the telemetry flown on decodes to its fields only (common/codec.py)
        self.codec = MavCodec(
            cfg.offboard.sysid,
            cfg.offboard.compid,
            signing=signing,
            require_signed=require_signed,
            light=True,
        )
        # Stamped on the vehicle's clock once an ATTITUDE has given it (wall time then +
        # vehicle time since): a lockstep flight's tlog shows its real duration, and in
        # real time the two clocks agree (common/tlog.py: AnchoredClock).
        vehicle_clock = AnchoredClock(
            lambda: self.session.vt if self.session.last_att_wall is not None else None,
            "the vehicle's time since boot (ATTITUDE.time_boot_ms)",
        )
        self.tlog = TlogWriter(tlog, vehicle_clock) if tlog else None
        # The in-flight path (offboard/fast_period.py): steady flight in one compiled call
        # per datagram; off (``fast=False``) the general path takes every datagram, as it
        # does on a signed link (whose frames need their signatures checked).
        clock = vehicle_clock.st if self.tlog is not None else None
        self.fast = FastPeriod(self.session, clock) if fast and signing is None else None
        self.tlog_path = str(tlog) if tlog else None
        # With a fault profile, the link faults act on this socket (in-process injection).
        udp = self.link.kind in ("udpin", "udpout")
        if link_faults is not None and link_faults.has_link_faults and not udp:
            raise ValueError(
                f"--faults: in-process link faults act on UDP links, not {self.link.kind}; "
                "put the proxy (quadmrac faults) in front of it instead"
            )
        # The link's socket, and (listening on UDP) the vehicle's own once it is found; the
        # profile's link faults act on the vehicle's (its stream is the faulty link).
        self.endpoint: UdpEndpoint = endpoint_for(link_faults, keep_corrupted=True)
        listens_udp = self.link.kind == "udpin"
        self.transport: Transport = transport_for(
            self.link, None if listens_udp else (self.endpoint if udp else None)
        )
        self.vehicle_ep: UdpEndpoint | None = None
        self.gate = SourceGate()
        self.impostor_frames = 0
        self.fault_profile = link_faults.name if link_faults is not None else None
        # The vehicle's address: a UDP peer learnt from its datagrams (udpin) or given
        # (udpout); a stream has one other end.
        self.vehicle: Addr | None = None if self.link.listens and udp else ("", 0)
        self.latencies = LatencyHistogram()
        self.rx = 0
        self.tx = 0
        self.progress = progress
        # A net for a run that hangs, not a limit on flights: it grows with the flight
        # (a fixed 600 s ended every real-time flight longer than about 9 minutes), with
        # room for a lockstep flight slower than real time on a busy machine.
        self.wall_timeout_s = (
            wall_timeout_s
            if wall_timeout_s is not None
            else max(
                600.0,
                cfg.offboard.connect_timeout_s + 3.0 * self.session.duration_s + 120.0,
            )
        )
        self._done = asyncio.Event()
        self._bar: Any = None
        self._bar_t = 0.0
        self._fly_t0: float | None = None  # wall time of the first and last flight step
        self._fly_t1 = 0.0
        self._fly_vt = 0.0  # the flight's vehicle time at its last step (not the landing's)
        self.gcs_peers: dict[Addr, float] = {}
        self._timer: asyncio.TimerHandle | None = None
        self._timer_at = math.inf
        self._said = 0  # session events already shown
        self._interrupted = False

    def _fly_fast(self, data: bytes) -> bool:
        """A datagram of the steady flight through the in-flight path; False (nothing
        done) if it is not one the path covers. What _from_vehicle and _after_input do,
        less what cannot happen in steady flight: no event, no end, no earlier deadline
        (the armed timer stays; it fires, finds nothing due and re-arms)."""
        t_in = time.perf_counter()
        fast = self.fast
        assert fast is not None
        codec = self.codec
        size = fast.run(data, time.monotonic(), codec.seq)
        if size == pk.BAIL:
            return False
        if size:
            codec.count_sent_many(1, size)  # our sequence number moves on, as with a send
            self.tx += 1
        try:
            if size:
                self._to_vehicle(fast.out[:size].tobytes())
        finally:
            # what the answer did not need, once it has gone (in lockstep the vehicle
            # steps meanwhile), and whatever the send did
            t_out = time.perf_counter()
            fast.finish()
        codec.count_decoded(fast.rx, fast.skipped)
        self.rx += fast.rx
        if size:
            self.latencies.add(t_out - t_in)
            if self._fly_t0 is None:
                self._fly_t0 = t_in
            self._fly_t1 = t_out
            self._fly_vt = fast.t
        if fast.n_records:  # the datagram's and the answer's, stamped by the kernel
            assert self.tlog is not None
            self.tlog.append_records(fast.records, fast.n_records, fast.last_stamp)
        if self.session.gcs.outbox:
            self._send_gcs()
        if self._bar is not None:
            self._tick_bar()
        if self._timer is None:
            self._rearm()
        return True

    def _send(self, msgs: list[Any]) -> None:
        if not msgs or self.vehicle is None:
            return
        for m in msgs:
            self._to_vehicle(self._pack(m))

    def _to_vehicle(self, raw: bytes) -> None:
        """One packed frame to the vehicle: on its own, connected socket once it has one,
        else to its address on the link's (a stream link has one other end)."""
        if self.vehicle_ep is not None:
            self.vehicle_ep.send(raw, None)
        else:
            self.transport.send(raw, self.vehicle if self.vehicle != ("", 0) else None)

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
        # diagnostics are built while someone gets them (a ground station heard makes it so)
        self.session.gcs.listening = bool(peers)
        if not peers:
            return  # a stream link has no ground station beside the vehicle
        for m in msgs:
            raw = self._pack(m)
            for a in peers:
                self.transport.send(raw, a)

    def _on_datagram(self, data: bytes, addr: Addr) -> None:
        """A datagram on the link's socket: the vehicle's (until its own socket is open,
        and always on a stream or a udpout link), or another peer's."""
        if self.vehicle is not None and self.vehicle != ("", 0) and addr != self.vehicle:
            self._from_other(data, addr)
        else:
            self._from_vehicle(data, addr)

    def _from_vehicle(self, data: bytes, addr: Addr) -> None:
        fast = self.fast
        if (
            fast is not None
            and self.vehicle is not None
            and self.session.in_steady_flight()
            and self._fly_fast(data)
        ):
            return
        t_in = time.perf_counter()
        tlog = self.tlog
        spans = self.codec.split(data)  # once, for the log and the decoder
        if tlog is not None:
            tlog.hold()  # this datagram and the answers to it: one write
            tlog.write_datagram(data, spans=spans)
        try:
            s = self.session
            for f in self.codec.feed(data, WANTED_MSGIDS, spans):
                self.rx += 1
                had_target = s.target is not None
                out = s.on_frame(f, time.monotonic())
                if not had_target and s.target is not None and self.vehicle is None:
                    self._lock_address(addr)
                self._send(out)
                if out and f.msgid == 30 and s.phase == Phase.FLY:
                    self.latencies.add(time.perf_counter() - t_in)
                    if self._fly_t0 is None:
                        self._fly_t0 = t_in
                    self._fly_t1 = time.perf_counter()
                    self._fly_vt = s.flight_time()
            self._send_gcs()
            self._after_input()
        finally:
            if tlog is not None:
                tlog.release()

    def _lock_address(self, addr: Addr) -> None:
        """The vehicle is found: its address is the only one whose frames fly. On a
        listening UDP link a socket connected to it takes its stream from now on (the
        kernel keeps everyone else's datagrams on the shared one)."""
        self.vehicle = addr
        LOG.debug("vehicle at %s:%d", addr[0], addr[1])
        if self.mode == "udpin":
            asyncio.get_running_loop().create_task(self._open_vehicle_socket(addr))

    async def _open_vehicle_socket(self, addr: Addr) -> None:
        ep = self.endpoint  # the one with the profile's link faults, if any
        try:
            await ep.open(
                (self.link.host, self.link.port),
                self._from_vehicle,
                share_port=True,
                connect=addr,
            )
        except OSError as exc:  # the shared socket still works: stay on it
            LOG.warning("no socket of the vehicle's own (%s): flying on the shared one", exc)
            return
        ep.set_busy_poll(self.cfg.offboard.busy_poll_s)
        ep.set_drain(DRAIN_MAX)
        self.vehicle_ep = ep

    def _from_other(self, data: bytes, addr: Addr) -> None:
        """Anyone but the vehicle: ground stations may read and (if allowed) set the
        controller's parameters; a frame in the vehicle's name from here is counted and
        dropped; past a per-source budget, datagrams are shed (a flood costs the flight
        nothing but these counters)."""
        now = time.monotonic()
        verdict = self.gate.admit(addr, now)
        if verdict == "pause":
            self.transport_endpoint_pause()
            return
        if verdict == "shed":
            return
        s = self.session
        for f in self.codec.feed(data, GCS_MSGIDS):
            if s.target is not None and f.sysid == s.target[0]:
                self.impostor_frames += 1  # the vehicle's ids from another address
                continue
            self.rx += 1
            self.gcs_peers[addr] = now
            s.gcs.listening = True
            if f.msgid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                s.gcs.saw_heartbeat(f)
            else:
                self._send(s.on_frame(f, now))
        self._send_gcs()
        self._after_input()

    def transport_endpoint_pause(self) -> None:
        """A flood on the shared socket: stop reading it for a moment (the kernel drops
        what overflows); the vehicle's own socket is not touched."""
        if self.vehicle_ep is not None and isinstance(self.transport, UdpTransport):
            self.transport.endpoint.pause(FLOOD_PAUSE_S)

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
            if e["kind"] == "interrupted":
                continue  # interrupt() has said so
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

    def interrupt(self) -> None:
        """Ctrl-C or SIGTERM: the session asks the vehicle for the configured action; the
        run ends when it is confirmed, or after offboard.interrupt_wait_s. A second
        interrupt ends the process at once."""
        if self._interrupted:
            print("quadmrac fly: interrupted again: exiting now", file=sys.stderr, flush=True)
            os._exit(130)
        self._interrupted = True
        LOG.warning("interrupted: asking the vehicle to %s", self.cfg.offboard.interrupt_action)
        self.session.interrupt()
        self._send(self.session.take_queued())
        self._after_input()

        def give_up() -> None:
            if not self.session.finished:
                self.session.abort(
                    f"interrupted: the vehicle did not confirm {self.cfg.offboard.interrupt_action}"
                    f" within {self.cfg.offboard.interrupt_wait_s:g} s"
                )
            self._done.set()

        asyncio.get_running_loop().call_later(self.cfg.offboard.interrupt_wait_s, give_up)

    def _stop_timers(self, limit: asyncio.TimerHandle) -> None:
        limit.cancel()
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    async def run(self, handle_signals: bool = False) -> dict[str, Any]:
        """Fly; with ``handle_signals``, SIGINT and SIGTERM interrupt the flight (the CLI)."""
        if self.progress:
            from tqdm import tqdm

            self._bar = tqdm(
                total=self.session.duration_s,
                unit="s",
                desc="fly",
                file=sys.stderr,
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s {postfix}",
            )
        await self.transport.open(self._on_datagram)
        if isinstance(self.transport, UdpTransport):
            self.transport.endpoint.set_busy_poll(self.cfg.offboard.busy_poll_s)
            self.transport.endpoint.set_drain(DRAIN_MAX)
        if self.link.kind == "udpin" and not self.cfg.offboard.gcs_allow:
            LOG.warning(
                "the first ground station heard may change the MRAC's parameters in flight "
                "(--gcs-allow SYSID to name who may)"
            )
        if self.link.listens:
            LOG.info("waiting for a heartbeat on %s", self.link)
        else:
            LOG.info("calling the vehicle at %s", self.link)
            self._send([self.session.heartbeat()])  # a udpout partner waits to hear us
        loop = asyncio.get_running_loop()
        if handle_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, self.interrupt)
        limit = self._start_timers()
        try:
            await self._done.wait()
        finally:
            if handle_signals:
                for sig in (signal.SIGINT, signal.SIGTERM):
                    loop.remove_signal_handler(sig)
            self._stop_timers(limit)
            self.transport.close()
            if self.vehicle_ep is not None:
                self.vehicle_ep.close()
            if self.trace_writer is not None:
                self.session.record.flush()  # the rows of a block not yet full
                self.trace_writer.close()
            if self.tlog is not None:
                self.tlog.close()
            if self._bar is not None:
                self._tick_bar()
                self._bar.close()
        return self.summary()

    def summary(self) -> dict[str, Any]:
        s = self.session
        doc = s.summary()
        doc["clock"] = "vehicle"
        doc["link"] = {
            "rx": self.rx,
            "tx": self.tx,
            "lost_s": s.record.lost_s,
            "losses": s.record.losses,
            "rejected": dict(self.codec.rejects),
            "loss_detect_s": s.record.loss_detect_s,
            "vehicle_address": None if self.vehicle in (None, ("", 0)) else list(self.vehicle),
            "own_socket": self.vehicle_ep is not None,
            "impostor_frames": self.impostor_frames,
            "others": self.gate.stats(),
            # datagrams the in-flight path took (offboard/fast_period.py)
            "in_flight_path": self.fast.taken if self.fast is not None else 0,
        }
        if isinstance(self.transport, StreamTransport):  # TCP or serial: its own drops
            doc["link"]["stream"] = self.transport.stats()
        if isinstance(self.endpoint, FaultyEndpoint):
            doc["link"]["faults"] = {"profile": self.fault_profile, **self.endpoint.stats()}
        doc["latency_us"] = {
            "p50": self.latencies.percentile_us(50),
            "p99": self.latencies.percentile_us(99),
            "max": self.latencies.max_s * 1e6,
            "samples": len(self.latencies),
        }
        wall = self._fly_t1 - self._fly_t0 if self._fly_t0 is not None else 0.0
        doc["flight_wall_s"] = wall
        doc["speed_vs_real_time"] = self._fly_vt / wall if wall > 0 else 0.0
        doc["failsafes"] = [
            e for e in s.events if e["kind"] in ("left_offboard", "link_lost", "vehicle")
        ]
        doc["tlogs"] = [self.tlog_path] if self.tlog_path else []
        doc["tlog_error"] = self.tlog.error if self.tlog is not None else None
        doc["trace_error"] = s.record.sink_error
        return doc

    def write_trace(self, path: str | Path) -> None:
        write_trace_csv(path, self.session.record.trace_array())


def write_summary(doc: dict[str, Any], path: str | Path) -> None:
    Path(path).write_text(json.dumps(doc, indent=2) + "\n")
