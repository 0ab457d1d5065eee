"""The acceptance programs of tests/clients (MAVSDK's official examples ported to mavsdk
4.x with their logic unchanged, pymavlink recipes, MAVProxy's take-off), each against its
own ``quadmrac sim`` process over real loopback sockets, real-time clock, exactly as
``python -m tests.clients.run_all`` runs them. A program passes when its last line is
COMPLETED (exit 0); the line it stopped at is the failure message.

The fast ones (a few seconds each) run by default; the flights (10-120 s of real time
each) are ``slow``. The simulator runs configs/px4.toml, its own default vehicle (passed
explicitly while `quadmrac sim`'s --config still defaults to paper.toml on the CLI).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.clients.run_all import PROGRAMS, run_one

pytest.importorskip("mavsdk")

SIM_CONFIG = "configs/px4.toml"
FAST = ("telemetry", "params", "pymavlink_set_mode", "pymavlink_arm_offboard")
SLOW = tuple(p for p in PROGRAMS if p not in FAST)


def _run(name: str, tmp_path: Path) -> None:
    if name == "mavproxy_takeoff":
        pytest.importorskip("MAVProxy")
    r = run_one(name, PROGRAMS[name], tmp_path, False, "quadmrac_offboard.cli", SIM_CONFIG)
    assert r.code == 0, f"{name}: {r.line} (logs in {tmp_path / name})"


@pytest.mark.parametrize("name", FAST)
def test_client_program(name: str, tmp_path: Path) -> None:
    _run(name, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("name", SLOW)
def test_client_flight(name: str, tmp_path: Path) -> None:
    _run(name, tmp_path)
