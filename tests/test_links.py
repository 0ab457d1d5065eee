"""Connection strings of both styles, and fly over TCP and over a serial line (a pty
pair) to the simulator, through a relay onto its UDP port: real sockets, a real pty."""

from __future__ import annotations

import json
import os
import select
import socket
import subprocess
import sys
import threading
import tty
from pathlib import Path
from typing import Any

import pytest

from quadmrac_offboard.common.codec import MavCodec
from quadmrac_offboard.common.links import LinkSpec, parse_link
from quadmrac_offboard.common.transports import StreamFrames
from tests.sim_process import SimProcess


@pytest.mark.parametrize(
    ("text", "want"),
    [
        ("udpin:0.0.0.0:14540", LinkSpec("udpin", "0.0.0.0", 14540)),
        ("udp:127.0.0.1:14540", LinkSpec("udpin", "127.0.0.1", 14540)),
        ("udpout:10.0.0.2:14580", LinkSpec("udpout", "10.0.0.2", 14580)),
        ("tcp:127.0.0.1:5760", LinkSpec("tcp", "127.0.0.1", 5760)),
        ("tcpin:0.0.0.0:5760", LinkSpec("tcpin", "0.0.0.0", 5760)),
        ("/dev/ttyACM0,921600", LinkSpec("serial", device="/dev/ttyACM0", baud=921600)),
        ("/dev/ttyUSB1", LinkSpec("serial", device="/dev/ttyUSB1", baud=57600)),
        ("udpin://0.0.0.0:14540", LinkSpec("udpin", "0.0.0.0", 14540)),
        ("udp://:14540", LinkSpec("udpin", "0.0.0.0", 14540)),
        ("udpout://127.0.0.1:14580", LinkSpec("udpout", "127.0.0.1", 14580)),
        ("tcp://127.0.0.1:5760", LinkSpec("tcp", "127.0.0.1", 5760)),
        ("serial:///dev/ttyACM0:57600", LinkSpec("serial", device="/dev/ttyACM0", baud=57600)),
        ("serial:///dev/ttyS0", LinkSpec("serial", device="/dev/ttyS0", baud=57600)),
    ],
)
def test_both_styles_parse(text: str, want: LinkSpec) -> None:
    got = parse_link(text)
    assert (got.kind, got.host, got.port, got.device, got.baud) == (
        want.kind,
        want.host,
        want.port,
        want.device,
        want.baud,
    )


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("udpout://:14540", "needs a host"),
        ("tcp:127.0.0.1", "no port"),
        ("udp://:0", "port"),
        ("bluetooth:x:1", "not a connection string"),
        ("/dev/ttyX,fast", "baud"),
    ],
)
def test_bad_strings_say_why(text: str, why: str) -> None:
    with pytest.raises(ValueError, match=why):
        parse_link(text, "--connect")


def test_a_stream_is_cut_at_frame_boundaries() -> None:
    c = MavCodec(1, 1)
    frames = [c.pack(c.mav.attitude_encode(i, 0.1, 0.2, 0.3, 0, 0, 0)) for i in range(20)]
    stream = b"\x00junk" + b"".join(frames)
    rx = MavCodec(255, 190)
    cutter = StreamFrames()
    got = []
    for k in range(0, len(stream), 7):  # 7-byte reads split every frame somewhere
        got += rx.feed(cutter.push(stream[k : k + 7]))
    assert [f.msg.time_boot_ms for f in got] == list(range(20))
    assert rx.rejects["truncated frame"] == 0


def _pump(
    a: socket.socket | int, b: socket.socket, b_to: tuple[str, int], stop: threading.Event
) -> None:
    """Bytes between a stream end (a connected socket or a pty fd) and the vehicle's UDP
    socket ``b`` (the vehicle sends there; its address is ``b_to``)."""
    while not stop.is_set():
        fds = [a, b]
        r, _, _ = select.select(fds, [], [], 0.1)
        for x in r:
            if x is b:
                data, _ = b.recvfrom(65535)
                try:
                    if isinstance(a, int):
                        os.write(a, data)
                    else:
                        a.sendall(data)
                except (ConnectionResetError, BrokenPipeError):
                    return  # the controller has gone (its flight ended): so has the stream
            else:
                data = os.read(a, 65535) if isinstance(a, int) else a.recv(65535)
                if not data:
                    return
                b.sendto(data, b_to)


def _fly(tmp: Path, connect: str) -> dict[str, Any]:
    summary = tmp / "s.json"
    p = subprocess.run(
        [sys.executable, "-m", "quadmrac_offboard.cli", "fly", "--connect", connect]
        + ["--config", "demo", "--duration", "3", "--summary", str(summary)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    return dict(json.loads(summary.read_text()))


def test_fly_over_tcp(tmp_path: Path) -> None:
    sim = SimProcess(tmp_path, "--config", "demo")
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", sim.client_port))  # where the vehicle sends, as PX4's 14540
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    stop = threading.Event()

    def serve() -> None:
        conn, _ = srv.accept()
        _pump(conn, udp, ("127.0.0.1", sim.port), stop)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        s = _fly(tmp_path, f"tcp:127.0.0.1:{srv.getsockname()[1]}")
    finally:
        stop.set()
        th.join(timeout=5)
        sim.stop()
        udp.close()
        srv.close()
    assert s["phase"] == "DONE" and s["samples"] > 600


def test_fly_over_a_serial_line(tmp_path: Path) -> None:
    sim = SimProcess(tmp_path, "--config", "demo")
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", sim.client_port))
    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()
    th = threading.Thread(target=_pump, args=(master, udp, ("127.0.0.1", sim.port), stop))
    th.daemon = True
    th.start()
    try:
        s = _fly(tmp_path, f"{os.ttyname(slave)},921600")
    finally:
        stop.set()
        th.join(timeout=5)
        sim.stop()
        udp.close()
        os.close(master)
        os.close(slave)
    assert s["phase"] == "DONE" and s["samples"] > 600


def test_replay_streams_a_log_over_tcp(tmp_path: Path) -> None:
    """`replay --stream --connect tcp:...`: every frame of the recorded vehicle arrives."""
    from quadmrac_offboard.cli import main
    from quadmrac_offboard.logs.tlog_reader import read_tlog

    out = tmp_path / "flight"
    assert main(["demo", "--out", str(out), "--duration", "2", "-q", "--no-compare"]) == 0
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    got = bytearray()

    def serve() -> None:
        conn, _ = srv.accept()
        while data := conn.recv(65536):
            got.extend(data)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    tlog = str(out / "vehicle.tlog")
    port = srv.getsockname()[1]
    rc = main(["replay", tlog, "--stream", "--connect", f"tcp:127.0.0.1:{port}", "--speed", "20"])
    th.join(timeout=10)
    srv.close()
    assert rc == 0
    buf, recs, _ = read_tlog(tlog)
    mine = b"".join(buf[r.start : r.end] for r in recs if (r.sysid, r.compid) == (1, 1))
    assert bytes(got) == mine
