"""MAVLink byte transports on asyncio, one interface for every connection string
(common/links.py): UDP (listen or call), TCP (connect or listen) and serial ports.

A transport hands the caller byte runs that hold whole frames (``on_data(data, peer)``):
UDP datagrams as they come, and for the stream transports (TCP, serial) the stream cut
at frame boundaries, a frame split across reads kept until its end arrives
(:class:`StreamFrames`). ``send(data, peer)`` writes to a peer (a UDP address) or, on a
stream, to the other end. No MAVLink parsing here beyond frame lengths.

An outgoing TCP link (``tcp:``) keeps itself connected, as MAVSDK's and pymavlink's TCP
clients do for a SITL that restarts: a peer not up yet, or one that closes or resets the
connection, is called again after 0.25 s, doubling to 2 s, for as long as the link is
open. One log line per change of state (connected; cannot connect, retrying; lost,
reconnecting; reconnected), none per attempt. Writes while no peer is connected are
dropped and counted (``offline``), never queued.
"""

from __future__ import annotations

import abc
import asyncio
import contextlib
import logging
import os
import socket
import time
from collections.abc import Callable
from typing import Any, Protocol

from quadmrac_offboard.common.links import LinkSpec
from quadmrac_offboard.common.udp import Addr, UdpEndpoint

LOG = logging.getLogger(__name__)
OnData = Callable[[bytes, Addr], None]
STX_V1, STX_V2 = 0xFE, 0xFD
MAX_FRAME = 280  # the longest MAVLink 2 frame (signed), so a kept tail stays short
READ_SIZE = 4096
# Bytes a stream may hold unsent (a peer that stops reading, a slow serial line): beyond
# it a write is dropped whole and counted. Memory stays bounded, and stale setpoints are
# not queued behind a link that cannot carry them (8 KB: 90 ms at 921600 baud).
MAX_BACKLOG = 8192
RETRY_FIRST_S = 0.25  # a restarting peer listens again within a fraction of a second
RETRY_MAX_S = 2.0
ATTEMPT_TIMEOUT_S = 5.0  # a host that drops SYNs: the next attempt, not a hung link
# A connection that ends this soon with nothing received (a listener that serves someone
# else and closes the newcomer) is a refused attempt, not a connection that was up.
SETTLE_S = 1.0


class Transport(Protocol):
    """What a flight, the simulator or a stream needs of a link."""

    local: Addr

    async def open(self, on_data: OnData) -> None: ...

    def send(self, data: bytes, peer: Addr | None = None) -> None: ...

    def close(self) -> None: ...


def scan_frames(buf: bytes) -> tuple[list[tuple[int, int]], int]:
    """The (start, end) of every whole frame in ``buf``, and where its complete part ends
    (after it: a frame still arriving). Bytes outside the spans are junk."""
    spans: list[tuple[int, int]] = []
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
        spans.append((i, end))
        i = end
        cut = i
    return spans, cut


class StreamFrames:
    """Cuts a byte stream at frame boundaries: what ``push`` returns is whole frames (and
    any junk between them, which the codec counts); a frame still arriving is kept."""

    def __init__(self) -> None:
        self.tail = b""

    def push(self, data: bytes) -> bytes:
        buf = self.tail + data
        _, cut = scan_frames(buf)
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


class StreamTransport(abc.ABC):
    """Shared by TCP and serial: a reader task feeding whole frames to ``on_data``, and the
    counters of what could not be written."""

    def __init__(self, spec: LinkSpec) -> None:
        self.spec = spec
        self.local: Addr = ("", 0)
        self.peer: Addr = (str(spec), 0)
        self._writer: Any = None
        self._task: asyncio.Task[Any] | None = None
        self.dropped = 0  # writes dropped because the backlog was full
        self.dropped_bytes = 0
        self.offline = 0  # writes dropped because no peer was connected
        self.offline_bytes = 0
        self.connects = 0  # connections made or clients taken (a serial port: its opening)
        self.disconnects = 0

    @abc.abstractmethod
    async def open(self, on_data: OnData) -> None:
        """Connect, listen or open the port; start feeding ``on_data``."""

    async def _pump(
        self,
        reader: asyncio.StreamReader,
        on_data: OnData,
        on_first: Callable[[], None] | None = None,
    ) -> None:
        """Feed whole frames until the connection ends (``on_first``: when the peer first
        speaks on it)."""
        frames = StreamFrames()
        got = False
        while True:
            try:
                data = await reader.read(READ_SIZE)
            except OSError as exc:  # a reset: as much an end as a close
                self._lost(f"{exc.strerror or exc}")
                return
            if not data:
                self._lost("the other end closed the connection")
                return
            if not got:
                got = True
                if on_first is not None:
                    on_first()
            whole = frames.push(data)
            if whole:
                on_data(whole, self.peer)

    def _lost(self, why: str) -> None:
        LOG.warning("%s: %s", self.spec, why)
        self.disconnects += 1
        if self._writer is not None:  # so that a listener takes the next client
            self._writer.close()

    def _start_reader(self, reader: asyncio.StreamReader, on_data: OnData) -> None:
        self._task = asyncio.get_running_loop().create_task(self._pump(reader, on_data))

    @property
    def connected(self) -> bool:
        w = self._writer
        return w is not None and not w.is_closing()

    def pending(self) -> int:
        """Bytes written and not yet sent."""
        w = self._writer
        return 0 if w is None else int(w.transport.get_write_buffer_size())

    def _room_for(self, data: bytes) -> bool:
        if self.pending() + len(data) <= MAX_BACKLOG:
            return True
        self.dropped += 1
        self.dropped_bytes += len(data)
        return False

    def _drop_offline(self, data: bytes) -> None:
        self.offline += 1
        self.offline_bytes += len(data)

    def send(self, data: bytes, peer: Addr | None = None) -> None:
        if not self.connected:
            self._drop_offline(data)
        elif self._room_for(data):
            self._writer.write(data)

    def stats(self) -> dict[str, Any]:
        """The link's counters (the fly summary's ``link.stream``, a relay's ``transport``)."""
        return {
            "kind": self.spec.kind,
            "connected": self.connected,
            "connects": self.connects,
            "reconnects": max(0, self.connects - 1),
            "disconnects": self.disconnects,
            "dropped_writes": self.dropped,
            "dropped_bytes": self.dropped_bytes,
            "offline_writes": self.offline,
            "offline_bytes": self.offline_bytes,
        }

    def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
        if self._writer is not None:
            with contextlib.suppress(Exception):
                self._writer.close()


class TcpTransport(StreamTransport):
    """TCP: ``tcp`` connects to its address (as mavlink-router or a PX4 SITL TCP port
    expects) and keeps calling it while the link is open; ``tcpin`` listens and serves one
    client at a time."""

    def __init__(self, spec: LinkSpec) -> None:
        super().__init__(spec)
        self._server: Any = None
        self._settled = False  # this connection is up (it spoke, or lasted SETTLE_S)
        self._failing = False  # down, and that has been said
        self._down_since: float | None = None
        self._offline_at_down = 0

    async def open(self, on_data: OnData) -> None:
        if self.spec.kind == "tcp":
            self.peer = (self.spec.host, self.spec.port)
            try:
                reader: asyncio.StreamReader | None = await self._attempt()
            except socket.gaierror:  # a name that does not resolve: a mistake, not a late peer
                raise
            except OSError as exc:
                reader = None
                # asyncio's text for a refusal is "Connect call failed (addr)": the errno says why
                why = os.strerror(exc.errno) if exc.errno else str(exc)
                self._down(f"cannot connect ({why})")
            loop = asyncio.get_running_loop()
            self._task = loop.create_task(self._keep_connected(reader, on_data))
            return

        def client(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            # one partner at a time, as a serial line has; the next once it has gone
            if self.connected:
                writer.close()
                return
            self._writer = writer
            name = writer.get_extra_info("peername")
            self.peer = (str(name[0]), int(name[1])) if name else self.peer
            self.connects += 1
            LOG.info("%s: client %s:%d connected", self.spec, *self.peer)
            self._start_reader(reader, on_data)

        self._server = await asyncio.start_server(client, self.spec.host, self.spec.port)
        sock = self._server.sockets[0].getsockname()
        self.local = (str(sock[0]), int(sock[1]))

    async def _attempt(self) -> asyncio.StreamReader:
        """One call to the peer; OSError if it does not answer."""
        connecting = asyncio.open_connection(self.spec.host, self.spec.port)
        try:
            reader, self._writer = await asyncio.wait_for(connecting, ATTEMPT_TIMEOUT_S)
        except TimeoutError:
            raise OSError(f"no answer in {ATTEMPT_TIMEOUT_S:g} s") from None
        self._settled = False
        self._note_local()
        return reader

    async def _keep_connected(self, reader: asyncio.StreamReader | None, on_data: OnData) -> None:
        loop = asyncio.get_running_loop()
        delay = RETRY_FIRST_S
        while True:
            if reader is not None:
                settle = loop.call_later(SETTLE_S, self._settle)
                await self._pump(reader, on_data, self._settle)
                settle.cancel()
                reader = None
                if self._settled:  # it was up: a restarting peer is back soon
                    delay = RETRY_FIRST_S
            await asyncio.sleep(delay)
            delay = min(2 * delay, RETRY_MAX_S)
            try:
                reader = await self._attempt()
            except OSError as exc:  # said once, when the link went down
                LOG.debug("%s: %s", self.spec, exc)

    def _settle(self) -> None:
        if self._settled or not self.connected:
            return
        self._settled = True
        self.connects += 1
        if self._down_since is None:
            LOG.info("%s: connected", self.spec)
        else:
            LOG.info(
                "%s: %s after %.1f s (%d writes dropped meanwhile)",
                self.spec,
                "reconnected" if self.connects > 1 else "connected",
                time.monotonic() - self._down_since,
                self.offline - self._offline_at_down,
            )
        self._failing = False
        self._down_since = None

    def _down(self, why: str) -> None:
        """No connection: said once, however many attempts fail after it."""
        if self._down_since is None:
            self._down_since = time.monotonic()
            self._offline_at_down = self.offline
        if not self._failing:
            self._failing = True
            LOG.warning("%s: %s; retrying every %g s at most", self.spec, why, RETRY_MAX_S)

    def _lost(self, why: str) -> None:
        if self.spec.kind == "tcpin":
            super()._lost(f"{why}; waiting for the next client")
            return
        if self._writer is not None:
            self._writer.close()
        if self._settled:
            self.disconnects += 1
            self._failing = True  # "lost, reconnecting" says it; the attempts are silent
            self._down_since, self._offline_at_down = time.monotonic(), self.offline
            LOG.warning("%s: connection lost (%s); reconnecting", self.spec, why)
        else:  # closed before it was up: a refused attempt
            self._down(f"{why} at once")

    def _note_local(self) -> None:
        name = self._writer.get_extra_info("sockname") if self._writer is not None else None
        if name:
            self.local = (str(name[0]), int(name[1]))

    def close(self) -> None:
        super().close()
        if self._server is not None:
            self._server.close()


class SerialTransport(StreamTransport):
    """A serial port (a companion computer's link to PX4's TELEM2) at its baud rate,
    through pyserial, read when the loop sees the descriptor readable. Writes go through
    a buffer the loop empties when the port can take more: pyserial's own write blocks (or,
    with a zero timeout, spins) while the line is full."""

    def __init__(self, spec: LinkSpec) -> None:
        super().__init__(spec)
        self._port: Any = None
        self._out = bytearray()
        self._gone = False  # the device went away (unplugged): not reopened

    async def open(self, on_data: OnData) -> None:
        import serial

        try:
            self._port = serial.Serial(self.spec.device, self.spec.baud, timeout=0)
        except serial.SerialException as exc:  # its text repeats the errno and the path
            why = os.strerror(exc.errno) if isinstance(exc.errno, int) else str(exc)
            raise OSError(exc.errno, f"cannot open {self.spec.device}: {why}") from None
        self.local = (self.spec.device, self.spec.baud)
        self.connects = 1
        loop = asyncio.get_running_loop()
        frames = StreamFrames()
        port = self._port

        def readable() -> None:
            try:
                data = port.read(port.in_waiting or 1)
            except Exception as exc:  # the device went away
                self._went_away(str(exc))
                loop.remove_reader(port.fileno())
                return
            whole = frames.push(bytes(data))
            if whole:
                on_data(whole, self.peer)

        loop.add_reader(port.fileno(), readable)

    @property
    def connected(self) -> bool:
        return self._port is not None and not self._gone

    def _went_away(self, why: str) -> None:
        if not self._gone:
            self._gone = True
            self.disconnects += 1
            LOG.warning("%s: %s", self.spec, why)

    def pending(self) -> int:
        return len(self._out)

    def send(self, data: bytes, peer: Addr | None = None) -> None:
        if not self.connected:
            self._drop_offline(data)
            return
        if not self._room_for(data):
            return
        waiting = bool(self._out)
        self._out += data
        if not waiting:
            self._flush()

    def _flush(self) -> None:
        """Write what the port takes now (its descriptor is non-blocking, as pyserial
        opens it); the rest when the loop sees it writable."""
        fd = self._port.fileno()
        loop = asyncio.get_running_loop()
        try:
            n = os.write(fd, self._out)
        except BlockingIOError:
            n = 0
        except OSError as exc:  # the device went away
            self._went_away(f"write failed: {exc}")
            self._out.clear()
            loop.remove_writer(fd)
            return
        del self._out[:n]
        if self._out:
            loop.add_writer(fd, self._flush)
        else:
            loop.remove_writer(fd)

    def close(self) -> None:
        if self._port is not None:
            with contextlib.suppress(Exception):
                loop = asyncio.get_running_loop()
                loop.remove_reader(self._port.fileno())
                loop.remove_writer(self._port.fileno())
            with contextlib.suppress(Exception):
                self._port.close()


def transport_for(spec: LinkSpec, udp: UdpEndpoint | None = None) -> Transport:
    """The transport of a connection string (``udp``: the endpoint a UDP link uses, e.g.
    one that injects link faults)."""
    if spec.kind in ("udpin", "udpout"):
        return UdpTransport(spec, udp)
    return stream_transport(spec)


def stream_transport(spec: LinkSpec) -> StreamTransport:
    """The transport of a stream connection string (tcp, tcpin, serial)."""
    if spec.kind in ("tcp", "tcpin"):
        return TcpTransport(spec)
    if spec.kind == "serial":
        return SerialTransport(spec)
    raise ValueError(f"{spec.text or spec}: {spec.kind} is not a stream (tcp, tcpin, serial)")
