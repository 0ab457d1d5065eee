"""Who one of the vehicle's UDP links talks to, without I/O.

As PX4's UDP link (mavlink_receiver.cpp: the first source heard becomes the client
address, mavlink_main.cpp sends to it): telemetry goes to the link's remote until a valid
frame arrives, then to that frame's sender, the partner. Beside the partner, up to
MAX_SUBSCRIBERS peers that sent a HEARTBEAT and asked for a stream (REQUEST_DATA_STREAM or
SET_MESSAGE_INTERVAL) get it too: PX4 sends to its partner alone, and a second tool on the
same port is a convenience of this simulator. Anyone else gets only the replies to what it
sent, within a byte budget: a 21-byte HEARTBEAT from a spoofed port must not buy a stream
of telemetry (the amplification an open peer list allowed: 5000x).

Where this differs from PX4: a partner silent for PARTNER_EXPIRY_S is dropped and the next
valid sender adopted (PX4 keeps its first partner until it restarts), so a controller
restarted on another port is served.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from quadmrac_offboard.common.codec import Frame
from quadmrac_offboard.common.udp import Addr

PARTNER_EXPIRY_S = 10.0
SUBSCRIBER_EXPIRY_S = 10.0  # a heartbeat a second keeps a subscriber
MAX_SUBSCRIBERS = 8
REPLY_BUDGET_BYTES = 16_384  # per window, to a source that is neither partner nor subscriber
REPLY_WINDOW_S = 1.0
HEARTBEAT, REQUEST_DATA_STREAM = 0, 66
COMMAND_INT, COMMAND_LONG = 75, 76
SET_MESSAGE_INTERVAL = 511


@dataclass
class _Peer:
    seen_at: float
    heartbeat_at: float = -1e9
    asked: bool = False  # sent a stream request


def asks_for_a_stream(f: Frame) -> bool:
    if f.msgid == REQUEST_DATA_STREAM:
        return True
    return f.msgid in (COMMAND_INT, COMMAND_LONG) and f.msg.command == SET_MESSAGE_INTERVAL


class LinkPeers:
    def __init__(self, remote: Addr | None) -> None:
        self.remote = remote
        self.partner: Addr | None = None
        self.partner_heard = -1e9
        self.adoptions = 0
        self._peers: dict[Addr, _Peer] = {}
        self._reply_window = -1e9
        self._reply_bytes: Counter[Addr] = Counter()
        self.counts: Counter[str] = Counter()

    # ------------------------------------------------------------------ input
    def heard(self, addr: Addr, frames: list[Frame], now: float) -> bool:
        """Valid frames from ``addr``; True when it became the partner just now."""
        if not frames:
            return False
        if addr == self.partner:
            self.heard_partner(now)
            return False
        if self.partner is None or now - self.partner_heard > PARTNER_EXPIRY_S:
            self.partner, self.partner_heard = addr, now
            self._peers.pop(addr, None)
            self.adoptions += 1
            return True
        peer = self._peers.get(addr)
        for f in frames:
            if f.msgid == HEARTBEAT or asks_for_a_stream(f):
                if peer is None:
                    self._expire(now)
                    if len(self._peers) >= 4 * MAX_SUBSCRIBERS:  # a port scan: not tracked
                        self.counts["peers not tracked"] += 1
                        return False
                    peer = self._peers[addr] = _Peer(now)
                peer.seen_at = now
                if f.msgid == HEARTBEAT:
                    peer.heartbeat_at = now
                else:
                    peer.asked = True
        return False

    def heard_partner(self, now: float) -> None:
        """Valid frames from the partner (it stays the partner)."""
        self.partner_heard = now

    # ------------------------------------------------------------------ output
    def targets(self, now: float) -> list[Addr]:
        """Where telemetry goes: the partner (the remote before one is heard) and the
        subscribers."""
        head = self.partner if self.partner is not None else self.remote
        if not self._peers:  # nobody else (each datagram asks): nothing to expire or list
            return [] if head is None else [head]
        self._expire(now)
        out: list[Addr] = []
        if head is not None:
            out.append(head)
        subs = [
            a
            for a, p in self._peers.items()
            if p.asked and now - p.heartbeat_at <= SUBSCRIBER_EXPIRY_S and a != head
        ]
        if len(subs) > MAX_SUBSCRIBERS:
            self.counts["subscribers over the limit"] += len(subs) - MAX_SUBSCRIBERS
            subs = subs[:MAX_SUBSCRIBERS]
        return out + subs

    def is_target(self, addr: Addr, now: float) -> bool:
        return addr in self.targets(now)

    def reply_allowed(self, addr: Addr, nbytes: int, now: float) -> bool:
        """Replies to a source that gets no telemetry: at most REPLY_BUDGET_BYTES a window."""
        if now - self._reply_window >= REPLY_WINDOW_S:
            self._reply_window = now
            self._reply_bytes.clear()
        if self._reply_bytes[addr] + nbytes > REPLY_BUDGET_BYTES:
            self.counts["replies over budget"] += 1
            return False
        self._reply_bytes[addr] += nbytes
        return True

    def _expire(self, now: float) -> None:
        for a, p in list(self._peers.items()):
            if now - p.seen_at > SUBSCRIBER_EXPIRY_S:
                del self._peers[a]

    def describe(self, now: float) -> dict[str, object]:
        return {
            "partner": None if self.partner is None else f"{self.partner[0]}:{self.partner[1]}",
            "adoptions": self.adoptions,
            "telemetry_to": [f"{h}:{p}" for h, p in self.targets(now)],
            **dict(self.counts),
        }
