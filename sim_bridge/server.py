"""The vehicle on the wire: an asyncio UDP endpoint around the :class:`Autopilot`, with
a real-time clock or a lockstep clock.

- real time: the physics advances in fixed steps to follow the wall clock; tick instants
  are ``t0 + n · tick`` (no accumulated drift), the last fraction of a millisecond before
  each one is spun, not slept, because epoll sleeps in whole milliseconds.
- lockstep: one control period per setpoint received, as fast as the loop allows. With
  nobody sending setpoints the vehicle still advances one period every
  ``vehicle.lockstep_idle_s`` of wall time (so heartbeats keep a plain ground station
  connected); before any client has spoken, the boot heartbeat is repeated each second,
  and while the vehicle waits for setpoints a heartbeat still goes out each wall second
  (so a second client that joins an idle lockstep vehicle sees it).

Input is drained (every queued datagram, up to DRAIN_MAX per wake-up) and gated: the
offboard partner gets a socket of its own (connected, sharing the port: the kernel keeps
its stream apart from everyone else's), anyone else a per-source budget past which their
datagrams are dropped unread, and under a flood the shared socket is paused. Who receives
what is sim_bridge/link_peers.py's (the partner, subscribers, replies within a budget).
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import gc
import math
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quadmrac_offboard.common.codec import LIGHT_SETPOINTS, MavCodec, Signing
from quadmrac_offboard.common.config import ExperimentConfig, bundled_config_path, load_config
from quadmrac_offboard.common.fault_profile import FaultProfile
from quadmrac_offboard.common.source_gate import SourceGate
from quadmrac_offboard.common.tlog import AnchoredClock, TlogWriter
from quadmrac_offboard.common.udp import Addr, UdpEndpoint
from sim_bridge.autopilot import LINK_GCS, LINK_ONBOARD, Autopilot
from sim_bridge.link_peers import LinkPeers
from sim_bridge.plant_backend import PaperPlant, PlantBackend, steps_of
from sim_bridge.steady_period import MASKS, P_ATT, P_IMU, SteadyPeriod
from sim_bridge.truth_log import TruthLog
from sim_bridge.vehicle_faults import VehicleFaults

# SET_ATTITUDE_TARGET, SET_ACTUATOR_CONTROL_TARGET, SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT
SETPOINT_IDS = (82, 139, 84, 86)
GCS_BIND = ("0.0.0.0", 18570)  # PX4 SITL's GCS link binds 18570 and sends to 14550
DRAIN_MAX = 256  # datagrams read per wake-up beyond the first (bounded work per wake-up)
MAX_PEERS_LISTED = 64  # addresses named in the report (a port scan is counted by the gates)
FLOOD_PAUSE_S = 0.05  # the shared socket unread this long when its total budget is spent
LOCKSTEP_BUSY_POLL_S = 0.002  # lockstep: poll this long for the next setpoint (udp.py)
# sim --truth: the true state at each ATTITUDE instant of a flight (SI units, z up)
TRUTH_COLUMNS = ("time_boot_ms", "phi", "phi_d", "theta", "theta_d", "psi", "psi_d", "z", "z_d")
DATAGRAM_MAX = 1400  # bytes of frames per datagram: under the Ethernet MTU, as PX4 keeps it


@dataclass
class ServerStats:
    rx_datagrams: int = 0
    rx_frames: int = 0
    tx_frames: int = 0
    advances: int = 0
    idle_advances: int = 0
    tx_datagrams: int = 0
    late_ticks: int = 0
    clock_slips: int = 0
    peers: set[Addr] = field(default_factory=set)


def batch_frames(raws: list[bytes]) -> list[tuple[bytes, list[bytes]]]:
    """Frames in order, several to a datagram of at most DATAGRAM_MAX bytes:
    (datagram, its frames) each."""
    out: list[tuple[bytes, list[bytes]]] = []
    batch = bytearray()
    frames: list[bytes] = []
    for raw in raws:
        if batch and len(batch) + len(raw) > DATAGRAM_MAX:
            out.append((bytes(batch), frames))
            batch = bytearray()
            frames = []
        batch += raw
        frames.append(raw)
    if batch:
        out.append((bytes(batch), frames))
    return out


def vehicle_codec(
    cfg: ExperimentConfig, signing: Signing | None = None, require_signed: bool = False
) -> MavCodec:
    """One link's codec of the vehicle: the setpoints decode light, to their fields only
    (common/codec.py), as the controller's telemetry does."""
    return MavCodec(
        cfg.vehicle.sysid,
        cfg.vehicle.compid,
        signing=signing,
        require_signed=require_signed,
        light=LIGHT_SETPOINTS,
    )


DEFAULT_CONFIG = "px4.toml"  # `quadmrac sim`'s vehicle: PX4's defaults, no sensor noise


def default_config() -> ExperimentConfig:
    """The simulator's own default configuration (configs/px4.toml); the paper's setup
    (paper.toml) is for the reproduction and the demo."""
    return load_config(bundled_config_path(DEFAULT_CONFIG))


def make_plant(cfg: ExperimentConfig, backend: str) -> PlantBackend:
    if backend == "paper":
        return PaperPlant(cfg)
    if backend == "jsbsim":
        from sim_bridge.jsbsim_plant import JsbsimPlant

        return JsbsimPlant(cfg)
    raise ValueError(f"--backend: unknown plant backend {backend!r} (paper, jsbsim)")


def warm_up(plant: PlantBackend) -> None:
    """Compile every set-point path before the clock starts (numba compiles on first call),
    then put the plant back where it was."""
    import numpy as np

    from sim_bridge.inner_loops import SP_NAMES
    from sim_bridge.plant_backend import PREFLIGHT_STREAM

    for kind in range(len(SP_NAMES)):
        plant.step(kind, np.zeros(4), 1)
    plant.reset(PREFLIGHT_STREAM)


class SimServer:
    """``quadmrac sim``: serve the vehicle until the simulated duration has passed."""

    def __init__(
        self,
        cfg: ExperimentConfig | None = None,
        *,
        bind: Addr = ("0.0.0.0", 14580),
        remote: Addr | None = ("127.0.0.1", 14540),
        clock: str = "realtime",
        backend: str = "paper",
        tlog: str | Path | None = None,
        truth: str | Path | None = None,
        duration_s: float | None = None,
        tick_s: float = 0.001,
        signing: Signing | None = None,
        require_signed: bool = False,
        faults: FaultProfile | None = None,
        gcs: Addr | None = None,
        gcs_bind: Addr = GCS_BIND,
        steady: bool = True,
    ) -> None:
        """``gcs``: where the ground-station link sends first (PX4 SITL: 127.0.0.1:14550,
        where QGroundControl listens), None for no GCS link; it binds ``gcs_bind`` (PX4:
        18570; a free port if that is taken, so two simulators can run side by side)."""
        if clock not in ("realtime", "lockstep"):
            raise ValueError(f"--clock: expected realtime or lockstep, got {clock!r}")
        cfg = cfg if cfg is not None else default_config()
        self.cfg = cfg
        self.plant = make_plant(cfg, backend)
        warm_up(self.plant)
        self.vehicle_faults = (
            VehicleFaults(faults.sensor, faults.plant, faults.seed) if faults is not None else None
        )
        self.fault_profile = faults.name if faults is not None else None
        self.ap = Autopilot(cfg, self.plant, self.vehicle_faults, gcs_link=gcs is not None)
        self.codec = vehicle_codec(cfg, signing, require_signed)
        # The GCS link is a second mavlink instance: its own sequence numbers and peers.
        self.gcs_codec = vehicle_codec(cfg, signing, require_signed)
        self.bind = bind
        self.remote = remote
        self.gcs = gcs
        self.gcs_bind = gcs_bind
        self.gcs_endpoint = UdpEndpoint() if gcs is not None else None
        self.onboard_peers = LinkPeers(remote)
        self.gcs_peers = LinkPeers(gcs)
        self.gate = SourceGate()
        self.gcs_gate = SourceGate()
        self.partner_ep: UdpEndpoint | None = None
        self.partner_socket_error: str | None = None
        # Replies to sources that get no telemetry: (link, address, messages).
        self._direct: list[tuple[int, Addr, list[Any]]] = []
        self.clock = clock
        # lockstep: stamped on the simulated clock (wall time at start + time since boot),
        # so tlog tools show the flight's duration; the wall time goes in the report
        sim_clock = AnchoredClock(lambda: self.ap.now, "simulated time since boot")
        self.tlog = TlogWriter(tlog, sim_clock if clock == "lockstep" else None) if tlog else None
        self.truth_path = Path(truth) if truth else None
        if self.truth_path is not None:
            self.ap.truth_log = TruthLog()
        self.duration_steps = None if duration_s is None else steps_of(duration_s, self.plant.dt)
        self.period_steps = steps_of(cfg.run.control_period_s, self.plant.dt)
        self.tick_steps = steps_of(tick_s, self.plant.dt)
        self.endpoint = UdpEndpoint()
        # The in-flight path (sim_bridge/steady_period.py): a steady lockstep flight on
        # actuator setpoints through two compiled calls per period; off (``steady=False``)
        # the general path takes every datagram, as it does on a signed link (whose
        # frames need their signatures checked) and with another plant than the paper's.
        clock_state = sim_clock.st if self.tlog is not None and clock == "lockstep" else None
        self.steady = (
            SteadyPeriod(cfg.vehicle.sysid, cfg.vehicle.compid, self.plant, clock_state)
            if steady
            and clock == "lockstep"
            and signing is None
            and isinstance(self.plant, PaperPlant)
            else None
        )
        self.stats = ServerStats()
        self._running = False  # run() is serving (a partner socket can be opened)
        self.heard_client = False
        self._last_advance = time.monotonic()
        self._last_setpoint_wall = -math.inf  # wall time a client's setpoint last stepped it
        self._done = asyncio.Event()
        self._wake = asyncio.Event()
        self._held: list[Any] = []

    # ------------------------------------------------------------------ wire
    def _on_datagram(self, data: bytes, addr: Addr) -> None:
        """The offboard link's shared socket: the partner until its own socket is open,
        and everyone else, within their budgets."""
        if addr == self.onboard_peers.partner or self._admit(self.gate, self.endpoint, addr):
            self._receive(data, addr, LINK_ONBOARD)

    def _on_partner_datagram(self, data: bytes, addr: Addr) -> None:
        self._receive(data, addr, LINK_ONBOARD)

    def _on_gcs_datagram(self, data: bytes, addr: Addr) -> None:
        assert self.gcs_endpoint is not None
        if addr == self.gcs_peers.partner or self._admit(self.gcs_gate, self.gcs_endpoint, addr):
            self._receive(data, addr, LINK_GCS)

    @staticmethod
    def _admit(gate: SourceGate, ep: UdpEndpoint, addr: Addr) -> bool:
        verdict = gate.admit(addr, time.monotonic())
        if verdict == "pause":
            ep.pause(FLOOD_PAUSE_S)
        return verdict == "ok"

    async def _open_partner_socket(self, addr: Addr) -> None:
        ep = UdpEndpoint()
        try:
            await ep.open(
                self.endpoint.local, self._on_partner_datagram, share_port=True, connect=addr
            )
        except OSError as exc:  # the shared socket still serves it
            self.partner_socket_error = str(exc)
            return
        ep.set_drain(DRAIN_MAX)
        if self.clock == "lockstep":
            ep.set_busy_poll(LOCKSTEP_BUSY_POLL_S)
        if self.onboard_peers.partner != addr:  # replaced meanwhile
            ep.close()
            return
        if self.partner_ep is not None:
            self.partner_ep.close()
        self.partner_ep = ep

    def _receive(self, data: bytes, addr: Addr, link: int) -> None:
        if self.steady is not None and link == LINK_ONBOARD and self._receive_steady(data, addr):
            return
        now = time.monotonic()
        self.stats.rx_datagrams += 1
        # The tlog is the offboard link's (a tlog is one link's traffic, as a ground station
        # records it); the ground-station link repeats the same telemetry at other rates.
        if self.tlog is not None and link == LINK_ONBOARD:
            self.tlog.write_datagram(data)
        codec = self.codec if link == LINK_ONBOARD else self.gcs_codec
        frames = codec.feed(data)
        if not frames:
            return  # junk: it does not count as a client
        if len(self.stats.peers) < MAX_PEERS_LISTED:
            self.stats.peers.add(addr)
        peers = self.onboard_peers if link == LINK_ONBOARD else self.gcs_peers
        if peers.heard(addr, frames, now) and link == LINK_ONBOARD and self._running:
            if self.partner_ep is not None:
                self.partner_ep.close()
                self.partner_ep = None
            asyncio.get_running_loop().create_task(self._open_partner_socket(addr))
        if not self.heard_client:
            self.heard_client = True
            self.ap.outbox[:0] = self._held
            self._held = []
            self.flush()
        stepped = False
        box = self.ap.outbox if link == LINK_ONBOARD else self.ap.gcs_outbox
        direct = not peers.is_target(addr, now)
        for f in frames:
            self.stats.rx_frames += 1
            if f.sysid == self.ap.sysid and f.compid == self.ap.compid:
                self.ap.rejects["frame with our own ids"] += 1
                continue
            before = self.ap.offboard_sp.t_s
            n0 = len(box)
            self.ap.handle(f, link)
            if direct and len(box) > n0:  # what it answers goes to the asker alone
                self._direct.append((link, addr, box[n0:]))
                del box[n0:]
            if (
                self.clock == "lockstep"
                and f.msgid in SETPOINT_IDS
                and self.ap.offboard_sp.t_s != before
                and not self._finished()
            ):
                self._last_setpoint_wall = time.monotonic()
                self._advance(self.period_steps)
                stepped = True
        if not stepped:
            self.flush()

    def _receive_steady(self, data: bytes, addr: Addr) -> bool:
        """The in-flight path (sim_bridge/steady_period.py): the partner's actuator
        setpoint in steady lockstep flight handled, the period advanced and its telemetry
        sent, as _receive, Autopilot.handle, _advance and flush do it in that case, with
        the setpoint decoded and the telemetry packed by compiled calls. False (nothing
        done) for anything else, which the general path then takes."""
        ap = self.ap
        assert self.steady is not None
        if (
            addr != self.onboard_peers.partner
            or not self.heard_client
            or self._direct
            or ap.outbox
            or ap.gcs_outbox
            or self._finished()
            or not ap.steady_flight()
        ):
            return False
        values = self.steady.accept(data, ap.v)
        if values is None:
            return False
        now = time.monotonic()
        # the setpoint's tlog record is stamped now (the clock's order) and written with
        # the answer's records, after the answer has gone
        stamp = self.tlog.clock() if self.tlog is not None else 0
        self.onboard_peers.heard_partner(now)
        # (the general path asks whether the sender gets telemetry: that also expires
        # silent subscribers and counts those over the limit, per datagram)
        self.onboard_peers.is_target(addr, now)
        self._last_setpoint_wall = now
        due = ap.fly_steady(values, self.period_steps)
        self._last_advance = time.monotonic()
        datagram = None
        mask = MASKS.get(tuple(due[LINK_ONBOARD]), 0) if not ap.outbox else 0
        if mask:
            imu = None
            if mask & P_IMU:  # what telemetry.highres_imu is given
                imu = (ap.t_us(), ap.plant.thrust_n(), ap.params.value("SIM_MASS"), ap.v.home_alt_m)
            datagram = self.steady.pack(mask, ap.now, ap.t_ms(), self.codec.seq, imu)
        if datagram is None:
            ap.queue_streams(LINK_ONBOARD, due[LINK_ONBOARD])
        else:  # the instant's estimate as make_message would have left it
            ap.reports.adopt(self.steady.meas, self.steady.plant.hx)
        for link in range(1, len(due)):
            if due[link]:
                ap.queue_streams(link, due[link])
        batches: list[tuple[int, Addr | None, bytes, list[bytes]]] = []
        n = 0
        if datagram is not None:
            n = self.steady.n_frames
            self.codec.count_sent_many(n, len(datagram))
            batches.append((LINK_ONBOARD, None, datagram, []))
        elif self.tlog is not None:  # before the queued frames' records (_send_batches)
            self.tlog.write(data, stamp)
        if ap.outbox or ap.gcs_outbox:  # with the packed one: one send, as flush()'s
            batches += self._pack_batches()
        try:
            self._send_batches(batches)
        finally:  # what the answer did not need is done whatever the send did
            self._after_steady(data, addr, stamp, datagram, n, mask)
        return True

    def _after_steady(
        self, data: bytes, addr: Addr, stamp: int, datagram: bytes | None, n: int, mask: int
    ) -> None:
        """What _receive_steady's answer did not need, once it has gone (in lockstep the
        controller computes meanwhile): counts, the tlog's records, the truth row."""
        ap = self.ap
        assert self.steady is not None
        self.steady.taken += 1
        self.stats.rx_datagrams += 1
        self.stats.rx_frames += 1
        self.stats.advances += 1
        self.codec.count_decoded(1, 0)
        if len(self.stats.peers) < MAX_PEERS_LISTED:
            self.stats.peers.add(addr)
        if datagram is not None:
            # the tlog's order holds: with a packed datagram nothing else went out on this
            # link (the outbox was empty), and every record was stamped in turn
            self.stats.tx_frames += n
            if self.tlog is not None:
                self.tlog.write(data, stamp)  # one frame: its record, as write_datagram's
                self.tlog.append_records(self.steady.records, n, self.steady.last_stamp)
            if mask & P_ATT:  # the truth row goes beside an ATTITUDE (Reports._build)
                ap.reports.note_truth()
        if self._finished():
            self._done.set()

    def flush(self) -> None:
        """Pack everything the autopilot queued and send it to every partner, several frames
        to a datagram as PX4 does (it fills a network buffer per loop): one system call and
        one wake-up of the client per instant instead of one per message."""
        self._send_batches(self._pack_batches())

    def _pack_batches(self) -> list[tuple[int, Addr | None, bytes, list[bytes]]]:
        """The autopilot's queues packed: (link, destination, datagram, its frames) up to
        DATAGRAM_MAX bytes each; destination None is the link's telemetry targets, an
        address a reply to a source that gets no telemetry. With the MAVLink signal failed
        (INJECT_FAILURE) nothing leaves."""
        out: list[tuple[int, Addr | None, bytes, list[bytes]]] = []
        silent = self.ap.injected.mavlink_off
        direct, self._direct = self._direct, []
        if self.ap.outbox:
            msgs, self.ap.outbox = self.ap.outbox, []
            if not silent:
                raws = [self.codec.pack(m) for m in msgs]
                self.stats.tx_frames += len(raws)
                out += [(LINK_ONBOARD, None, d, fr) for d, fr in batch_frames(raws)]
        if self.ap.gcs_outbox:
            msgs, self.ap.gcs_outbox = self.ap.gcs_outbox, []
            if not silent and self.gcs_endpoint is not None:
                raws = [self.gcs_codec.pack(m) for m in msgs]
                self.stats.tx_frames += len(raws)
                out += [(LINK_GCS, None, d, fr) for d, fr in batch_frames(raws)]
        for link, addr, msgs in direct:
            if silent or (link == LINK_GCS and self.gcs_endpoint is None):
                continue
            codec = self.codec if link == LINK_ONBOARD else self.gcs_codec
            raws = [codec.pack(m) for m in msgs]
            self.stats.tx_frames += len(raws)
            out += [(link, addr, d, fr) for d, fr in batch_frames(raws)]
        return out

    def _send_batches(self, batches: list[tuple[int, Addr | None, bytes, list[bytes]]]) -> None:
        if not batches:
            return
        now = time.monotonic()
        targets = self.onboard_peers.targets(now)
        gcs_targets = self.gcs_peers.targets(now) if self.gcs_endpoint is not None else []
        for link, dest, data, frames in batches:
            peers = self.onboard_peers if link == LINK_ONBOARD else self.gcs_peers
            if dest is not None and not peers.reply_allowed(dest, len(data), now):
                continue
            self.stats.tx_datagrams += 1
            if link == LINK_ONBOARD:
                for a in [dest] if dest is not None else targets:
                    self._send_onboard(data, a)
            else:
                assert self.gcs_endpoint is not None
                for a in [dest] if dest is not None else gcs_targets:
                    self.gcs_endpoint.send(data, a)
            if self.tlog is not None and link == LINK_ONBOARD:
                for raw in frames:
                    self.tlog.write(raw)

    def _send_onboard(self, data: bytes, addr: Addr) -> None:
        if self.partner_ep is not None and addr == self.onboard_peers.partner:
            self.partner_ep.send(data, None)  # its own socket: the same local port
        else:
            self.endpoint.send(data, addr)

    def _step(self, n: int) -> None:
        """Physics forward n steps (telemetry queued, not sent)."""
        self.ap.advance(n)
        self.stats.advances += 1
        self._last_advance = time.monotonic()

    def _advance(self, n: int) -> None:
        self._step(n)
        self.flush()
        if self._finished():
            self._done.set()

    def _finished(self) -> bool:
        return self.duration_steps is not None and self.ap.steps >= self.duration_steps

    # ------------------------------------------------------------------ clocks
    async def _realtime(self) -> None:
        dt = self.plant.dt
        tick = self.tick_steps * dt
        t0 = time.perf_counter()
        n = 0
        while not self._done.is_set():
            n += 1
            target = t0 + n * tick
            # Instant n is computed before it is due (the physics up to it uses the
            # setpoints already received, as it would after the deadline) and its telemetry
            # packed, so at the deadline there is only a send: the work of an instant does
            # not show up as jitter in its emission time.
            goal = n * self.tick_steps
            if goal > self.ap.steps:
                self._step(goal - self.ap.steps)
            batches = self._pack_batches()
            delay = target - time.perf_counter()
            if delay > 0.0015:
                await asyncio.sleep(delay - 0.0012)
                delay = target - time.perf_counter()
            # epoll sleeps in whole milliseconds, so the last stretch is a nanosleep and the
            # last 100 µs a spin. Sleeping instead of spinning the whole millisecond leaves
            # the CPU to the client on 2 cores, and the scheduler favours a task that wakes
            # from sleep: less jitter.
            if delay > 0.0002:
                time.sleep(delay - 0.0001)  # noqa: ASYNC251 - deliberate, see above
            while time.perf_counter() < target:
                pass
            self._send_batches(batches)
            behind = time.perf_counter() - target
            if behind > tick:
                self.stats.late_ticks += 1
            if behind > 0.25:  # stalled (swapped out, stopped in a debugger): slip, no burst
                self.stats.clock_slips += 1
                t0 += behind
            if self._finished():
                self._done.set()
            await asyncio.sleep(0)  # let received datagrams in

    async def _lockstep_idle(self) -> None:
        idle = self.cfg.vehicle.lockstep_idle_s
        last_hb = time.monotonic()
        sim_at_hb = self.ap.now
        while not self._done.is_set():
            await asyncio.sleep(min(0.05, idle / 4))
            now = time.monotonic()
            if not self.heard_client:
                if now - last_hb >= 1.0:
                    self._boot_heartbeat()
                    self.flush()
                    last_hb = now
                continue
            if now - self._last_advance >= idle:
                self.stats.idle_advances += 1
                self._advance(self.period_steps)
            # Waiting for setpoints, simulated time all but stops: when no setpoint has
            # stepped the vehicle for a wall second and less than a second of simulated
            # time passed, a heartbeat anyway, so a client that joins now (or a ground
            # station) sees a vehicle. Not while a client flies it: a flight slower than
            # real time on a busy machine is not an idle vehicle, and a heartbeat put in
            # by the wall clock would make the lockstep stream depend on the machine.
            if now - last_hb >= 1.0:
                idle_client = now - self._last_setpoint_wall >= 1.0
                if idle_client and self.ap.now - sim_at_hb < 1.0:
                    self._boot_heartbeat()
                    self.flush()
                last_hb, sim_at_hb = now, self.ap.now

    async def open(self) -> None:
        """Bind the socket (an OSError if the address is taken); run() does it if needed."""
        if self.endpoint.transport is None:
            await self.endpoint.open(self.bind, self._on_datagram, share_port=True)
            self.endpoint.set_drain(DRAIN_MAX)
        if self.gcs_endpoint is not None and self.gcs_endpoint.transport is None:
            try:
                await self.gcs_endpoint.open(self.gcs_bind, self._on_gcs_datagram)
            except OSError:  # another simulator holds 18570: any free port, as PX4 + N
                await self.gcs_endpoint.open((self.gcs_bind[0], 0), self._on_gcs_datagram)
            self.gcs_endpoint.set_drain(DRAIN_MAX)

    async def run(self) -> dict[str, Any]:
        # Everything built so far (modules, compiled kernels, the plant) lives for the whole
        # run: keep it out of the collector's full passes, which would pause the clock.
        gc.freeze()
        await self.open()
        if self.clock == "lockstep":
            self.endpoint.set_busy_poll(LOCKSTEP_BUSY_POLL_S)
        if self.clock == "lockstep":
            # Only the heartbeat until someone answers: the t = 0 telemetry waits for the
            # first client, so what a client receives does not depend on when it started.
            self._held, self.ap.outbox = self.ap.outbox, []
            self.ap.gcs_outbox = []
            self._boot_heartbeat()
        self.flush()  # the boot heartbeat (and, in real time, the first telemetry)
        self._last_advance = time.monotonic()
        self._running = True
        task = asyncio.create_task(
            self._realtime() if self.clock == "realtime" else self._lockstep_idle()
        )
        done = asyncio.create_task(self._done.wait())
        try:
            # The clock task ending on its own is an error, not a silent vehicle.
            await asyncio.wait({task, done}, return_when=asyncio.FIRST_COMPLETED)
            if task.done() and not task.cancelled() and task.exception() is not None:
                raise RuntimeError(f"the vehicle's clock stopped: {task.exception()!r}")
        finally:
            self._running = False
            done.cancel()
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
            self.flush()
            self.endpoint.close()
            if self.partner_ep is not None:
                self.partner_ep.close()
            if self.gcs_endpoint is not None:
                self.gcs_endpoint.close()
            if self.tlog is not None:
                self.tlog.close()
            self._write_truth()
        return self.report()

    def _write_truth(self) -> None:
        """The plant's true state at each ATTITUDE of the flights (``sim --truth``)."""
        if self.truth_path is None or self.ap.truth_log is None:
            return
        with self.truth_path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(TRUTH_COLUMNS)
            for row in self.ap.truth_log:
                w.writerow([f"{v:.9g}" for v in row])

    def _boot_heartbeat(self) -> None:
        hb = self.ap.make_message(0)
        self.ap.outbox.append(hb)
        if self.gcs_endpoint is not None:
            self.ap.gcs_outbox.append(hb)

    @property
    def gcs_local(self) -> Addr | None:
        """The GCS link's bound address (after run() opened it)."""
        return self.gcs_endpoint.local if self.gcs_endpoint is not None else None

    def stop(self) -> None:
        self._done.set()

    def report(self) -> dict[str, Any]:
        ap = self.ap
        now = time.monotonic()
        rejects: Counter[str] = Counter(self.codec.rejects)
        rejects.update(ap.rejects)
        return {
            "sim_time_s": ap.now,
            "clock": self.clock,
            "backend": self.plant.name,
            "rx_datagrams": self.stats.rx_datagrams,
            "rx_frames": self.stats.rx_frames,
            "tx_frames": self.stats.tx_frames,
            "tx_datagrams": self.stats.tx_datagrams,
            "advances": self.stats.advances,
            "idle_advances": self.stats.idle_advances,
            "late_ticks": self.stats.late_ticks,
            "clock_slips": self.stats.clock_slips,
            "peers": sorted(f"{h}:{p}" for h, p in self.stats.peers),
            "rejected": dict(rejects),
            "handled": dict(ap.handled),
            "events": [{"t_s": round(e.t_s, 4), "kind": e.kind, "text": e.text} for e in ap.events],
            "flights": ap.flights,
            "failsafes": ap.failsafes,
            "fault_profile": self.fault_profile,
            "vehicle_faults": None if self.vehicle_faults is None else self.vehicle_faults.report(),
            "armed": ap.armed,
            "mode": ap.mode_name,
            "tlog": self.tlog.describe() if self.tlog is not None else None,
            "gcs": None if self.gcs_local is None else f"{self.gcs_local[0]}:{self.gcs_local[1]}",
            "links": {
                "onboard": {
                    **self.onboard_peers.describe(now),
                    "own_socket": self.partner_ep is not None,
                    "own_socket_error": self.partner_socket_error,
                    "others": self.gate.stats(),
                    "drained": self._drained(self.endpoint) + self._drained(self.partner_ep),
                },
                "gcs": {
                    **self.gcs_peers.describe(now),
                    "others": self.gcs_gate.stats(),
                    "drained": self._drained(self.gcs_endpoint),
                },
            },
            "clamped": dict(self.codec.clamped + self.gcs_codec.clamped),
            # datagrams the in-flight path took (None: the path is off)
            "in_flight_path": None if self.steady is None else self.steady.taken,
        }

    @staticmethod
    def _drained(ep: UdpEndpoint | None) -> int:
        return ep.protocol.drained if ep is not None and ep.protocol is not None else 0
