"""`quadmrac fly` against a vehicle it did not write: tests/foreign_vehicle.py, a PX4
v1.14-rule quadrotor built from MAVSDK's server plugins (no actuator path, OFFBOARD by
PX4's code rules, TEMPORARILY_REJECTED refusals), flown with fly's defaults, with
intervals it ignores, with a refused hand back, up for hours, and identifying as
ArduPilot. Real processes over real sockets; each flight lasts seconds of wall time."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from quadmrac_offboard.common.udp import free_udp_port

REPO = Path(__file__).resolve().parent.parent


class Foreign:
    def __init__(self, tmp: Path, *opts: str) -> None:
        self.bind, self.remote = free_udp_port(), free_udp_port()
        self.report = tmp / "vehicle.json"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tests.foreign_vehicle", "--bind-port", str(self.bind)]
            + ["--remote-port", str(self.remote), "--report", str(self.report), "--quiet"]
            + ["--duration", "60", *opts],
            cwd=REPO,
            stderr=subprocess.PIPE,
            text=True,
        )

    def stop(self) -> dict[str, Any]:
        self.proc.terminate()
        self.proc.communicate(timeout=30)
        return dict(json.loads(self.report.read_text()))


def fly(tmp: Path, v: Foreign, *args: str) -> tuple[subprocess.CompletedProcess[str], Any]:
    summary = tmp / "summary.json"
    p = subprocess.run(
        [sys.executable, "-m", "quadmrac_offboard.cli", "fly"]
        + ["--connect", f"udpin:127.0.0.1:{v.remote}", "--summary", str(summary), *args],
        capture_output=True,
        text=True,
        timeout=120,
    )
    doc = json.loads(summary.read_text()) if summary.exists() else None
    return p, doc


def no_low_thrust_in_air(rep: dict[str, Any]) -> None:
    lows = [e for e in rep["low_thrust_in_air"]["episodes"] if e["applied"]]
    assert not lows, lows


@pytest.mark.parametrize(
    ("opts", "rate"),
    [((), 250.0), (("--ignore-intervals", "--attitude-hz", "100"), 100.0)],
    ids=["defaults", "ignored-intervals"],
)
def test_defaults_fly_a_px4_1_14_and_the_summary_says_what_happened(
    tmp_path: Path, opts: tuple[str, ...], rate: float
) -> None:
    v = Foreign(tmp_path, *opts)
    try:
        p, s = fly(tmp_path, v, "--duration", "8")
    finally:
        rep = v.stop()
    assert p.returncode == 0, p.stderr
    assert s["output"] == "rates" and "PX4 1.14" in s["vehicle"]["autopilot"]
    # What happened, not what was configured: 8 s at the rate the vehicle streamed.
    assert abs(s["duration_s"] - 8.0) < 0.1, s["duration_s"]
    assert abs(s["control_rate_hz"] - rate) < 0.05 * rate, s["control_rate_hz"]
    assert s["requested_rate_hz"] == 250.0
    warned = any(e["kind"] == "telemetry_rate" for e in s["events"])
    assert warned == (rate != 250.0)
    assert s["telemetry"]["altitude"] == "LOCAL_POSITION_NED"
    assert s["hand_over"]["confirmed"] == "AUTO.LAND"
    assert rep["setpoints"].get("SET_ACTUATOR_CONTROL_TARGET", 0) == 0
    assert max(s["axes"][ax]["e_rms"] for ax in ("roll", "pitch", "yaw")) < 0.05
    no_low_thrust_in_air(rep)
    assert rep["touchdowns"] and rep["touchdowns"][-1]["vz_down_m_s"] < 1.0


def test_actuator_output_is_refused_on_px4_1_14(tmp_path: Path) -> None:
    v = Foreign(tmp_path)
    try:
        p, _ = fly(tmp_path, v, "--duration", "5", "--output", "actuator")
    finally:
        rep = v.stop()
    assert p.returncode == 1
    assert "removed SET_ACTUATOR_CONTROL_TARGET" in p.stderr and "--output rates" in p.stderr
    assert not rep["arming"] or not any(a["armed"] for a in rep["arming"])


def test_a_refused_hand_back_falls_back_and_never_drops_the_vehicle(tmp_path: Path) -> None:
    cfg = tmp_path / "handback.toml"
    cfg.write_text('extends = "px4.toml"\n[offboard]\nland_at_end = false\n')
    v = Foreign(tmp_path, "--refuse-posctl")
    try:
        p, s = fly(tmp_path, v, "--duration", "6", "--config", str(cfg))
    finally:
        rep = v.stop()
    assert p.returncode == 0, p.stderr
    h = s["hand_over"]
    assert h["refused"] and h["refused"][0].startswith("POSCTL") and h["confirmed"] == "AUTO.LOITER"
    modes = [m["mode"] for m in rep["mode_history"]]
    assert "HOLD" in modes[-1] or "LOITER" in modes[-1], modes
    no_low_thrust_in_air(rep)
    assert rep["altitude"]["final_m"] > 0.5  # holding, not falling


def test_a_vehicle_up_for_hours_gets_its_pre_stream(tmp_path: Path) -> None:
    v = Foreign(tmp_path, "--boot-time-s", "7200", "--attitude-via", "direct")
    try:
        p, s = fly(tmp_path, v, "--duration", "5")
    finally:
        rep = v.stop()
    assert p.returncode == 0, p.stderr
    pre = s["telemetry"]["prestream"]
    assert pre["span_s"] >= 1.1, pre  # the 1.2 s pre-stream, on the vehicle's own clock
    stream = rep["setpoint_stream"]
    offboard = next(c for c in rep["commands"] if c["name"].endswith("SET_MODE"))
    assert offboard["t_s"] - stream["first_t_s"] >= 1.1
    assert abs(s["duration_s"] - 5.0) < 0.1


def test_ardupilot_is_refused_with_what_was_found(tmp_path: Path) -> None:
    v = Foreign(tmp_path, "--autopilot", "ardupilot")
    try:
        p, _ = fly(tmp_path, v, "--duration", "5")
    finally:
        rep = v.stop()
    assert p.returncode == 1
    assert "ARDUPILOTMEGA" in p.stderr and "not PX4" in p.stderr
    assert not [c for c in rep["commands"] if c["name"].endswith("SET_MODE")]
