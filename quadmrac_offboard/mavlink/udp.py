"""A thin asyncio UDP endpoint: datagrams in -> callback, bytes out -> peers."""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Callable

Addr = tuple[str, int]
RCVBUF = 4 * 1024 * 1024  # the default buffer holds a few hundred small datagrams


def parse_hostport(text: str, what: str) -> Addr:
    """'HOST:PORT' -> (host, port), with an error naming the flag."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{what}: expected HOST:PORT, got {text!r}")
    return host, int(port)


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Callable[[bytes, Addr], None]) -> None:
        self.on_datagram = on_datagram
        self.errors = 0

    def datagram_received(self, data: bytes, addr: Addr) -> None:
        self.on_datagram(data, (addr[0], addr[1]))

    def error_received(self, exc: Exception) -> None:
        self.errors += 1  # ICMP port unreachable when a peer is gone: keep serving


class UdpEndpoint:
    """Bound UDP socket with an asyncio transport."""

    def __init__(self) -> None:
        self.transport: asyncio.DatagramTransport | None = None
        self.protocol: _Protocol | None = None
        self.local: Addr = ("", 0)

    async def open(self, bind: Addr, on_datagram: Callable[[bytes, Addr], None]) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
        sock.bind(bind)
        sock.setblocking(False)
        loop = asyncio.get_running_loop()
        tr, pr = await loop.create_datagram_endpoint(lambda: _Protocol(on_datagram), sock=sock)
        self.transport = tr
        self.protocol = pr
        name = sock.getsockname()
        self.local = (name[0], name[1])

    def send(self, data: bytes, addr: Addr) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.sendto(data, addr)

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
