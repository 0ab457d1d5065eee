"""MAVProxy 1.8.75 driven on its stdin as a user would for a PX4 take-off:

``mavproxy.py --master=udpin:127.0.0.1:PORT --nowait`` (plus a private log and state
directory), then, each after the previous one's answer:

1. wait for ``online system 1``;
2. ``arm throttle`` → ``Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED`` and ``ARMED``;
3. ``takeoff 5`` → MAVProxy sends COMMAND_LONG MAV_CMD_NAV_TAKEOFF (22) with param1-6 = 0
   and param7 = 5 (to the vehicle's sysid/compid). PX4 reads param7 as an AMSL altitude; 5 m
   is below home, so PX4 takes off to MIS_TAKEOFF_ALT (2.5 m) above home instead ("Using
   minimum takeoff altitude"). Wanted: ``Got COMMAND_ACK: NAV_TAKEOFF: ACCEPTED``;
4. the climb: ``status GLOBAL_POSITION_INT`` polled until relative_alt ≥ 1.5 m;
5. ``long NAV_LAND`` (COMMAND_LONG 21; ``mode land`` cannot be used: MAVProxy 1.8.75's
   ``mode`` command passes pymavlink's PX4 mode tuple where a number is expected and fails
   with "required argument is not a float") → ``NAV_LAND: ACCEPTED``;
6. ``DISARMED`` (PX4 disarms COM_DISARM_LAND = 2 s after touchdown).

No ``mode guided``: PX4 has no GUIDED mode (MAVProxy answers "Unknown mode GUIDED"); that
step of the ArduPilot recipe does not apply.
"""

from __future__ import annotations

import argparse
import queue
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from tests.clients.common import Progress, Stop, host_port, main_sync

MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
TAKEOFF_ALT_MM = 1500  # PX4's MIS_TAKEOFF_ALT is 2.5 m


class MavProxy:
    """mavproxy.py as a child with its console on a pipe; lines collected by a thread."""

    def __init__(self, master: str, workdir: Path) -> None:
        self.proc = subprocess.Popen(
            [
                sys.executable,
                MAVPROXY,
                f"--master={master}",
                "--logfile",
                str(workdir / "mav.tlog"),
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
        print(f"> {cmd}", flush=True)
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout: float, progress: Progress) -> re.Match[str]:
        """The first console line matching ``pattern`` (a regex) within ``timeout``."""
        end = time.monotonic() + timeout
        rx = re.compile(pattern)
        while time.monotonic() < end:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                continue
            self.seen.append(line)
            print(f"  mavproxy: {line}", flush=True)
            if "AP: " in line:
                progress.status(line.split("AP: ", 1)[1])
            m = rx.search(line)
            if m is not None:
                return m
        recent = " | ".join(s for s in self.seen[-6:] if s.strip())
        raise Stop(f"MAVProxy never printed /{pattern}/ in {timeout:g} s (last: {recent})")

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.send("exit")
                self.proc.wait(timeout=5)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(timeout=5)


children: list[MavProxy] = []


def cleanup() -> None:
    for mp in children:
        mp.close()


def run(args: argparse.Namespace, print_: Progress) -> str:
    host, port = host_port(args.url)
    workdir = Path(tempfile.mkdtemp(prefix="mavproxy_takeoff_"))
    print_(f"Starting MAVProxy --master=udpin:{host}:{port} (state in {workdir})")
    mp = MavProxy(f"udpin:{host}:{port}", workdir)
    children.append(mp)
    try:
        print_("Waiting for 'online system 1'")
        mp.expect(r"online system 1", 30, print_)

        print_("arm throttle")
        mp.send("arm throttle")
        mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", 10, print_)
        mp.expect(r"^(.*> )?ARMED", 10, print_)

        print_("takeoff 5")
        mp.send("takeoff 5")
        ack = mp.expect(r"Got COMMAND_ACK: NAV_TAKEOFF: (\w+)", 10, print_)
        if ack.group(1) != "ACCEPTED":
            raise Stop(f"NAV_TAKEOFF answered {ack.group(1)}")

        print_("Waiting for the climb (status GLOBAL_POSITION_INT, relative_alt >= 1.5 m)")
        end, rel = time.monotonic() + 25.0, 0
        while time.monotonic() < end and rel < TAKEOFF_ALT_MM:
            mp.send("status GLOBAL_POSITION_INT")
            rel = int(mp.expect(r"relative_alt : (-?\d+)", 5, print_).group(1))
            print_.note = f"relative_alt {rel} mm"
            time.sleep(1.0)
        if rel < TAKEOFF_ALT_MM:
            raise Stop(f"relative_alt only {rel} mm after 25 s")

        print_("long NAV_LAND")
        mp.send("long NAV_LAND")
        ack = mp.expect(r"Got COMMAND_ACK: NAV_LAND: (\w+)", 10, print_)
        if ack.group(1) != "ACCEPTED":
            raise Stop(f"NAV_LAND answered {ack.group(1)}")

        print_("Waiting for DISARMED (landed, auto-disarm)")
        mp.expect(r"^(.*> )?DISARMED", 60, print_)
        return f"took off to {rel / 1000:.1f} m, landed, disarmed"
    finally:
        mp.close()


if __name__ == "__main__":
    main_sync(run, __doc__, timeout_s=120.0, cleanup=cleanup)
