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


def test_sigint_lands_writes_and_exits_130(tmp_path: Path) -> None:
    sim = SimProcess(tmp_path, "--config", "demo")
    fly = _start_fly(tmp_path, sim.client_port)
    try:
        sim.wait_flying()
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
        sim.wait_flying()
        fly.send_signal(signal.SIGTERM)
        _, err = fly.communicate(timeout=30)
    finally:
        fly.kill()
        sim.stop()
    assert fly.returncode == 130 and "interrupted" in err
    assert json.loads((tmp_path / "s.json").read_text())["hand_over"]["confirmed"] == "AUTO.LAND"


def test_a_second_interrupt_exits_at_once(tmp_path: Path) -> None:
    """The vehicle frozen (SIGSTOP) in flight: the first interrupt's LAND request gets no
    answer and would wait offboard.interrupt_wait_s; the second ends the process at once."""
    sim = SimProcess(tmp_path, "--config", "demo")
    fly = _start_fly(tmp_path, sim.client_port)
    try:
        sim.wait_flying()
        sim.proc.send_signal(signal.SIGSTOP)
        fly.send_signal(signal.SIGINT)
        time.sleep(1.0)
        assert fly.poll() is None  # still waiting for the frozen vehicle's answer
        t0 = time.monotonic()
        fly.send_signal(signal.SIGINT)
        _, err = fly.communicate(timeout=10)
        took = time.monotonic() - t0
    finally:
        fly.kill()
        sim.proc.send_signal(signal.SIGCONT)
        sim.kill()
    assert fly.returncode == 130 and took < 1.5, err
    assert "interrupted again" in err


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


def test_the_wall_clock_net_grows_with_the_flight() -> None:
    """The run's wall-clock limit is a net for a hung run, not a limit on flights: a
    fixed 600 s ended a 10-minute real-time flight at 9 minutes (measured with
    benchmarks/bench_demo.py --realtime --duration 600)."""
    from quadmrac_offboard.common.config import bundled_config_path, load_config
    from quadmrac_offboard.offboard.app import FlyApp

    cfg = load_config(bundled_config_path("px4.toml"))
    long = FlyApp(cfg, connect="udpin:127.0.0.1:14540", duration_s=3600.0, progress=False)
    assert long.wall_timeout_s >= 3 * 3600.0 + cfg.offboard.connect_timeout_s
    short = FlyApp(cfg, connect="udpin:127.0.0.1:14540", duration_s=5.0, progress=False)
    assert short.wall_timeout_s == 600.0
    given = FlyApp(cfg, connect="udpin:127.0.0.1:14540", wall_timeout_s=7.0, progress=False)
    assert given.wall_timeout_s == 7.0
