"""The controller on a hostile loopback: frames in the vehicle's name from another port
(a heartbeat saying it left OFFBOARD or disarmed, a future-dated ATTITUDE) and a flood of
junk on its port change nothing in the flight; the flight ends in order. Real processes,
real sockets (all on 127.0.0.1)."""

from __future__ import annotations

import contextlib
import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from quadmrac_offboard.common.codec import MavCodec
from tests.sim_process import SimProcess

CLI = [sys.executable, "-m", "quadmrac_offboard.cli"]


def _fly(tmp: Path, port: int, seconds: float) -> subprocess.Popen[str]:
    return subprocess.Popen(
        CLI
        + ["fly", "--connect", f"udpin:127.0.0.1:{port}", "--config", "fault_suite"]
        + ["--duration", str(seconds), "--summary", str(tmp / "s.json"), "-q"],
        stderr=subprocess.PIPE,
        text=True,
    )


def _forge_during(port: int, stop: threading.Event, sent: list[int], got: list[bytes]) -> None:
    """From a port of its own, every 0.2 s: the vehicle's ids (1/1) saying it is disarmed
    in POSCTL, and an ATTITUDE 1000 s in the future."""
    codec = MavCodec(1, 1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.2)
    while not stop.is_set():
        hb = codec.mav.heartbeat_encode(2, 12, 1, 3 << 16, 3, 3)  # POSCTL, disarmed
        att = codec.mav.attitude_encode(10_000_000, 0.5, 0.5, 0.0, 0.0, 0.0, 0.0)
        s.sendto(codec.pack(hb) + codec.pack(att), ("127.0.0.1", port))
        sent[0] += 2
        with contextlib.suppress(TimeoutError):
            got.append(s.recv(65535))  # anything sent to the forger's port
    s.close()


def test_frames_in_the_vehicles_name_from_elsewhere_change_nothing(tmp_path: Path) -> None:
    sim = SimProcess(tmp_path, "--config", "fault_suite")
    fly = _fly(tmp_path, sim.client_port, 8.0)
    stop, sent = threading.Event(), [0]
    got: list[bytes] = []
    th = threading.Thread(target=_forge_during, args=(sim.client_port, stop, sent, got))
    try:
        sim.wait_flying()
        th.start()
        _, err = fly.communicate(timeout=60)
    finally:
        stop.set()
        th.join(timeout=5)
        fly.kill()
        rep = sim.stop()
    assert fly.returncode == 0, err
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["error"] is None and s["hand_over"]["confirmed"] == "AUTO.LAND"
    assert abs(s["duration_s"] - 8.0) < 0.1  # the future-dated sample did not end it
    # every forged frame that arrived while it flew was counted and dropped (the forger
    # goes on for a moment after the flight)
    assert s["link"]["own_socket"] and s["link"]["impostor_frames"] >= 20
    assert not got  # nothing (no LAND, no setpoint) went to the forger
    assert rep["failsafes"] == []


def _flood(
    port: int, rate_hz: float, stop: threading.Event, sent: list[int], kinds: str = "junk"
) -> None:
    """From one port: junk, or junk, HEARTBEATs and COMMAND_LONGs (a disarm) in turn."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    c = MavCodec(77, 1)
    data = [b"\x13\x37" * 16]
    if kinds == "mixed":
        data += [
            c.pack(c.mav.heartbeat_encode(6, 8, 0, 0, 4)),
            c.pack(c.mav.command_long_encode(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)),
        ]
    batch = max(1, int(rate_hz / 1000))
    t_next = time.perf_counter()
    k = 0
    while not stop.is_set():
        for _ in range(batch):
            with contextlib.suppress(BlockingIOError):
                s.sendto(data[k % len(data)], ("127.0.0.1", port))
            k += 1
        sent[0] += batch
        t_next += 0.001
        d = t_next - time.perf_counter()
        if d > 0:
            time.sleep(d)
    s.close()


@pytest.mark.slow
@pytest.mark.parametrize("target", ["controller", "vehicle"])
def test_a_flood_costs_the_flight_nothing(tmp_path: Path, target: str) -> None:
    """20k datagrams/s from one port at the controller's or at the vehicle's port (on the
    vehicle: junk, HEARTBEATs and disarm COMMAND_LONGs): the flight keeps its samples and
    its tracking, and the flood is counted and shed."""

    def flight(rate_hz: float, where: Path) -> tuple[dict[str, Any], dict[str, Any], int]:
        where.mkdir()
        sim = SimProcess(where, "--config", "fault_suite")
        fly = _fly(where, sim.client_port, 10.0)
        stop, sent = threading.Event(), [0]
        port = sim.client_port if target == "controller" else sim.port
        kinds = "junk" if target == "controller" else "mixed"
        th = threading.Thread(target=_flood, args=(port, rate_hz, stop, sent, kinds))
        try:
            if rate_hz:
                sim.wait_flying()
                th.start()
            _, err = fly.communicate(timeout=90)
        finally:
            stop.set()
            if rate_hz:
                th.join(timeout=5)
            fly.kill()
            rep = sim.stop()
        assert fly.returncode == 0, err
        return json.loads((where / "s.json").read_text()), rep, sent[0]

    calm, _, _ = flight(0.0, tmp_path / "calm")
    flooded, rep, n = flight(20_000.0, tmp_path / "flood")
    assert n > 50_000  # the flood ran (about 7 s at up to 20k/s from one Python thread)
    assert flooded["error"] is None and flooded["samples"] >= 0.98 * calm["samples"]
    if target == "controller":
        others = flooded["link"]["others"]
        assert others["shed"] + others["flood_shed"] > 0 or flooded["link"]["rejected"]
    else:
        others = rep["links"]["onboard"]["others"]
        assert others["shed"] + others["flood_shed"] > 0
        assert rep["links"]["onboard"]["own_socket"]
        assert (
            rep["flights"] == 1 and not [e for e in rep["events"] if e["kind"] == "disarmed"][:-1]
        )
    for ax in ("roll", "pitch", "yaw"):
        assert flooded["axes"][ax]["e_rms"] < 1.5 * calm["axes"][ax]["e_rms"] + 0.002, ax
