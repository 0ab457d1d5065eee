"""`quadmrac sim` and the `quadmrac faults` proxy over streams (TCP, a serial line): the
relay between a stream and a loopback UDP port (common/stream_relay.py), and `quadmrac
fly` flown against them. Real sockets on 127.0.0.1 and real pty pairs, no mocks."""

from __future__ import annotations

import asyncio
import json
import os
import select
import socket
import subprocess
import sys
import threading
import time
import tty
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from quadmrac_offboard.common.codec import MavCodec
from quadmrac_offboard.common.links import LinkSpec, parse_link
from quadmrac_offboard.common.stream_relay import StreamRelay
from quadmrac_offboard.common.transports import MAX_BACKLOG, SerialTransport
from quadmrac_offboard.common.udp import free_udp_port
from tests.test_links import _fly


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def _service(tmp: Path, name: str, *args: str) -> Iterator[Path]:
    """`quadmrac ARGS` as a process, until its banner says it serves; yields its report
    path, stopped (SIGTERM, exit 0) on the way out."""
    err = tmp / f"{name}.err"
    report = tmp / f"{name}.json"
    with err.open("w") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "quadmrac_offboard.cli", *args, "--report", str(report)],
            stderr=fh,
            text=True,
        )
    try:
        end = time.monotonic() + 60
        while "Ctrl-C to stop" not in err.read_text():
            assert proc.poll() is None, err.read_text()
            assert time.monotonic() < end, err.read_text()
            time.sleep(0.1)
        yield report
    finally:
        proc.terminate()
        proc.wait(timeout=20)
    assert proc.returncode == 0, err.read_text()


def _banner(tmp: Path, name: str) -> str:
    return next(x for x in (tmp / f"{name}.err").read_text().splitlines() if "Ctrl-C" in x)


def test_fly_against_the_sim_listening_on_tcp(tmp_path: Path) -> None:
    port = _free_tcp_port()
    bind = f"tcpin:127.0.0.1:{port}"
    with _service(
        tmp_path, "sim", "sim", "--bind", bind, "--gcs", "none", "--config", "demo"
    ) as rep:
        assert f"listening on {bind}" in _banner(tmp_path, "sim")
        s = _fly(tmp_path, f"tcp://127.0.0.1:{port}")
    assert s["phase"] == "DONE" and s["samples"] > 600
    stream = json.loads(rep.read_text())["links"]["onboard"]["stream"]
    assert stream["link"] == bind and stream["frames_to_udp"] > 600
    assert stream["strangers"] == stream["dropped_to_udp"] == stream["dropped_to_stream"] == 0
    assert stream["transport"]["connects"] == 1 and stream["transport"]["dropped_writes"] == 0


def test_the_sim_connects_out_to_fly_listening_on_tcp(tmp_path: Path) -> None:
    """`sim --bind tcp:` (the vehicle calls the controller, as a router's TCP client does)
    against `fly --connect tcpin:`, in lockstep; the vehicle starts first and waits."""
    port = _free_tcp_port()
    bind = f"tcp:127.0.0.1:{port}"
    args = ("sim", "--bind", bind, "--gcs", "none", "--config", "demo", "--clock", "lockstep")
    with _service(tmp_path, "sim", *args) as rep:
        assert f"calling {bind} (not up yet: retrying)" in _banner(tmp_path, "sim")
        s = _fly(tmp_path, f"tcpin:127.0.0.1:{port}")
    assert s["phase"] == "DONE" and s["samples"] > 600
    link = s["link"]
    assert isinstance(link, dict) and link["stream"]["connects"] == 1
    stream = json.loads(rep.read_text())["links"]["onboard"]["stream"]
    assert stream["link"] == bind and stream["frames_to_udp"] > 600
    # its boot heartbeats went nowhere while fly was not up: dropped and counted
    t = stream["transport"]
    assert t["connects"] == 1 and t["reconnects"] == 0 and t["offline_writes"] > 0


def _pty() -> tuple[int, int]:
    master, slave = os.openpty()
    tty.setraw(slave)
    return master, slave


def _bridge(a: int, b: int, stop: threading.Event) -> None:
    """A null-modem cable between two pty masters: what one end's program writes, the
    other end's program reads."""
    while not stop.is_set():
        r, _, _ = select.select([a, b], [], [], 0.1)
        for x in r:
            try:
                data = os.read(x, 65536)
            except OSError:
                return
            os.write(b if x == a else a, data)


@contextmanager
def _null_modem() -> Iterator[tuple[str, str]]:
    """Two serial ports (pty slaves) joined by a null-modem cable: their device paths."""
    (ma, sa), (mb, sb) = _pty(), _pty()
    stop = threading.Event()
    th = threading.Thread(target=_bridge, args=(ma, mb, stop), daemon=True)
    th.start()
    try:
        yield os.ttyname(sa), os.ttyname(sb)
    finally:
        stop.set()
        th.join(timeout=5)
        for fd in (ma, sa, mb, sb):
            os.close(fd)


def test_fly_against_the_sim_on_a_serial_line(tmp_path: Path) -> None:
    with _null_modem() as (vehicle, other):
        bind = f"serial://{vehicle}:921600"  # MAVSDK style on the vehicle's side
        with _service(tmp_path, "sim", "sim", "--bind", bind, "--gcs", "none", "--config", "demo"):
            assert f"on {bind}" in _banner(tmp_path, "sim")
            s = _fly(tmp_path, f"{other},921600")  # pymavlink style on the other
    assert s["phase"] == "DONE" and s["samples"] > 600


def test_fly_through_the_fault_proxy_on_a_serial_line(tmp_path: Path) -> None:
    """vehicle (sim on a pty) = null modem = proxy (--listen the other pty) -> UDP -> fly:
    the proxy's serial side, in lockstep."""
    ctl = free_udp_port()
    with _null_modem() as (vehicle, other):
        sim_args: tuple[str, ...] = ("sim", "--bind", f"{vehicle},921600", "--gcs", "none")
        sim_args += ("--config", "demo", "--clock", "lockstep")
        line = f"serial://{other}:921600"
        proxy_args: tuple[str, ...] = ("faults", "--profile", "clean", "--listen", line)
        proxy_args += ("--controller", f"127.0.0.1:{ctl}")
        with _service(tmp_path, "sim", *sim_args), _service(tmp_path, "proxy", *proxy_args) as rep:
            assert f"vehicle side on {line}" in _banner(tmp_path, "proxy")
            s = _fly(tmp_path, f"udpin:127.0.0.1:{ctl}")
    assert s["phase"] == "DONE" and s["samples"] > 600
    doc = json.loads(rep.read_text())
    assert set(doc["streams"]) == {"--listen"}
    serial, down, up = doc["streams"]["--listen"], doc["down"], doc["up"]
    assert serial["transport"]["kind"] == "serial" and serial["junk_bytes"] == 0
    # one datagram a frame, every one delivered (clean), but for those still on their way
    assert 0 <= serial["frames_to_udp"] - down["offered"] <= 20 and down["offered"] > 600
    assert down["delivered"] == down["offered"] and up["delivered"] == up["offered"]
    assert 0 <= up["offered"] - serial["datagrams_to_stream"] <= 20 and up["offered"] > 300
    assert serial["dropped_to_stream"] == serial["transport"]["offline_writes"] == 0


def test_fly_through_the_fault_proxy_with_stream_sides(tmp_path: Path) -> None:
    """vehicle (sim, TCP listener) <- tcp: proxy (loss) tcpin: <- fly (tcp): the proxy's
    fault pipes see one datagram per frame, both sides streams."""
    vport, cport = _free_tcp_port(), _free_tcp_port()
    profile = tmp_path / "loss.toml"
    profile.write_text('description = "5 % loss"\nseed = 3\n\n[link]\nloss = 0.05\n')
    sim_args = ("sim", "--bind", f"tcpin:127.0.0.1:{vport}", "--gcs", "none", "--config", "demo")
    proxy_args: tuple[str, ...] = (
        "faults",
        "--profile",
        str(profile),
        "--listen",
        f"tcp:127.0.0.1:{vport}",
    )
    proxy_args += ("--controller", f"tcpin:127.0.0.1:{cport}")
    with _service(tmp_path, "sim", *sim_args), _service(tmp_path, "proxy", *proxy_args) as rep:
        banner = _banner(tmp_path, "proxy")
        assert f"connected to tcp:127.0.0.1:{vport}" in banner
        assert f"listening on tcpin:127.0.0.1:{cport}" in banner
        s = _fly(tmp_path, f"tcp:127.0.0.1:{cport}")
    assert s["phase"] == "DONE" and s["samples"] > 500
    doc = json.loads(rep.read_text())
    vehicle, controller = doc["streams"]["--listen"], doc["streams"]["--controller"]
    down, up = doc["down"], doc["up"]
    # one datagram a frame: what the relays sent is what the pipes were offered, but for
    # the few still on their way when the proxy stopped (a CI run saw 4 of 7417)
    assert 0 <= vehicle["frames_to_udp"] - down["offered"] <= 20 and down["offered"] > 600
    assert 0 <= controller["frames_to_udp"] - up["offered"] <= 20 and up["offered"] > 300
    for pipe in (down, up):
        assert 0.02 < 1 - pipe["delivered"] / pipe["offered"] < 0.09


def test_the_relay_sends_a_datagram_per_frame_and_takes_the_next_client() -> None:
    c = MavCodec(1, 1)
    frames = [c.pack(c.mav.attitude_encode(i, 0.1, 0.2, 0.3, 0, 0, 0)) for i in range(10)]

    async def main() -> tuple[list[bytes], list[bytes], dict[str, Any]]:
        core = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the UDP core's socket
        core.bind(("127.0.0.1", 0))
        core.setblocking(False)
        relay = StreamRelay(parse_link(f"tcpin:127.0.0.1:{_free_tcp_port()}"))
        at = await relay.bind()
        await relay.connect(core.getsockname())
        port = relay.stream.local[1]
        loop = asyncio.get_running_loop()
        got: list[bytes] = []
        back: list[bytes] = []
        for n in range(2):  # the second client is served once the first has gone
            r, w = await asyncio.open_connection("127.0.0.1", port)
            stream = b"\x00\x01junk" + b"".join(frames)
            for k in range(0, len(stream), 7):  # every frame split across writes
                w.write(stream[k : k + 7])
                await w.drain()
            await asyncio.sleep(0.1)
            while True:
                try:
                    data, _ = core.recvfrom(65535)
                except BlockingIOError:
                    break
                got.append(data)
            core.sendto(b"reply %d" % n, at)
            stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            stranger.sendto(b"not the core", at)
            stranger.close()
            back.append(await asyncio.wait_for(r.read(100), 5))
            w.close()
            await loop.run_in_executor(None, time.sleep, 0.1)
        rep = relay.report()
        relay.close()
        core.close()
        return got, back, rep

    got, back, rep = asyncio.run(main())
    assert got == frames + frames
    assert back == [b"reply 0", b"reply 1"]
    assert rep["junk_bytes"] == 12 and rep["strangers"] == 2


def test_a_serial_line_that_is_not_read_holds_a_bounded_backlog() -> None:
    """Nobody reads the pty: writes never block the loop, at most MAX_BACKLOG bytes wait,
    and what is dropped is dropped whole (what finally arrives is whole frames)."""
    master, slave = _pty()
    c = MavCodec(1, 1)
    frames = [c.pack(c.mav.statustext_encode(6, b"x" * 50)) for _ in range(3000)]

    async def main() -> tuple[int, int]:
        port = SerialTransport(parse_link(os.ttyname(slave), "--bind"))
        await port.open(lambda d, a: None)
        for f in frames:
            port.send(f)
            assert port.pending() <= MAX_BACKLOG
        most = port.pending()
        dropped = port.dropped
        got = b""
        end = time.monotonic() + 5
        while len(got) < 1 or port.pending():  # now read: the backlog drains
            assert time.monotonic() < end
            while select.select([master], [], [], 0)[0]:
                got += os.read(master, 65536)
            await asyncio.sleep(0.01)
        while select.select([master], [], [], 0.05)[0]:
            got += os.read(master, 65536)
        port.close()
        rx = MavCodec(255, 190)
        n = len(rx.feed(got))
        assert rx.rejects["bad CRC"] == 0 and n * len(frames[0]) == len(got)
        return most, dropped

    try:
        most, dropped = asyncio.run(main())
    finally:
        os.close(master)
        os.close(slave)
    assert 0 < most <= MAX_BACKLOG and dropped > 0


def test_the_cli_takes_udp_strings_and_streams() -> None:
    from quadmrac_offboard.cli.checks import UsageError
    from quadmrac_offboard.cli.commands import _udp_addr, _udp_or_stream

    assert _udp_or_stream("udp://:14540", "--listen") == ("0.0.0.0", 14540)
    assert _udp_or_stream("udpout:127.0.0.1:14541", "--controller") == ("127.0.0.1", 14541)
    assert _udp_or_stream("127.0.0.1:14541", "--controller") == ("127.0.0.1", 14541)
    spec = _udp_or_stream("tcp:127.0.0.1:5760", "--listen")
    assert isinstance(spec, LinkSpec) and (spec.kind, spec.port) == ("tcp", 5760)
    spec = _udp_or_stream("/dev/ttyACM0,921600", "--bind")
    assert isinstance(spec, LinkSpec) and (spec.device, spec.baud) == ("/dev/ttyACM0", 921600)
    with pytest.raises(UsageError, match=r"--gcs tcp:127\.0\.0\.1:5760: expected a UDP"):
        _udp_addr("tcp:127.0.0.1:5760", "--gcs", "the ground-station link is UDP")


def _refused(*args: str) -> str:
    p = subprocess.run(
        [sys.executable, "-m", "quadmrac_offboard.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )
    err = p.stderr.strip()
    assert p.returncode == 2 and len(err.splitlines()) == 1, p.stderr
    return err


def test_bad_stream_sides_are_one_line_naming_the_flag(tmp_path: Path) -> None:
    err = _refused("sim", "--bind", "/dev/no_such_tty,57600", "--gcs", "none", "--duration", "1")
    assert "--bind /dev/no_such_tty,57600: cannot open /dev/no_such_tty: No such file" in err
    err = _refused("sim", "--bind", "tcpin:127.0.0.1:5760", "--remote", "127.0.0.1:14540")
    assert "--remote" in err and "leave --remote out" in err
    # a TCP peer not up yet is waited for (tests/test_stream_reconnect.py); a name that
    # does not resolve is a mistake, said at once
    err = _refused("faults", "--profile", "clean", "--listen", "tcp:no-such-host.invalid:5760")
    assert "--listen: unknown host 'no-such-host.invalid'" in err
    err = _refused("sim", "--bind", "tcp:no-such-host.invalid:5760", "--gcs", "none")
    assert "--bind: unknown host 'no-such-host.invalid'" in err
    err = _refused(
        "faults",
        "--profile",
        "clean",
        "--controller",
        "tcpin:127.0.0.1:1",
        "--controller-side",
        "127.0.0.1:0",
    )
    assert "leave --controller-side out" in err


def test_schedule_emits_as_a_pass_over_every_stream_would() -> None:
    """StreamSchedule.due keeps its active streams in a list; against the plain definition
    (every known stream in emission order, due when its instant has come), with rates
    changed, switched off and on at random instants."""
    import random

    from sim_bridge import telemetry as tm
    from sim_bridge.streams import StreamSchedule

    rng = random.Random(3)
    mids = [tm.HEARTBEAT, *tm.EMIT_ORDER]
    rates = {m: rng.choice([0.0, 1.0, 4.0, 50.0, 250.0, 1000.0]) for m in mids}
    sched = StreamSchedule(rates, 0.001)
    intervals: dict[int, int] = {}
    next_due: dict[int, int] = {}

    def ref_set(mid: int, hz: float, steps: int) -> None:
        if hz <= 0:
            intervals[mid] = 0
            return
        n = max(1, round(1.0 / (min(hz, 1000.0) * 0.001)))
        intervals[mid] = n
        next_due[mid] = (steps // n + 1) * n if mid in next_due else 0

    for m, hz in rates.items():
        ref_set(m, hz, 0)
    emitted = 0
    for step in range(20_000):
        if rng.random() < 0.002:
            m, hz = rng.choice(mids), rng.choice([0.0, 2.0, 100.0, 333.0])
            sched.set_rate(m, hz, step)
            ref_set(m, hz, step)
        want = []
        for m in mids:
            n = intervals.get(m)
            if n and next_due.get(m, 0) <= step:
                want.append(m)
                next_due[m] = (step // n + 1) * n
        got = sched.due(step)
        assert got == want, step
        emitted += len(got)
    assert emitted > 20_000  # the check saw streams, not silence
