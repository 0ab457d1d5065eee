"""Link faults on real sockets: the in-process injector (an endpoint whose sends and
receives go through fault pipelines) and the standalone UDP proxy of ``quadmrac faults``.

Deliveries are asyncio timers on the loop's monotonic clock; a datagram due now is passed
on at once, so a profile without delay adds no latency. Timers fire with the event loop's
resolution (about 1 ms on Linux), which bounds how exactly a configured delay is kept.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from typing import Any

from quadmrac_offboard.common.fault_profile import FaultProfile, LinkFaults
from quadmrac_offboard.common.udp import Addr, UdpEndpoint
from quadmrac_offboard.faults.link import FaultPipe, Origin


class PipeRunner:
    """A FaultPipe driven by the running event loop."""

    def __init__(self, pipe: FaultPipe, deliver: Callable[[bytes, Any], None]) -> None:
        self.pipe = pipe
        self.deliver = deliver
        self._timer: asyncio.TimerHandle | None = None
        self._timer_at = float("inf")

    def push(self, data: bytes, tag: Any) -> None:
        loop = asyncio.get_running_loop()
        now = loop.time()
        self.pipe.push(now, data, tag)
        self._drain_at(now)

    def _drain_at(self, now: float) -> None:
        for data, tag in self.pipe.pop_due(now):
            self.deliver(data, tag)
        nxt = self.pipe.next_due()
        if nxt is None or nxt >= self._timer_at:
            return
        if self._timer is not None:
            self._timer.cancel()
        self._timer_at = nxt
        self._timer = asyncio.get_running_loop().call_at(nxt, self._fire)

    def _fire(self) -> None:
        self._timer = None
        self._timer_at = float("inf")
        self._drain_at(asyncio.get_running_loop().time())

    def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None


class FaultyEndpoint(UdpEndpoint):
    """A UdpEndpoint with faults: sends go through ``send_faults``, receives through
    ``recv_faults``. The controller uses it with (up, down), so ``quadmrac fly`` and the
    demo can fault their own link without a proxy."""

    def __init__(
        self,
        send_faults: LinkFaults,
        recv_faults: LinkFaults,
        seed: int,
        names: tuple[str, str] = ("up", "down"),
        keep_corrupted: bool = False,
    ) -> None:
        super().__init__()
        origin = Origin()
        self.send_pipe = FaultPipe(send_faults, seed, names[0], keep_corrupted, origin)
        self.recv_pipe = FaultPipe(recv_faults, seed, names[1], keep_corrupted, origin)
        self._send_runner = PipeRunner(self.send_pipe, self._send_now)
        self._recv_runner: PipeRunner | None = None

    async def open(
        self,
        bind: Addr,
        on_datagram: Callable[[bytes, Addr], None],
        *,
        share_port: bool = False,
        connect: Addr | None = None,
    ) -> None:
        self._recv_runner = PipeRunner(self.recv_pipe, lambda d, a: on_datagram(d, a))
        runner = self._recv_runner
        await super().open(
            bind, lambda d, a: runner.push(d, a), share_port=share_port, connect=connect
        )

    def _send_now(self, data: bytes, addr: Any) -> None:
        super().send(data, addr)

    def send(self, data: bytes, addr: Addr | None) -> None:
        self._send_runner.push(data, addr)

    def close(self) -> None:
        self._send_runner.close()
        if self._recv_runner is not None:
            self._recv_runner.close()
        super().close()

    def stats(self) -> dict[str, dict[str, float]]:
        return {"send": self.send_pipe.stats.as_dict(), "recv": self.recv_pipe.stats.as_dict()}


def endpoint_for(profile: FaultProfile | None, keep_corrupted: bool = False) -> UdpEndpoint:
    """The controller's endpoint: faulty when the profile has link faults."""
    if profile is None or not profile.has_link_faults:
        return UdpEndpoint()
    return FaultyEndpoint(profile.up, profile.down, profile.seed, keep_corrupted=keep_corrupted)


class FaultProxy:
    """A UDP proxy between a vehicle and a controller with the profile's link faults.

    The vehicle sends to ``vehicle_side`` (where a PX4 SITL sends its offboard link, 14540 by
    default); the proxy forwards that, through the down pipe, from its own second socket
    to ``controller``; what the controller sends back goes through the up pipe to the
    vehicle (its address learned from its datagrams, or ``vehicle`` to speak first).
    """

    def __init__(
        self,
        profile: FaultProfile,
        vehicle_side: Addr,
        controller: Addr,
        vehicle: Addr | None = None,
        controller_side: Addr = ("127.0.0.1", 0),
    ) -> None:
        self.profile = profile
        self.vehicle_side_bind = vehicle_side
        self.controller_side_bind = controller_side
        self.controller = controller
        self.vehicle = vehicle
        origin = Origin()
        self.up = FaultPipe(profile.up, profile.seed, "up", True, origin)
        self.down = FaultPipe(profile.down, profile.seed, "down", True, origin)
        self.vehicle_ep = UdpEndpoint()
        self.controller_ep = UdpEndpoint()
        self.up_runner = PipeRunner(self.up, self._to_vehicle)
        self.down_runner = PipeRunner(self.down, self._to_controller)
        self._done = asyncio.Event()
        self._started = False

    def _to_vehicle(self, data: bytes, _tag: Any) -> None:
        if self.vehicle is not None:
            self.vehicle_ep.send(data, self.vehicle)

    def _to_controller(self, data: bytes, _tag: Any) -> None:
        self.controller_ep.send(data, self.controller)

    def _from_vehicle(self, data: bytes, addr: Addr) -> None:
        self.vehicle = addr  # reply where the vehicle speaks from
        self.down_runner.push(data, addr)

    def _from_controller(self, data: bytes, addr: Addr) -> None:
        self.up_runner.push(data, addr)

    async def start(self) -> None:
        """Bind both sockets (idempotent: run() calls it too)."""
        if self._started:
            return
        self._started = True
        await self.vehicle_ep.open(self.vehicle_side_bind, self._from_vehicle)
        await self.controller_ep.open(self.controller_side_bind, self._from_controller)

    async def run(self, duration_s: float | None = None) -> dict[str, Any]:
        await self.start()
        try:
            if duration_s is None:
                await self._done.wait()
            else:
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._done.wait(), duration_s)
        finally:
            self.close()
        return self.report()

    def stop(self) -> None:
        self._done.set()

    def close(self) -> None:
        self.up_runner.close()
        self.down_runner.close()
        self.vehicle_ep.close()
        self.controller_ep.close()

    def report(self) -> dict[str, Any]:
        return {
            "profile": self.profile.name,
            "seed": self.profile.seed,
            "up": self.up.stats.as_dict(),
            "down": self.down.stats.as_dict(),
        }
