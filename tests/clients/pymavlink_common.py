"""pymavlink helpers shared by the pymavlink programs: the connection, PX4 mode decoding,
and waits that name what they waited for."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from tests.clients.common import Progress, Stop, host_port

MAV_RESULT = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
}


def connect(url: str) -> Any:
    """``udpin://HOST:PORT`` → pymavlink's ``udpin:HOST:PORT``: it listens, and answers the
    address it last heard from (the vehicle sends first). As a GCS: sysid 255. pymavlink
    switches itself to MAVLink 2 on the first v2 frame."""
    host, port = host_port(url)
    return mavutil.mavlink_connection(
        f"udpin:{host}:{port}", source_system=255, source_component=190
    )


def px4_mode(custom_mode: int) -> tuple[int, int]:
    """(main mode, sub mode) of a PX4 HEARTBEAT custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def describe(hb: Any) -> str:
    main, sub = px4_mode(int(hb.custom_mode))
    name = mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode)
    armed = "armed" if hb.base_mode & 128 else "disarmed"
    return f"{name} (main {main} sub {sub}, custom_mode 0x{hb.custom_mode:08X}, {armed})"


def wait_ack(
    master: Any,
    command: int,
    progress: Progress,
    limit_s: float = 3.0,
    between: Callable[[], None] | None = None,
) -> Any:
    """The recipe's ``recv_match(type='COMMAND_ACK')`` loop, skipping ACKs of other commands,
    bounded by ``limit_s``; ``between`` runs every 50 ms (a setpoint stream)."""
    end = time.monotonic() + limit_s
    others: list[str] = []
    while time.monotonic() < end:
        if between is not None:
            between()
        m = master.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.05)
        if m is None:
            continue
        if m.get_type() == "STATUSTEXT":
            progress.status(m.text)
            continue
        if m.command != command:
            others.append(f"{m.command}:{MAV_RESULT.get(m.result, m.result)}")
            continue
        print(
            f"COMMAND_ACK {command}: {MAV_RESULT.get(m.result, m.result)} "
            f"(to {m.target_system}/{m.target_component})",
            flush=True,
        )
        if m.result != 0:  # the vehicle's reason usually follows as a STATUSTEXT
            drain_texts(master, progress, 0.3, between)
        return m
    seen = f" (ACKs of other commands: {', '.join(others)})" if others else ""
    raise Stop(f"no COMMAND_ACK for command {command} within {limit_s:g} s{seen}")


def drain_texts(
    master: Any, progress: Progress, seconds: float, between: Callable[[], None] | None
) -> None:
    """Read STATUSTEXTs for ``seconds`` (into the step log)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if between is not None:
            between()
        m = master.recv_match(type="STATUSTEXT", blocking=True, timeout=0.05)
        if m is not None:
            progress.status(m.text)


def wait_heartbeat_where(
    master: Any,
    ok: Callable[[Any], bool],
    limit_s: float,
    what: str,
    progress: Progress,
    between: Callable[[], None] | None = None,
) -> Any:
    """The first HEARTBEAT of the vehicle (component 1) that satisfies ``ok``."""
    end = time.monotonic() + limit_s
    last = None
    while time.monotonic() < end:
        if between is not None:
            between()
        m = master.recv_match(type=["HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=0.05)
        if m is None:
            continue
        if m.get_type() == "STATUSTEXT":
            progress.status(m.text)
            continue
        if m.get_srcSystem() != master.target_system or m.get_srcComponent() != 1:
            continue
        last = m
        if ok(m):
            return m
    shown = describe(last) if last is not None else "no HEARTBEAT"
    raise Stop(f"HEARTBEAT never showed {what} within {limit_s:g} s (last: {shown})")


class Steps:
    """Steps that all run; a failed one is remembered, the result names the first."""

    def __init__(self, progress: Progress) -> None:
        self.progress = progress
        self.failures: list[tuple[str, str]] = []

    def __call__(self, name: str, body: Callable[[], None]) -> bool:
        self.progress(name)
        try:
            body()
        except Stop as exc:
            self.failures.append((name, str(exc)))
            return False
        return True

    def finish(self) -> None:
        if self.failures:
            (step, why), rest = self.failures[0], self.failures[1:]
            also = "; ".join(f"{s}: {w}" for s, w in rest)
            raise Stop(why + (f"; also {also}" if also else ""), step)
