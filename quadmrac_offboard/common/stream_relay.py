"""A stream link (a TCP client or listener, a serial port) relayed to a UDP peer on
loopback, so that a core that speaks UDP only (the simulator's vehicle, the fault proxy)
serves a stream unchanged.

Each whole frame from the stream (cut by common/transports.py) goes to the peer as one
datagram, so what the UDP side does per datagram (the fault pipes, the vehicle's source
gate) it does per frame; each datagram from the peer goes onto the stream as it is.
Datagrams from any other address are dropped: the relay's port is on 127.0.0.1, but a
local process must not be able to write onto the serial line through it. Both directions
are bounded: the stream's own backlog (transports.MAX_BACKLOG) and the UDP socket's send
buffer, past which frames are dropped and counted, never queued. A TCP client stream
calls its peer again when the connection is refused or lost (common/transports.py); in
the meantime what the core sends is dropped and counted.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Coroutine
from dataclasses import asdict, dataclass
from typing import Any, TypeVar

from quadmrac_offboard.common.links import LinkSpec
from quadmrac_offboard.common.transports import MAX_BACKLOG, scan_frames, stream_transport
from quadmrac_offboard.common.udp import Addr, UdpEndpoint

CONNECT_TIMEOUT_S = 10.0  # a TCP peer that never answers: an error, not a hung start
LOOPBACK = ("127.0.0.1", 0)
T = TypeVar("T")


@dataclass
class RelayStats:
    frames_to_udp: int = 0
    datagrams_to_stream: int = 0
    junk_bytes: int = 0  # stream bytes outside any frame, not forwarded
    dropped_to_udp: int = 0  # frames dropped: the UDP send buffer was full
    dropped_no_peer: int = 0  # frames that arrived before the UDP peer was known
    strangers: int = 0  # datagrams from an address other than the peer, dropped


class StreamRelay:
    """``bind()`` the UDP side, tell the core that address, then ``connect(peer)`` with the
    core's own UDP address: that opens the stream (connects, listens or opens the port)."""

    def __init__(self, spec: LinkSpec) -> None:
        self.spec = spec
        self.stream = stream_transport(spec)  # ValueError for a UDP string
        self.udp = UdpEndpoint()
        self.peer: Addr | None = None
        self.stats = RelayStats()

    async def bind(self) -> Addr:
        """Open the UDP side on an ephemeral loopback port; its address."""
        await self.udp.open(LOOPBACK, self._from_udp)
        return self.udp.local

    async def connect(self, peer: Addr) -> None:
        """Relay to ``peer`` and open the stream (OSError naming the cause on failure)."""
        self.peer = peer
        try:
            await asyncio.wait_for(self.stream.open(self._from_stream), CONNECT_TIMEOUT_S)
        except TimeoutError:
            raise OSError(f"no answer in {CONNECT_TIMEOUT_S:.0f} s") from None

    def _from_stream(self, run: bytes, _addr: Addr) -> None:
        spans, _ = scan_frames(run)  # a run of whole frames: only its junk is left out
        self.stats.junk_bytes += len(run) - sum(e - s for s, e in spans)
        if self.peer is None:
            self.stats.dropped_no_peer += len(spans)
            return
        tr: Any = self.udp.transport  # the selector transport has a buffer size; typeshed's not
        for s, e in spans:
            if tr is not None and tr.get_write_buffer_size() > MAX_BACKLOG:
                self.stats.dropped_to_udp += 1
                continue
            self.udp.send(run[s:e], self.peer)
            self.stats.frames_to_udp += 1

    def _from_udp(self, data: bytes, addr: Addr) -> None:
        if addr != self.peer:
            self.stats.strangers += 1
            return
        self.stats.datagrams_to_stream += 1
        self.stream.send(data)

    def close(self) -> None:
        self.stream.close()
        self.udp.close()

    def report(self) -> dict[str, Any]:
        return {
            "link": self.spec.text or str(self.spec),
            "udp": f"{self.udp.local[0]}:{self.udp.local[1]}",
            **asdict(self.stats),
            "dropped_to_stream": self.stream.dropped,
            "transport": self.stream.stats(),  # reconnects, and writes dropped while offline
        }


class RelayThread:
    """A StreamRelay on an event loop of its own, in a daemon thread, for a core whose loop
    is often blocked: the simulator's real-time clock sleeps and spins up to each tick and
    in lockstep it busy-polls its socket for the next setpoint, which would hold up a relay
    sharing its loop by a tick or more at every exchange."""

    def __init__(self, spec: LinkSpec) -> None:
        self.relay = StreamRelay(spec)
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(
            target=self.loop.run_forever, name=f"relay {spec}", daemon=True
        )

    def _call(self, coro: Coroutine[Any, Any, T]) -> T:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(2 * CONNECT_TIMEOUT_S)

    def bind(self) -> Addr:
        self.thread.start()
        return self._call(self.relay.bind())

    def connect(self, peer: Addr) -> None:
        self._call(self.relay.connect(peer))

    async def _shutdown(self) -> None:
        self.relay.close()
        await asyncio.sleep(0)  # let the cancelled reader task finish

    def stop(self) -> None:
        if self.thread.is_alive():
            self._call(self._shutdown())
            self.loop.call_soon_threadsafe(self.loop.stop)
            self.thread.join(timeout=5)
        if not self.thread.is_alive():
            self.loop.close()
