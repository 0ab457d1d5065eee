"""MAVLink byte transports on asyncio, one interface for every connection string
(common/links.py): UDP (listen or call), TCP (connect or listen) and serial ports.

A transport hands the caller byte runs that hold whole frames (``on_data(data, peer)``):
UDP datagrams as they come, and for the stream transports (TCP, serial) the stream cut
at frame boundaries, a frame split across reads kept until its end arrives
(:class:`StreamFrames`). ``send(data, peer)`` writes to a peer (a UDP address) or, on a
stream, to the other end. No MAVLink parsing here beyond frame lengths.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from typing import Any, Protocol

from quadmrac_offboard.common.links import LinkSpec
from quadmrac_offboard.common.udp import Addr, UdpEndpoint

LOG = logging.getLogger(__name__)
OnData = Callable[[bytes, Addr], None]
STX_V1, STX_V2 = 0xFE, 0xFD
MAX_FRAME = 280  # the longest MAVLink 2 frame (signed), so a kept tail stays short
READ_SIZE = 4096


class Transport(Protocol):
    """What a flight, the simulator or a stream needs of a link."""

    local: Addr

    async def open(self, on_data: OnData) -> None: ...

    def send(self, data: bytes, peer: Addr | None = None) -> None: ...

    def close(self) -> None: ...


class StreamFrames:
    """Cuts a byte stream at frame boundaries: what ``push`` returns is whole frames (and
    any junk between them, which the codec counts); a frame still arriving is kept."""

    def __init__(self) -> None:
        self.tail = b""

    def push(self, data: bytes) -> bytes:
        buf = self.tail + data
        i, n = 0, len(buf)
        cut = 0
        while i < n:
            b = buf[i]
            if b == STX_V2:
                if i + 3 > n:
                    break
                end = i + 10 + buf[i + 1] + 2 + (13 if buf[i + 2] & 1 else 0)
            elif b == STX_V1:
                if i + 2 > n:
                    break
                end = i + 6 + buf[i + 1] + 2
            else:
                i += 1
                cut = i
                continue
            if end > n:
                break
            i = end
            cut = i
        out, self.tail = buf[:cut], buf[cut:]
        if len(self.tail) > MAX_FRAME:  # no frame is this long: junk, pass it on
            out, self.tail = buf, b""
        return out


class UdpTransport:
    """UDP: ``udpin`` binds its address and answers whoever speaks; ``udpout`` binds an
    ephemeral port and sends to its address first."""

    def __init__(self, spec: LinkSpec, endpoint: UdpEndpoint | None = None) -> None:
        self.spec = spec
        self.endpoint = endpoint if endpoint is not None else UdpEndpoint()
        self.local: Addr = ("", 0)

    async def open(self, on_data: OnData) -> None:
        if self.spec.listens:
            # shared, so that a socket connected to the vehicle can take its stream apart
            bind = (self.spec.host, self.spec.port)
            await self.endpoint.open(bind, on_data, share_port=True)
        else:  # connected: only the vehicle's datagrams reach us
            await self.endpoint.open(
                ("0.0.0.0", 0), on_data, connect=(self.spec.host, self.spec.port)
            )
        self.local = self.endpoint.local

    def send(self, data: bytes, peer: Addr | None = None) -> None:
        if peer is None:
            if self.spec.listens:
                return  # nobody to send to until a peer speaks
            peer = (self.spec.host, self.spec.port)
        self.endpoint.send(data, peer)

    def close(self) -> None:
        self.endpoint.close()


class _StreamTransport:
    """Shared by TCP and serial: a reader task feeding whole frames to ``on_data``."""

    def __init__(self, spec: LinkSpec) -> None:
        self.spec = spec
        self.local: Addr = ("", 0)
        self.peer: Addr = (str(spec), 0)
        self._writer: Any = None
        self._task: asyncio.Task[None] | None = None

    def _start_reader(self, reader: asyncio.StreamReader, on_data: OnData) -> None:
        frames = StreamFrames()

        async def pump() -> None:
            while True:
                data = await reader.read(READ_SIZE)
                if not data:
                    LOG.warning("%s: the other end closed the connection", self.spec)
                    return
                whole = frames.push(data)
                if whole:
                    on_data(whole, self.peer)

        self._task = asyncio.get_running_loop().create_task(pump())

    def send(self, data: bytes, peer: Addr | None = None) -> None:
        w = self._writer
        if w is not None and not w.is_closing():
            w.write(data)

    def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
        if self._writer is not None:
            with contextlib.suppress(Exception):
                self._writer.close()


class TcpTransport(_StreamTransport):
    """TCP: ``tcp`` connects to its address (as mavlink-router or a PX4 SITL TCP port
    expects); ``tcpin`` listens and takes the first client."""

    def __init__(self, spec: LinkSpec) -> None:
        super().__init__(spec)
        self._server: Any = None

    async def open(self, on_data: OnData) -> None:
        if self.spec.kind == "tcp":
            reader, self._writer = await asyncio.open_connection(self.spec.host, self.spec.port)
            self.peer = (self.spec.host, self.spec.port)
            self._note_local()
            self._start_reader(reader, on_data)
            return

        def client(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            if self._writer is not None:  # one partner, as a serial line has
                writer.close()
                return
            self._writer = writer
            name = writer.get_extra_info("peername")
            self.peer = (str(name[0]), int(name[1])) if name else self.peer
            self._start_reader(reader, on_data)

        self._server = await asyncio.start_server(client, self.spec.host, self.spec.port)
        sock = self._server.sockets[0].getsockname()
        self.local = (str(sock[0]), int(sock[1]))

    def _note_local(self) -> None:
        name = self._writer.get_extra_info("sockname") if self._writer is not None else None
        if name:
            self.local = (str(name[0]), int(name[1]))

    def close(self) -> None:
        super().close()
        if self._server is not None:
            self._server.close()


class SerialTransport(_StreamTransport):
    """A serial port (a companion computer's link to PX4's TELEM2) at its baud rate,
    through pyserial, read when the loop sees the descriptor readable."""

    def __init__(self, spec: LinkSpec) -> None:
        super().__init__(spec)
        self._port: Any = None

    async def open(self, on_data: OnData) -> None:
        import serial

        try:
            self._port = serial.Serial(self.spec.device, self.spec.baud, timeout=0)
        except serial.SerialException as exc:
            raise OSError(str(exc)) from None
        self.local = (self.spec.device, self.spec.baud)
        loop = asyncio.get_running_loop()
        frames = StreamFrames()
        port = self._port

        def readable() -> None:
            try:
                data = port.read(port.in_waiting or 1)
            except Exception as exc:  # the device went away
                LOG.warning("%s: %s", self.spec, exc)
                loop.remove_reader(port.fileno())
                return
            whole = frames.push(bytes(data))
            if whole:
                on_data(whole, self.peer)

        loop.add_reader(port.fileno(), readable)

    def send(self, data: bytes, peer: Addr | None = None) -> None:
        if self._port is not None:
            try:
                self._port.write(data)
            except Exception as exc:
                LOG.warning("%s: write failed: %s", self.spec, exc)

    def close(self) -> None:
        if self._port is not None:
            with contextlib.suppress(Exception):
                asyncio.get_running_loop().remove_reader(self._port.fileno())
            with contextlib.suppress(Exception):
                self._port.close()


def transport_for(spec: LinkSpec, udp: UdpEndpoint | None = None) -> Transport:
    """The transport of a connection string (``udp``: the endpoint a UDP link uses, e.g.
    one that injects link faults)."""
    if spec.kind in ("udpin", "udpout"):
        return UdpTransport(spec, udp)
    if spec.kind in ("tcp", "tcpin"):
        return TcpTransport(spec)
    return SerialTransport(spec)
