"""An outgoing TCP link (``tcp:``) keeps calling its peer: one not up yet, one that goes
away and comes back on the same port, a listener busy with someone else. Real sockets on
127.0.0.1; the log is read for one line per change of state, none per attempt."""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import select
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from quadmrac_offboard.common.codec import MavCodec
from quadmrac_offboard.common.links import parse_link
from quadmrac_offboard.common.transports import TcpTransport
from tests.sim_process import SimProcess
from tests.test_links import _fly
from tests.test_sim_streams import _banner, _free_tcp_port, _service

LOGGER = "quadmrac_offboard.common.transports"
CUT = 80_000  # bytes to fly: in lockstep, about 2 s into its 3 s flight
FRAME = MavCodec(1, 1).pack(MavCodec(1, 1).mav.heartbeat_encode(2, 12, 0, 0, 3, 3))


async def _until(what: Callable[[], bool], timeout_s: float = 5.0) -> None:
    end = time.monotonic() + timeout_s
    while not what():
        assert time.monotonic() < end, "timed out"
        await asyncio.sleep(0.01)


class _Listener:
    """A TCP listener that greets each client with a frame and keeps what it receives."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.server: asyncio.Server | None = None
        self.got: list[bytearray] = []  # per connection
        self.writers: list[asyncio.StreamWriter] = []

    async def start(self) -> None:
        self.server = await asyncio.start_server(self._client, "127.0.0.1", self.port)

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        buf = bytearray()
        self.got.append(buf)
        self.writers.append(writer)
        writer.write(FRAME)
        while data := await reader.read(4096):
            buf.extend(data)

    async def stop(self) -> None:
        """The peer goes away: the listening socket and its connections."""
        assert self.server is not None
        self.server.close()
        for w in self.writers:
            w.close()
        self.writers.clear()
        await self.server.wait_closed()
        await asyncio.sleep(0.05)  # the handlers see their ends before the loop does


def _lines(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == LOGGER]


def test_a_tcp_client_waits_for_its_peer_and_reconnects_when_it_comes_back(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.INFO, LOGGER)
    port = _free_tcp_port()
    spec = parse_link(f"tcp:127.0.0.1:{port}")

    async def main() -> tuple[dict[str, object], list[int], float]:
        received: list[bytes] = []
        link = TcpTransport(spec)
        await link.open(lambda d, _a: received.append(d))  # nobody listens yet: no error
        assert not link.connected
        link.send(FRAME)  # dropped and counted, not queued
        await asyncio.sleep(1.2)  # refused at 0, 0.25, 0.75 s: one line says so
        peer = _Listener(port)
        await peer.start()
        await _until(lambda: link.connects == 1 and len(received) == 1)
        link.send(FRAME)
        await _until(lambda: len(peer.got) == 1 and bytes(peer.got[0]) == FRAME)

        await peer.stop()  # mid-run: the peer restarts on the same port
        await _until(lambda: link.disconnects == 1)
        for _ in range(3):
            link.send(FRAME)
        await asyncio.sleep(0.1)
        lost_at = time.monotonic()
        peer = _Listener(port)
        await peer.start()
        await _until(lambda: link.connects == 2 and len(received) == 2)
        back_after = time.monotonic() - lost_at
        link.send(FRAME)
        await _until(lambda: len(peer.got) == 1 and bytes(peer.got[0]) == FRAME)
        stats = link.stats()
        link.close()
        await peer.stop()
        return stats, [len(r) for r in received], back_after

    stats, received, back_after = asyncio.run(main())
    assert received == [len(FRAME), len(FRAME)]  # frames flowed on both connections
    assert stats["connects"] == 2 and stats["reconnects"] == 1 and stats["disconnects"] == 1
    assert stats["offline_writes"] == 4 and stats["offline_bytes"] == 4 * len(FRAME)
    assert stats["dropped_writes"] == 0
    assert back_after < 1.0  # called again within the first backoff steps, not seconds later
    lines = _lines(caplog)
    assert len(lines) == 4, lines  # one per change of state, none per failed attempt
    assert "cannot connect" in lines[0] and "retrying" in lines[0]
    assert "connected after" in lines[1] and "1 writes dropped" in lines[1]
    assert "connection lost" in lines[2] and "reconnecting" in lines[2]
    assert "reconnected after" in lines[3] and "3 writes dropped" in lines[3]


def test_a_busy_listener_is_a_refused_attempt_until_it_takes_the_client(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """Our own listener serves one client and closes a second at once: the second keeps
    calling, quietly (no line per accept-and-close), and gets in when the first leaves."""
    caplog.set_level(logging.INFO, LOGGER)
    spec = parse_link(f"tcpin:127.0.0.1:{_free_tcp_port()}")

    async def main() -> tuple[int, int, dict[str, object]]:
        listener = TcpTransport(spec)
        heard: list[bytes] = []
        await listener.open(lambda d, _a: heard.append(d))
        first = TcpTransport(parse_link(f"tcp:127.0.0.1:{listener.local[1]}"))
        await first.open(lambda d, _a: None)
        await _until(lambda: listener.connected)
        second = TcpTransport(parse_link(f"tcp:127.0.0.1:{listener.local[1]}"))
        got: list[bytes] = []
        await second.open(lambda d, _a: got.append(d))
        await asyncio.sleep(1.0)  # turned away at 0, 0.25 and 0.75 s
        refused = second.connects
        first.close()
        await _until(lambda: listener.connects == 2, 4.0)  # the next call gets in
        listener.send(FRAME)
        await _until(lambda: got == [FRAME] and second.connects == 1)
        second.send(FRAME)
        await _until(lambda: heard == [FRAME])
        clients = listener.connects
        stats = second.stats()
        second.close()
        listener.close()
        return refused, clients, stats

    refused, clients, stats = asyncio.run(main())
    assert refused == 0 and clients == 2
    assert stats["connects"] == 1 and stats["reconnects"] == 0
    # both clients' lines (the same string): the first's "connected", the second's
    # refusal said once, however many times it was turned away, and its connection
    said = [m for m in _lines(caplog) if m.startswith(f"tcp:127.0.0.1:{spec.port}: ")]
    assert len(said) == 3, said
    assert sum(m.endswith(": connected") for m in said) == 1, said
    assert sum("closed the connection at once; retrying" in m for m in said) == 1, said
    assert sum("connected after" in m for m in said) == 1, said


def test_the_proxy_calls_a_vehicle_that_is_not_up_yet(tmp_path: Path) -> None:
    """`faults --listen tcp:` started before the vehicle: it says so once, keeps calling,
    and relays the vehicle's stream once the vehicle listens."""
    port = _free_tcp_port()
    ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the controller's port
    ctl.bind(("127.0.0.1", 0))
    ctl.settimeout(10)
    proxy: tuple[str, ...] = ("faults", "--profile", "clean", "--listen", f"tcp:127.0.0.1:{port}")
    proxy += ("--controller", f"127.0.0.1:{ctl.getsockname()[1]}")
    sim = ("sim", "--bind", f"tcpin:127.0.0.1:{port}", "--gcs", "none", "--config", "demo")
    try:
        with _service(tmp_path, "proxy", *proxy) as rep:
            assert "(not up yet: retrying)" in _banner(tmp_path, "proxy")
            time.sleep(1.0)  # refused at 0, 0.25 and 0.75 s
            with _service(tmp_path, "sim", *sim):
                rx = MavCodec(255, 190)
                got: list[int] = []
                while 0 not in got:  # the vehicle's HEARTBEAT, through the proxy
                    got += [f.msgid for f in rx.feed(ctl.recv(65535)) if f.sysid == 1]
    finally:
        ctl.close()
    t = json.loads(rep.read_text())["streams"]["--listen"]["transport"]
    assert t["connects"] == 1 and t["reconnects"] == 0
    said = [x for x in (tmp_path / "proxy.err").read_text().splitlines() if "tcp:127" in x]
    assert sum("cannot connect (Connection refused)" in x for x in said) == 1, said
    assert sum(": connected after" in x for x in said) == 1, said


def _serve_twice(port: int, udp: socket.socket, vehicle: tuple[str, int], cut: int) -> list[int]:
    """A TCP peer between fly (its client) and the vehicle's UDP port that goes away once
    it has passed ``cut`` bytes to fly (its listener and the connection closed), is down
    for 0.1 s, and comes back on the same port. The bytes passed to fly per connection."""
    passed: list[int] = []
    for n in range(2):
        with socket.create_server(("127.0.0.1", port)) as srv:  # SO_REUSEADDR: same port
            srv.settimeout(20)
            conn, _ = srv.accept()
            to_fly = 0
            with conn:
                while n == 1 or to_fly < cut:
                    r, _, _ = select.select([conn, udp], [], [], 5)
                    if not r:
                        break
                    if udp in r:
                        data = udp.recv(65535)
                        conn.sendall(data)
                        to_fly += len(data)
                    if conn in r:
                        data = conn.recv(65535)
                        if not data:
                            break
                        udp.sendto(data, vehicle)
        passed.append(to_fly)
        time.sleep(0.1)
        udp.setblocking(False)  # a peer that restarts has none of the old datagrams
        with contextlib.suppress(BlockingIOError):
            while udp.recv(65535):
                pass
        udp.setblocking(True)
    return passed


def test_fly_on_tcp_reconnects_when_its_peer_restarts(tmp_path: Path) -> None:
    """fly --connect tcp: to a peer that goes away mid-flight and comes back on the same
    port: fly calls again, frames flow again, the flight completes, and the summary counts
    the reconnect. The vehicle is in lockstep, so its clock waits out the gap."""
    sim = SimProcess(tmp_path, "--config", "demo", "--clock", "lockstep")
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", sim.client_port))  # where the vehicle sends
    port = _free_tcp_port()
    passed: list[int] = []

    def serve() -> None:
        passed.extend(_serve_twice(port, udp, ("127.0.0.1", sim.port), CUT))

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        s = _fly(tmp_path, f"tcp:127.0.0.1:{port}")
    finally:
        th.join(timeout=10)
        sim.stop()
        udp.close()
    assert s["phase"] == "DONE" and s["samples"] > 600
    link = s["link"]
    assert isinstance(link, dict)
    stream = link["stream"]
    assert stream["connects"] == 2 and stream["reconnects"] == 1 and stream["disconnects"] == 1
    assert stream["offline_writes"] > 0 and stream["dropped_writes"] == 0  # the gap's setpoints
    assert len(passed) == 2 and passed[0] >= CUT and passed[1] > 20_000  # frames flowed again
    events = s["events"]
    assert isinstance(events, list)
    assert [e["kind"] for e in events].count("link_recovered") == 1
