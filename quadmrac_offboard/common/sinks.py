"""Blocking frame sinks for ``replay --stream``: a UDP address, a TCP server that may go
away and come back, a serial port.

``--stream`` paces itself with sleeps, so its writes block. A TCP peer that closes or
resets the link (a ground station restarting) is reconnected as ``fly``'s stream links
are (common/transports.py: 0.25 s, doubling to 2 s, one log line per change of state);
the frames due while the link is down are dropped and counted, not queued, since a
vehicle's telemetry is only worth its moment. A UDP or serial write that fails ends the
stream with a one-line error naming the link and how far it got.
"""

from __future__ import annotations

import logging
import socket
import time
from abc import ABC, abstractmethod
from typing import Any

from quadmrac_offboard.common.errors import QuadmracError
from quadmrac_offboard.common.links import LinkSpec
from quadmrac_offboard.common.transports import RETRY_FIRST_S, RETRY_MAX_S

LOG = logging.getLogger("quadmrac.replay")

CONNECT_TIMEOUT_S = 10.0


class FrameSink(ABC):
    """Writes frames to a link; ``stats()`` for the stream's summary."""

    def __init__(self, spec: LinkSpec) -> None:
        self.spec = spec
        self.sent = 0

    @abstractmethod
    def send(self, frame: bytes) -> None:
        """Write one frame (blocking), or count it dropped."""

    @abstractmethod
    def close(self) -> None:
        """Release the link."""

    def stats(self) -> dict[str, Any]:
        return {"frames_sent": self.sent}

    def _failed(self, exc: OSError) -> QuadmracError:
        return QuadmracError(
            f"--connect {self.spec.text}: the link failed after {self.sent} frames: "
            f"{exc.strerror or exc}"
        )


class UdpSink(FrameSink):
    def __init__(self, spec: LinkSpec, sock: socket.socket | None = None) -> None:
        super().__init__(spec)
        self.own = sock is None
        self.sock = sock if sock is not None else socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = (spec.host, spec.port)

    def send(self, frame: bytes) -> None:
        try:
            self.sock.sendto(frame, self.addr)
        except OSError as exc:
            raise self._failed(exc) from None
        self.sent += 1

    def close(self) -> None:
        if self.own:
            self.sock.close()


class TcpSink(FrameSink):
    """A TCP client that reconnects. The first connection must succeed (a wrong address
    is an error, not something to wait for); after that, a lost peer is retried."""

    def __init__(self, spec: LinkSpec) -> None:
        super().__init__(spec)
        self.sock: socket.socket | None = self._connect(CONNECT_TIMEOUT_S)
        self.reconnects = 0
        self.dropped_offline = 0
        self.retry_s = RETRY_FIRST_S
        self.next_try = 0.0

    def _connect(self, timeout: float) -> socket.socket:
        s = socket.create_connection((self.spec.host, self.spec.port), timeout=timeout)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return s

    def send(self, frame: bytes) -> None:
        if self.sock is None and time.monotonic() >= self.next_try:
            self._retry()
        if self.sock is None:
            self.dropped_offline += 1
            return
        try:
            self.sock.sendall(frame)
        except OSError as exc:
            LOG.warning(
                "--connect %s: link lost after %d frames (%s); reconnecting",
                self.spec.text,
                self.sent,
                exc.strerror or exc,
            )
            self.sock.close()
            self.sock = None
            self.retry_s = RETRY_FIRST_S
            self.next_try = time.monotonic() + self.retry_s
            self.dropped_offline += 1
            return
        self.sent += 1

    def _retry(self) -> None:
        try:
            self.sock = self._connect(min(self.retry_s, 1.0))
        except OSError:
            self.retry_s = min(2.0 * self.retry_s, RETRY_MAX_S)
            self.next_try = time.monotonic() + self.retry_s
            return
        self.reconnects += 1
        LOG.warning(
            "--connect %s: reconnected (%d frames dropped while down so far)",
            self.spec.text,
            self.dropped_offline,
        )

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def stats(self) -> dict[str, Any]:
        return {
            "frames_sent": self.sent,
            "reconnects": self.reconnects,
            "frames_dropped_offline": self.dropped_offline,
        }


class SerialSink(FrameSink):
    def __init__(self, spec: LinkSpec) -> None:
        super().__init__(spec)
        import serial

        self.port = serial.Serial(spec.device, spec.baud)

    def send(self, frame: bytes) -> None:
        try:
            self.port.write(frame)
        except OSError as exc:  # pyserial's SerialException is an OSError
            raise self._failed(exc) from None
        self.sent += 1

    def close(self) -> None:
        self.port.close()


def open_sink(spec: LinkSpec, sock: socket.socket | None = None) -> FrameSink:
    """The sink of a --stream target; ``sock``: send UDP from the caller's socket."""
    if sock is not None or spec.kind == "udpout":
        return UdpSink(spec, sock)
    try:
        if spec.kind == "tcp":
            return TcpSink(spec)
        if spec.kind == "serial":
            return SerialSink(spec)
    except OSError as exc:
        raise QuadmracError(f"--connect {spec.text}: {exc.strerror or exc}") from None
    raise QuadmracError(
        f"--connect {spec.text}: --stream sends, so use udpout:HOST:PORT, tcp:HOST:PORT or a "
        f"serial port, not {spec.kind}"
    )
