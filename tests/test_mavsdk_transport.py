"""`quadmrac fly --transport mavsdk`: the same flight logic over the real mavsdk package,
against the simulator over UDP (real time: MAVSDK re-sends setpoints by itself, which a
lockstep vehicle would take as steps)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from quadmrac_offboard.cli import main
from tests.sim_process import SimProcess

pytest.importorskip("mavsdk")
REPO = Path(__file__).resolve().parent.parent


def test_mavsdk_transport_flies_the_rates_output(tmp_path: Path) -> None:
    sim = SimProcess(tmp_path)
    cfg = tmp_path / "fly.toml"
    cfg.write_text(f'extends = "{REPO / "configs" / "demo.toml"}"\n[offboard]\nbusy_poll_s = 0.0\n')
    summary = tmp_path / "summary.json"
    try:
        fly = subprocess.run(
            [sys.executable, "-m", "quadmrac_offboard.cli", "fly", "--transport", "mavsdk"]
            + ["--output", "rates", "--connect", f"udpin:127.0.0.1:{sim.client_port}"]
            + ["--config", str(cfg), "--duration", "4", "--summary", str(summary), "--quiet"],
            capture_output=True,
            text=True,
            timeout=90,
        )
        rep = sim.stop()
    finally:
        sim.kill()
    assert fly.returncode == 0, fly.stderr[-2000:]
    s = json.loads(summary.read_text())
    assert s["transport"] == "mavsdk" and s["output"] == "rates" and s["error"] is None
    assert abs(s["samples"] - 1000) <= 3  # 4 s at 250 Hz: every ATTITUDE MAVSDK delivered
    for ax in ("roll", "pitch", "yaw"):
        assert s["axes"][ax]["e_rms"] < 0.3, s["axes"]  # 0.09 measured, as over pymavlink
    kinds = [e["kind"] for e in s["events"]]
    assert "armed" in kinds and "flight_end" in kinds
    # The vehicle got the body-rate setpoints at the control rate, and landed and disarmed.
    assert rep["handled"]["SET_ATTITUDE_TARGET"] > 900
    # (after the disarm PX4 goes back to the mode before the landing: "mode_restored")
    assert [e["kind"] for e in rep["events"]][-2:] == ["disarmed", "mode_restored"]


def test_mavsdk_transport_refuses_the_actuator_output(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(
        [
            "fly",
            "--transport",
            "mavsdk",
            "--output",
            "actuator",
            "--connect",
            "udpin:127.0.0.1:14599",
        ]
    )
    assert rc == 2
    assert "use --output rates" in capsys.readouterr().err
