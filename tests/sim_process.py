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
