"""A thin asyncio UDP endpoint: datagrams in -> callback, bytes out -> peers."""

from __future__ import annotations

import asyncio
import socket
import time
from collections.abc import Callable
from typing import Any

Addr = tuple[str, int]
CHAIN_S = 0.005  # longest stretch of busy polling before the event loop runs again
RCVBUF = 4 * 1024 * 1024  # the default buffer holds a few hundred small datagrams


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nobody holds now (for loopback tools and tests)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Callable[[bytes, Addr], None]) -> None:
        self.on_datagram = on_datagram
        self.errors = 0
        self.sock: socket.socket | None = None
        self.busy_poll_s = 0.0
        self.polled = 0
        self.drain_max = 0
        self.drained = 0
        self.paused = False

    def datagram_received(self, data: bytes, addr: Addr) -> None:
        self.on_datagram(data, (addr[0], addr[1]))
        if self.drain_max and self.sock is not None:
            self._drain()
        if self.busy_poll_s > 0.0 and self.sock is not None:
            self._busy_poll()

    def _drain(self) -> None:
        """Read what else is queued, up to ``drain_max`` datagrams: asyncio reads one per
        wake-up, and a process that sleeps between its ticks (the simulator's clock) would
        take one datagram a millisecond, so a small flood would queue its peer's stream
        behind it. Bounded, so one wake-up's work is too."""
        assert self.sock is not None
        for _ in range(self.drain_max):
            if self.paused:
                return
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self.drained += 1
            self.on_datagram(data, (addr[0], addr[1]))

    def _busy_poll(self) -> None:
        """Wait for the peer's answer by polling the socket instead of going back to sleep
        in epoll: a lockstep exchange is a ping-pong, and waking a sleeping process costs
        more than the work of a step. Each datagram taken restarts the wait; after
        CHAIN_S in all, control goes back to the event loop so its timers still run."""
        assert self.sock is not None
        start = time.perf_counter()
        end = start + self.busy_poll_s
        while True:
            now = time.perf_counter()
            if now >= end or now - start > CHAIN_S:
                return
            try:
                data, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                continue
            except OSError:
                return
            self.polled += 1
            self.on_datagram(data, (addr[0], addr[1]))
            end = time.perf_counter() + self.busy_poll_s


class UdpEndpoint:
    """Bound UDP socket with an asyncio transport."""

    def __init__(self) -> None:
        self.transport: asyncio.DatagramTransport | None = None
        self.protocol: _Protocol | None = None
        self.local: Addr = ("", 0)
        self._paused = False

    async def open(
        self,
        bind: Addr,
        on_datagram: Callable[[bytes, Addr], None],
        *,
        share_port: bool = False,
        connect: Addr | None = None,
    ) -> None:
        """Bind (with ``share_port``, a port other sockets of ours share: SO_REUSEPORT) and,
        with ``connect``, take datagrams from that peer only. A connected socket on a
        shared port gets its peer's datagrams and the unconnected one everyone else's
        (the kernel picks the most specific socket): a flood from elsewhere never queues
        behind, or in front of, the vehicle's stream."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if share_port:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
        sock.bind(bind)
        if connect is not None:
            sock.connect(connect)
        sock.setblocking(False)
        loop = asyncio.get_running_loop()
        tr, pr = await loop.create_datagram_endpoint(lambda: _Protocol(on_datagram), sock=sock)
        self.transport = tr
        self.protocol = pr
        pr.sock = sock
        name = sock.getsockname()
        self.local = (name[0], name[1])

    def set_drain(self, n: int) -> None:
        """After each datagram, read up to ``n`` more that are already queued (0: one per
        wake-up, asyncio's way)."""
        if self.protocol is not None:
            self.protocol.drain_max = n

    def set_busy_poll(self, seconds: float) -> None:
        """After each datagram, poll up to ``seconds`` for the next one (0: never)."""
        if self.protocol is not None:
            self.protocol.busy_poll_s = seconds

    def send(self, data: bytes, addr: Addr | None) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.sendto(data, addr)

    def pause(self, seconds: float) -> None:
        """Stop reading for a while (the kernel drops what overflows the buffer)."""
        tr: Any = self.transport
        if tr is None or tr.is_closing() or self._paused:
            return
        tr.pause_reading()  # the selector transport has it; typeshed's base does not
        self._paused = True
        if self.protocol is not None:
            self.protocol.paused = True
        asyncio.get_running_loop().call_later(seconds, self._resume)

    def _resume(self) -> None:
        tr: Any = self.transport
        self._paused = False
        if self.protocol is not None:
            self.protocol.paused = False
        if tr is not None and not tr.is_closing():
            tr.resume_reading()

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
