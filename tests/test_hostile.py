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
    stop, sent, got = threading.Event(), [0], []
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


def _flood(port: int, rate_hz: float, stop: threading.Event, sent: list[int]) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    junk = b"\x13\x37" * 16
    batch = max(1, int(rate_hz / 1000))
    t_next = time.perf_counter()
    while not stop.is_set():
        for _ in range(batch):
            s.sendto(junk, ("127.0.0.1", port))
        sent[0] += batch
        t_next += 0.001
        d = t_next - time.perf_counter()
        if d > 0:
            time.sleep(d)
    s.close()


@pytest.mark.slow
def test_a_flood_on_the_controllers_port_costs_the_flight_nothing(tmp_path: Path) -> None:
    def flight(rate_hz: float, where: Path) -> tuple[dict[str, Any], int]:
        where.mkdir()
        sim = SimProcess(where, "--config", "fault_suite")
        fly = _fly(where, sim.client_port, 10.0)
        stop, sent = threading.Event(), [0]
        th = threading.Thread(target=_flood, args=(sim.client_port, rate_hz, stop, sent))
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
            sim.stop()
        assert fly.returncode == 0, err
        return json.loads((where / "s.json").read_text()), sent[0]

    calm, _ = flight(0.0, tmp_path / "calm")
    flooded, n = flight(20_000.0, tmp_path / "flood")
    assert n > 50_000  # the flood ran (about 7 s at up to 20k/s from one Python thread)
    assert flooded["error"] is None and flooded["samples"] >= 0.98 * calm["samples"]
    others = flooded["link"]["others"]
    assert others["shed"] + others["flood_shed"] > 0 or flooded["link"]["rejected"]
    for ax in ("roll", "pitch", "yaw"):
        assert flooded["axes"][ax]["e_rms"] < 1.5 * calm["axes"][ax]["e_rms"] + 0.002, ax
