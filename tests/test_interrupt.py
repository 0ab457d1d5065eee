"""Ctrl-C and SIGTERM: `fly` says "interrupted", has the vehicle land (its ACK and the
heartbeat that shows it, bounded), writes the summary and trace of the partial flight and
exits 130; a second one exits at once; `demo` writes its partial outputs too."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from quadmrac_offboard.common.udp import free_udp_port
from tests.sim_process import SimProcess

CLI = [sys.executable, "-m", "quadmrac_offboard.cli"]


def _start_fly(tmp: Path, port: int) -> subprocess.Popen[str]:
    return subprocess.Popen(
        CLI
        + ["fly", "--connect", f"udpin:127.0.0.1:{port}", "--config", "demo"]
        + ["--duration", "30", "--summary", str(tmp / "s.json"), "--trace", str(tmp / "t.csv")],
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_flying(tmp: Path, proc: subprocess.Popen[str], sim: SimProcess) -> None:
    """Until the vehicle is armed in OFFBOARD (its tlog shows OFFBOARD armed heartbeats)."""
    from pymavlink import mavutil

    end = time.monotonic() + 60
    while time.monotonic() < end:
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        time.sleep(0.5)
        if not sim.tlog.exists():
            continue
        log = mavutil.mavlink_connection(str(sim.tlog))
        while (m := log.recv_match(type="HEARTBEAT")) is not None:
            if m.get_srcSystem() == 1 and m.custom_mode == 0x60000 and m.base_mode & 128:
                time.sleep(1.0)  # a second of flight
                return
    raise AssertionError("the flight never started")


def test_sigint_lands_writes_and_exits_130(tmp_path: Path) -> None:
    sim = SimProcess(tmp_path, "--config", "demo")
    fly = _start_fly(tmp_path, sim.client_port)
    try:
        _wait_flying(tmp_path, fly, sim)
        t0 = time.monotonic()
        fly.send_signal(signal.SIGINT)
        _, err = fly.communicate(timeout=30)
        took = time.monotonic() - t0
    finally:
        fly.kill()
        rep = sim.stop()
    assert fly.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert took < 5.0 + 2.0  # bounded by offboard.interrupt_wait_s
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["interrupted"] and s["hand_over"]["confirmed"] == "AUTO.LAND" and not s["error"]
    assert 0.5 < s["duration_s"] < 30 and s["samples"] > 100
    assert sum(1 for _ in (tmp_path / "t.csv").open()) == s["samples"] + 1
    assert rep["mode"] == "AUTO.LAND"  # the vehicle was left landing, not in OFFBOARD


def test_sigterm_does_the_same(tmp_path: Path) -> None:
    sim = SimProcess(tmp_path, "--config", "demo")
    fly = _start_fly(tmp_path, sim.client_port)
    try:
        _wait_flying(tmp_path, fly, sim)
        fly.send_signal(signal.SIGTERM)
        _, err = fly.communicate(timeout=30)
    finally:
        fly.kill()
        sim.stop()
    assert fly.returncode == 130 and "interrupted" in err
    assert json.loads((tmp_path / "s.json").read_text())["hand_over"]["confirmed"] == "AUTO.LAND"


def test_a_second_interrupt_exits_at_once(tmp_path: Path) -> None:
    """With no vehicle answering the LAND request the first interrupt would wait; the
    second one ends the process at once."""
    port = free_udp_port()
    fly = _start_fly(tmp_path, port)
    try:
        time.sleep(2.0)
        fly.send_signal(signal.SIGINT)
        time.sleep(0.3)
        t0 = time.monotonic()
        fly.send_signal(signal.SIGINT)
        fly.wait(timeout=10)
        took = time.monotonic() - t0
    finally:
        fly.kill()
    assert fly.returncode == 130 and took < 2.0


def test_demo_interrupted_writes_its_partial_outputs(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    demo = subprocess.Popen(
        CLI + ["demo", "--out", str(out), "--realtime", "--duration", "30"],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end and not (out / "controller.tlog").exists():
            time.sleep(0.2)
        time.sleep(5.0)  # into the flight
        demo.send_signal(signal.SIGINT)
        _, err = demo.communicate(timeout=60)
    finally:
        demo.kill()
    assert demo.returncode == 130, err
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] and s["samples"] > 100
    for name in ("trace.csv", "demo_tracking.png", "demo_theta_hat.png"):
        assert (out / name).stat().st_size > 0, name
