"""The foreign vehicle harness itself (tests/foreign_vehicle.py) works with a plain pymavlink
client: PX4 identity in HOLD, arming, OFFBOARD after one setpoint, the report at SIGTERM."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from quadmrac_offboard.common.udp import free_udp_port

REPO = Path(__file__).resolve().parent.parent


def _ack(conn: Any, command: int, timeout_s: float = 3.0) -> Any:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if m is not None and m.command == command:
            return m
    raise AssertionError(f"no COMMAND_ACK for {command}")


def test_foreign_vehicle_px4_hold_arm_offboard_report(tmp_path: Path) -> None:
    bind, remote = free_udp_port(), free_udp_port()
    report = tmp_path / "foreign.json"
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{remote}", source_system=255,
                                      source_component=190)
    proc = subprocess.Popen(
        [sys.executable, "-m", "tests.foreign_vehicle", "--bind-port", str(bind),
         "--remote-port", str(remote), "--report", str(report), "--quiet", "--duration", "30"],
        cwd=REPO, stderr=subprocess.PIPE, text=True)
    try:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=15)
        assert hb is not None, "no heartbeat from the foreign vehicle"
        assert (hb.autopilot, hb.type) == (12, 2)
        assert hb.custom_mode == 0x03040000  # AUTO.LOITER (HOLD)
        assert not hb.base_mode & 128
        conn.mav.heartbeat_send(6, 8, 0, 0, 4)  # MAVSDK answers only peers it has heard
        time.sleep(0.2)
        conn.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
        ver = conn.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=3)
        assert ver is not None and ver.flight_sw_version >> 16 == 0x010E  # 1.14
        conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        assert _ack(conn, 400).result == 0
        conn.mav.set_attitude_target_send(0, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0, 0.3)
        conn.mav.command_long_send(1, 0, 176, 0, 1, 6, 0, 0, 0, 0, 0)
        assert _ack(conn, 176).result == 0
        end = time.monotonic() + 3
        while time.monotonic() < end:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
            if hb is not None and hb.custom_mode == 0x00060000:
                break
        else:
            raise AssertionError("HEARTBEAT never showed OFFBOARD")
        assert hb.base_mode & 128
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=20)
        conn.close()
    assert proc.returncode == 0, err
    doc = json.loads(report.read_text())
    assert [m["mode"] for m in doc["mode_history"]][:2] == ["HOLD", "OFFBOARD"]
    assert doc["arming"][0]["armed"] is True
    results = {(c.get("command"), c.get("result")) for c in doc["commands"]}
    assert (400, "ACCEPTED") in results and (176, "ACCEPTED") in results
    assert doc["setpoints"] == {"SET_ATTITUDE_TARGET rates (mask 128)": 1}
