"""MAVProxy (the real program, over real UDP) sees ``quadmrac sim`` online, fetches its
parameters, and arms and disarms it with ``arm throttle`` / ``disarm``."""

from __future__ import annotations

import queue
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.logs.tlog_reader import read_tlog
from quadmrac_offboard.replay import replay_records
from tests.sim_process import SimProcess

MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")


class MavProxy:
    """mavproxy.py as a child with its console on a pipe; lines are collected by a thread."""

    def __init__(self, master: str, workdir: Path) -> None:
        self.log = workdir / "mav.tlog"
        self.proc = subprocess.Popen(
            [
                sys.executable,
                MAVPROXY,
                f"--master={master}",
                "--logfile",
                str(self.log),
                "--state-basedir",
                str(workdir),
                "--nowait",
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=workdir,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip())

    def send(self, cmd: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()

    def expect(self, text: str, timeout: float) -> str:
        end = time.time() + timeout
        while time.time() < end:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                continue
            self.seen.append(line)
            if text in line:
                return line
        raise AssertionError(f"MAVProxy never printed {text!r}; it printed: {self.seen[-30:]}")

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.send("exit")
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(timeout=10)


@pytest.mark.skipif(not Path(MAVPROXY).exists(), reason="MAVProxy is in the test extras")
def test_mavproxy_sees_it_online_and_arms_it(sim_proc: SimProcess, tmp_path: Path) -> None:
    mp = MavProxy(f"udpin:127.0.0.1:{sim_proc.client_port}", tmp_path)
    try:
        mp.expect("online system 1", 30)
        # MAVFTP is answered with a NAK, so MAVProxy falls back to PARAM_REQUEST_LIST at once.
        got = mp.expect("Received", 20)
        assert int(got.split()[1]) >= 20, got
        mp.send("arm throttle")
        mp.expect("COMPONENT_ARM_DISARM: ACCEPTED", 10)
        mp.expect("ARMED", 10)
        mp.send("disarm")
        mp.expect("DISARMED", 10)
    finally:
        mp.close()
    rep = sim_proc.stop()
    assert [e["kind"] for e in rep["events"]] == ["armed", "disarmed"], rep["events"]
    assert "fence breach" not in "\n".join(mp.seen)
    # MAVProxy's own tlog of the session is readable and holds the vehicle's heartbeats,
    # and `quadmrac replay` reads it back: every record good, the vehicle's attitude found.
    # (MAVProxy logs its own heartbeats too, and which comes first is a race: the
    # vehicle's are the ones from system 1)
    log = mavutil.mavlink_connection(str(mp.log))
    beats = []
    while (hb := log.recv_match(type="HEARTBEAT")) is not None:
        beats.append(hb)
    vehicle = [hb for hb in beats if hb.get_srcSystem() == 1]
    assert len(vehicle) >= 2 and all(hb.autopilot == 12 for hb in vehicle), beats[:4]
    buf, recs, tlog_rep = read_tlog(mp.log)
    assert not tlog_rep.skipped, tlog_rep.as_dict()
    res = replay_records(load_config(bundled_config_path("demo.toml")), buf, recs, tlog_rep)
    assert res.summary["vehicle"]["sysid"] == 1 and res.summary["samples"] > 100
