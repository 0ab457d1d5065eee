"""``quadmrac sim`` started as its own process on free loopback ports, for tests that drive
it with real clients (pymavlink, MAVSDK, MAVProxy)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from quadmrac_offboard.common.udp import free_udp_port


class SimProcess:
    """The vehicle binds ``port`` and sends first to ``client_port`` (as PX4 SITL sends to
    14540); it writes its tlog and, when stopped, its JSON report into ``tmp``."""

    def __init__(self, tmp: Path, *extra: str) -> None:
        self.port, self.client_port = free_udp_port(), free_udp_port()
        self.report_path = tmp / "report.json"
        self.tlog = tmp / "vehicle.tlog"
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "quadmrac_offboard.cli",
                "sim",
                "--bind",
                f"127.0.0.1:{self.port}",
                "--remote",
                f"127.0.0.1:{self.client_port}",
                "--tlog",
                str(self.tlog),
                "--report",
                str(self.report_path),
                "--quiet",
                *extra,
            ],
            stderr=subprocess.PIPE,
            text=True,
        )

    def wait_flying(self, after_s: float = 1.0, timeout_s: float = 60.0) -> None:
        """Until the vehicle's tlog shows it armed in OFFBOARD, then ``after_s`` more."""
        import time

        from pymavlink import mavutil

        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            assert self.proc.poll() is None, "the vehicle process ended"
            time.sleep(0.5)
            if not self.tlog.exists():
                continue
            log = mavutil.mavlink_connection(str(self.tlog))
            while (m := log.recv_match(type="HEARTBEAT")) is not None:
                if m.get_srcSystem() == 1 and m.custom_mode == 0x60000 and m.base_mode & 128:
                    time.sleep(after_s)
                    return
        raise AssertionError("the flight never started")

    def stop(self) -> dict[str, Any]:
        """SIGTERM, wait for the graceful exit, return the vehicle's report."""
        self.proc.terminate()
        _, err = self.proc.communicate(timeout=20)
        assert self.proc.returncode == 0, err
        return dict(json.loads(self.report_path.read_text()))

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate(timeout=10)
