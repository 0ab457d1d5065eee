"""What every acceptance client shares: the command line, the step log, the one-line result,
the MAVSDK connection as the 4.x binding does it, and a passive observer of the vehicle.

Output contract (``run_all`` relies on it): each step the program reaches is printed as it
starts; the last line on stdout is either ``COMPLETED: ...`` (exit 0) or
``STOPPED at "<step>": <why>`` (exit 1 a refusal or failed check, 2 a timeout, 3 a crash).
MAVSDK's own log goes to stderr.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import sys
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any, NoReturn, TypeVar

T = TypeVar("T")

EXIT_OK, EXIT_FAILED, EXIT_TIMEOUT, EXIT_CRASH = 0, 1, 2, 3
# PX4 SITL reports a global position and home a few seconds after boot (GPS fix, EKF
# alignment); a program still waiting for them after this long will not get them.
HEALTH_WAIT_S = 30.0


class Stop(Exception):
    """The program cannot go on; the message says why. ``step`` names the step that failed
    when the program has printed further steps since (an example's clean-up after a failed
    call)."""

    def __init__(self, why: str, step: str | None = None) -> None:
        super().__init__(why)
        self.step = step


@dataclass
class Progress:
    """The step a program has reached, and what its current wait last saw."""

    step: str = "start"
    note: str = ""
    status_texts: list[str] = field(default_factory=list)
    t0: float = field(default_factory=time.monotonic)
    texts_at: dict[str, int] = field(default_factory=dict)  # step -> first STATUSTEXT index

    def __call__(self, text: str) -> None:
        print(text, flush=True)
        self.step = text
        self.note = ""
        self.texts_at.setdefault(text, len(self.status_texts))

    def status(self, text: str) -> None:
        """A STATUSTEXT from the vehicle: printed, and kept for the result line."""
        print(f"Status: {text}", flush=True)
        self.status_texts.append(text)

    def stopped(self, why: str, step: str | None = None) -> str:
        """The result line: the step, why, what the wait last saw, and the STATUSTEXTs the
        vehicle sent since that step began (at most three)."""
        step = step or self.step
        extra = f"; last seen: {self.note}" if self.note else ""
        texts = self.status_texts[self.texts_at.get(step, len(self.status_texts)) :][:3]
        said = "; STATUSTEXT " + " | ".join(f'"{t}"' for t in texts) if texts else ""
        return f'STOPPED at "{step}": {why}{extra}{said}'


def parser(doc: str | None, timeout_s: float) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=(doc or "").strip().splitlines()[0])
    p.add_argument(
        "--url",
        required=True,
        help="where the vehicle talks to us, e.g. udpin://127.0.0.1:14540 (MAVSDK form; the "
        "pymavlink and MAVProxy programs accept the same and convert it)",
    )
    p.add_argument("--timeout", type=float, default=timeout_s, help="give up after S seconds")
    p.add_argument(
        "--no-health-gate",
        action="store_true",
        help="diagnostic, NOT the example's logic: replace the wait for a global position "
        "and home by a 5 s pause, to see what would stop the program next",
    )
    return p


def host_port(url: str) -> tuple[str, int]:
    """``udpin://127.0.0.1:14540`` → ("127.0.0.1", 14540)."""
    scheme, _, rest = url.partition("://")
    if scheme != "udpin" or ":" not in rest:
        raise SystemExit(f"--url: expected udpin://HOST:PORT, got {url!r}")
    host, _, port = rest.rpartition(":")
    return host, int(port)


def _finish(code: int, line: str) -> NoReturn:
    """Print the result line and leave at once: a MAVSDK call still blocked in an executor
    thread, or its native threads, must not hold the exit (nor print after the line)."""
    sys.stderr.flush()
    print(line, flush=True)
    os._exit(code)


def _classify(progress: Progress, exc: BaseException, timeout_s: float) -> tuple[int, str]:
    if isinstance(exc, Stop):
        return EXIT_FAILED, progress.stopped(str(exc), exc.step)
    if isinstance(exc, TimeoutError):
        return EXIT_TIMEOUT, progress.stopped(f"timed out (--timeout {timeout_s:g} s)")
    try:
        from mavsdk import MavsdkError
    except ImportError:  # pragma: no cover - the pymavlink programs do not need it
        MavsdkError = ()
    if isinstance(exc, MavsdkError):
        return EXIT_FAILED, progress.stopped(mavsdk_error(exc))
    return EXIT_CRASH, progress.stopped(f"crashed: {type(exc).__name__}: {exc}")


def mavsdk_error(exc: BaseException) -> str:
    """``ActionError COMMAND_DENIED from arm()`` (the plugin errors carry result and origin;
    their str() repeats the call's arguments as object reprs)."""
    result, origin = getattr(exc, "result", None), getattr(exc, "origin", None)
    if result is None or origin is None:
        return f"{type(exc).__name__}: {exc}"
    return f"{type(exc).__name__} {getattr(result, 'name', result)} from {origin}"


def main_async(
    prog: Callable[[argparse.Namespace, Progress], Awaitable[str]],
    doc: str | None,
    timeout_s: float,
) -> NoReturn:
    """Run an asyncio program under ``--timeout``; its return value is the COMPLETED note."""
    args = parser(doc, timeout_s).parse_args()
    progress = Progress()

    async def guarded() -> tuple[int, str]:
        try:
            note = await asyncio.wait_for(prog(args, progress), args.timeout)
        except BaseException as exc:  # every way out becomes one line
            if isinstance(exc, KeyboardInterrupt):
                raise
            return _classify(progress, exc, args.timeout)
        return EXIT_OK, f"COMPLETED: {note}"

    # Not asyncio.run: its shutdown waits for executor threads still blocked in MAVSDK.
    loop = asyncio.new_event_loop()
    code, line = loop.run_until_complete(guarded())
    _finish(code, line)


def main_sync(
    prog: Callable[[argparse.Namespace, Progress], str],
    doc: str | None,
    timeout_s: float,
    cleanup: Callable[[], None] | None = None,
) -> NoReturn:
    """Run a blocking program in a thread under ``--timeout``; ``cleanup`` (end child
    processes) runs before the exit whatever happened."""
    args = parser(doc, timeout_s).parse_args()
    progress = Progress()
    out: list[tuple[int, str]] = []

    def body() -> None:
        try:
            out.append((EXIT_OK, f"COMPLETED: {prog(args, progress)}"))
        except BaseException as exc:
            out.append(_classify(progress, exc, args.timeout))

    th = threading.Thread(target=body, daemon=True)
    th.start()
    th.join(args.timeout)
    if cleanup is not None:
        cleanup()
    if not out:
        _finish(EXIT_TIMEOUT, progress.stopped(f"timed out (--timeout {args.timeout:g} s)"))
    _finish(*out[0])


# ---------------------------------------------------------------------- MAVSDK helpers
def mavsdk_logs_to_stderr() -> None:
    """MAVSDK's native log (it prints to stdout by default) to stderr, prefixed."""
    from mavsdk import log_subscribe

    def handler(level: Any, msg: str, file: str | None, line: int) -> bool:
        print(f"[mavsdk {level.name.lower()}] {msg}", file=sys.stderr, flush=True)
        return True

    log_subscribe(handler)


async def connect(url: str, progress: Progress) -> tuple[Any, Any]:
    """PORTING: the gRPC API's ``drone = System(); await drone.connect(system_address=url)``
    and ``async for state in drone.core.connection_state(): if state.is_connected: break``.
    mavsdk 4.x has no mavsdk_server: a :class:`Mavsdk` instance (a ground station, as
    mavsdk_server was) owns the connection, and a ``System`` exists only once the autopilot
    has been heard, so the wait for the connection is ``first_autopilot`` followed by
    ``is_connected``. Returns (mavsdk, system); keep the first alive."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    mavsdk_logs_to_stderr()
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    mavsdk = Mavsdk(cfg)
    await mavsdk.add_any_connection(url)
    progress.note = "no autopilot heard yet"
    system = await mavsdk.first_autopilot(-1.0)  # negative: wait until the outer timeout
    if system is None:
        raise Stop("MAVSDK found no autopilot")
    while not await system.is_connected():
        progress.note = "autopilot seen, not connected"
        await asyncio.sleep(0.1)
    return mavsdk, system


async def wait_global_position(tel: Any, progress: Progress, skip: bool) -> None:
    """PORTING of the examples' health wait:
    ``async for health in drone.telemetry.health(): if health.is_global_position_ok and
    health.is_home_position_ok: break`` — in 4.x the stream is ``subscribe_health()``.
    Bounded by HEALTH_WAIT_S (acceptance: PX4 SITL passes it within seconds)."""
    if skip:
        progress.note = "health gate skipped (--no-health-gate, diagnostic)"
        print("   (diagnostic: health gate skipped; pausing 5 s)", flush=True)
        await asyncio.sleep(5.0)
        return

    async def scan() -> None:
        async for health in tel.subscribe_health():
            progress.note = health_text(health)
            if health.is_global_position_ok and health.is_home_position_ok:
                return

    try:
        await asyncio.wait_for(scan(), HEALTH_WAIT_S)
    except TimeoutError:
        raise Stop(
            f"health never had is_global_position_ok and is_home_position_ok in {HEALTH_WAIT_S:g} s"
        ) from None


def health_text(h: Any) -> str:
    flags = (
        ("gyro", "is_gyrometer_calibration_ok"),
        ("accel", "is_accelerometer_calibration_ok"),
        ("mag", "is_magnetometer_calibration_ok"),
        ("local", "is_local_position_ok"),
        ("global", "is_global_position_ok"),
        ("home", "is_home_position_ok"),
        ("armable", "is_armable"),
    )
    return "health " + " ".join(f"{k}={int(bool(getattr(h, a)))}" for k, a in flags)


async def first(gen: AsyncIterator[T], limit_s: float, what: str) -> T:
    """The next item of a MAVSDK stream, or Stop after ``limit_s``."""

    async def one() -> T:
        async for v in gen:
            return v
        raise Stop(f"{what}: stream ended")

    try:
        return await asyncio.wait_for(one(), limit_s)
    except TimeoutError:
        raise Stop(f"no {what} within {limit_s:g} s") from None


async def until(gen: AsyncIterator[T], ok: Callable[[T], bool], limit_s: float) -> T | None:
    """The first item of a MAVSDK stream that satisfies ``ok``; None after ``limit_s``."""

    async def scan() -> T | None:
        async for v in gen:
            if ok(v):
                return v
        return None

    try:
        return await asyncio.wait_for(scan(), limit_s)
    except TimeoutError:
        return None


class Watch:
    """Passive observations for the acceptance checks (NOT part of the examples' logic):
    flight modes seen, altitude, local position, heading, armed state, STATUSTEXTs."""

    def __init__(self, tel: Any, progress: Progress) -> None:
        self.tel = tel
        self.progress = progress
        self.modes: list[str] = []
        self.rel_alt = math.nan
        self.max_rel_alt = -math.inf
        self.lat = math.nan
        self.lon = math.nan
        self.abs_alt = math.nan
        self.ned: tuple[float, float, float] | None = None
        self.ned_track: list[tuple[float, float, float]] = []
        self.yaws: list[float] = []
        self.armed: bool | None = None
        self.was_armed = False
        self.in_air = False
        self.was_in_air = False
        self.tasks: list[asyncio.Task[None]] = []

    def start(self, status_text: bool = True) -> Watch:
        feeds: list[tuple[Any, Callable[[Any], None]]] = [
            (self.tel.subscribe_flight_mode(), self._mode),
            (self.tel.subscribe_position(), self._position),
            (self.tel.subscribe_position_velocity_ned(), self._ned),
            (self.tel.subscribe_attitude_euler(), self._yaw),
            (self.tel.subscribe_armed(), self._armed),
            (self.tel.subscribe_in_air(), self._in_air),
        ]
        if status_text:
            feeds.append((self.tel.subscribe_status_text(), self._text))
        for gen, fn in feeds:
            self.tasks.append(asyncio.ensure_future(self._pump(gen, fn)))
        return self

    @staticmethod
    async def _pump(gen: AsyncIterator[Any], fn: Callable[[Any], None]) -> None:
        async for v in gen:
            fn(v)

    def _mode(self, m: Any) -> None:
        name = getattr(m, "name", str(m))
        if not self.modes or self.modes[-1] != name:
            self.modes.append(name)

    def _position(self, p: Any) -> None:
        self.rel_alt = float(p.relative_altitude_m)
        self.lat, self.lon = float(p.latitude_deg), float(p.longitude_deg)
        self.abs_alt = float(p.absolute_altitude_m)
        if math.isfinite(self.rel_alt):
            self.max_rel_alt = max(self.max_rel_alt, self.rel_alt)

    def _ned(self, pv: Any) -> None:
        p = pv.position
        self.ned = (float(p.north_m), float(p.east_m), float(p.down_m))
        self.ned_track.append(self.ned)

    def max_horizontal_m(self) -> float:
        """The farthest the local position got horizontally from its first sample."""
        if not self.ned_track:
            return 0.0
        n0, e0, _ = self.ned_track[0]
        return max(math.hypot(n - n0, e - e0) for n, e, _ in self.ned_track)

    def closest_m(self, n: float, e: float, d: float) -> float:
        """The closest the local position came to NED point (n, e, d)."""
        return min((math.dist((n, e, d), p) for p in self.ned_track), default=math.inf)

    def _yaw(self, e: Any) -> None:
        self.yaws.append(float(e.yaw_deg))

    def _armed(self, a: bool) -> None:
        self.armed = bool(a)
        self.was_armed = self.was_armed or self.armed

    def _in_air(self, a: bool) -> None:
        self.in_air = bool(a)
        self.was_in_air = self.was_in_air or self.in_air

    def _text(self, s: Any) -> None:
        self.progress.status(f"{getattr(s.type, 'name', s.type)}: {s.text}")

    def summary(self) -> str:
        ned = "none" if self.ned is None else "({:.1f}, {:.1f}, {:.1f})".format(*self.ned)
        return (
            f"modes {'>'.join(self.modes) or 'none'}; max rel alt {self.max_rel_alt:.1f} m; "
            f"last NED {ned}; max horizontal {self.max_horizontal_m():.1f} m"
        )

    def yaw_span_deg(self) -> float:
        """How far the heading travelled (unwrapped), degrees."""
        total, prev = 0.0, None
        lo = hi = 0.0
        for y in self.yaws:
            if prev is not None:
                total += (y - prev + 180.0) % 360.0 - 180.0
                lo, hi = min(lo, total), max(hi, total)
            prev = y
        return hi - lo

    def check(self, ok: bool, why: str) -> None:
        """An acceptance check after the example's own steps: Stop with the observations."""
        if not ok:
            self.progress("Acceptance checks (not part of the example)")
            raise Stop(f"{why} ({self.summary()})")


def metres_between(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Horizontal distance on a local flat earth, metres."""
    n = math.radians(lat2 - lat1) * 6_371_000.0
    e = math.radians(lon2 - lon1) * 6_371_000.0 * math.cos(math.radians(lat1))
    return math.hypot(n, e)
