"""Real-time scheduling (common/rt_sched.py): what is asked, what is obtained, every thread.

The policy is changed only in child processes: the test process keeps its own."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from quadmrac_offboard.common.rt_sched import POLICIES, promote
from quadmrac_offboard.common.udp import free_udp_port

CHILD = """
import json, os, threading, time
from quadmrac_offboard.common import rt_sched
stop = threading.Event()
early = threading.Thread(target=stop.wait)   # a thread a library started at import
early.start()
got = rt_sched.promote({policy!r})
late = threading.Thread(target=stop.wait)    # one started afterwards
late.start()
time.sleep(0.05)
def policy(tid):
    return int(open(f"/proc/self/task/{{tid}}/stat").read().rsplit(")", 1)[1].split()[38])
def nice(tid):
    return int(open(f"/proc/self/task/{{tid}}/stat").read().rsplit(")", 1)[1].split()[16])
tids = [int(t) for t in os.listdir("/proc/self/task")]
print(json.dumps({{"got": got, "policies": [policy(t) for t in tids],
                  "nices": [nice(t) for t in tids], "current": rt_sched.current()}}))
stop.set()
"""


def _child(policy: str) -> dict[str, object]:
    out = subprocess.run(
        [sys.executable, "-c", CHILD.format(policy=policy)],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    return dict(json.loads(out.stdout))


def _fifo_permitted() -> bool:
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


def test_off_changes_nothing_and_bad_names_say_which() -> None:
    assert promote("off") == "normal (not asked)"
    with pytest.raises(ValueError, match="'rt': one of auto, fifo, nice, off"):
        promote("rt")
    assert POLICIES == ("auto", "fifo", "nice", "off")


def test_fifo_reaches_every_thread_or_says_why_not() -> None:
    r = _child("fifo")
    if _fifo_permitted():
        assert r["got"] == "SCHED_FIFO priority 40"
        assert r["current"] == "SCHED_FIFO priority 40"
        # the thread started before the promotion too: no priority inversion on the GIL
        assert r["policies"] == [1] * 3
    else:
        assert str(r["got"]).startswith("normal (SCHED_FIFO refused")
        assert r["policies"] == [0] * 3


def test_nice_fallback_reaches_every_thread() -> None:
    r = _child("nice")
    if str(r["got"]).startswith("nice -10"):
        assert r["nices"] == [-10] * 3 and r["policies"] == [0] * 3
    else:  # an unprivileged user may not lower nice: said, and nothing changed
        assert str(r["got"]).startswith("normal (nice -10 refused")


def test_real_time_vehicle_reports_its_scheduling(tmp_path: Path) -> None:
    rep = tmp_path / "r.json"
    port, remote = free_udp_port(), free_udp_port()
    base = [sys.executable, "-m", "quadmrac_offboard.cli", "sim", "-q", "--gcs", "none"]
    where = ["--bind", f"127.0.0.1:{port}", "--remote", f"127.0.0.1:{remote}"]
    subprocess.run(
        [*base, *where, "--duration", "0.5", "--report", str(rep)], check=True, timeout=120
    )
    got = json.loads(rep.read_text())["scheduling"]
    if _fifo_permitted():
        assert got == "SCHED_FIFO priority 40"
    else:
        assert got.startswith(("nice -10 (SCHED_FIFO refused", "normal (SCHED_FIFO refused"))
    rep.unlink()
    # in lockstep the vehicle waits for a client: stopped once its idle heartbeat is heard
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", remote))
        s.settimeout(60)
        sim = subprocess.Popen([*base, *where, "--clock", "lockstep", "--report", str(rep)])
        try:
            s.recvfrom(4096)
        finally:
            sim.terminate()
            assert sim.wait(timeout=30) == 0
    assert json.loads(rep.read_text())["scheduling"] == "normal (not asked)"
