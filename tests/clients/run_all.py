"""Run every acceptance client against its own ``quadmrac sim`` and print a table.

For each program: start ``quadmrac sim`` (real-time clock, paper plant) bound to a free
loopback port and sending first to another free port, as PX4 SITL's offboard link binds
14580 and sends to 14540 (tests/sim_process.py does the same); run
``python -m tests.clients.NAME --url udpin://127.0.0.1:<client port> --timeout S``; stop
the simulator with SIGTERM and keep its report. Logs, tlogs and reports go to ``--out``.

    python -m tests.clients.run_all                 # all programs
    python -m tests.clients.run_all params goto     # some
    python -m tests.clients.run_all --diagnose      # MAVSDK programs with --no-health-gate
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from quadmrac_offboard.common.udp import free_udp_port

REPO = Path(__file__).resolve().parents[2]

# program -> its --timeout (s): the example's own waits plus PX4-like flight time and margin
PROGRAMS: dict[str, float] = {
    "telemetry": 30,
    "params": 60,
    "pymavlink_set_mode": 30,
    "pymavlink_arm_offboard": 30,
    "mavproxy_takeoff": 120,
    "takeoff_and_land": 60,
    "offboard_attitude": 60,
    "offboard_velocity_ned": 80,
    "offboard_position_ned": 80,
    "offboard_velocity_body": 120,
    "goto": 120,
    "failure_injection": 90,
    "mission": 180,
}
HEALTH_GATED = {
    "takeoff_and_land",
    "offboard_attitude",
    "offboard_velocity_ned",
    "offboard_position_ned",
    "offboard_velocity_body",
    "goto",
    "failure_injection",
    "mission",
}
SIM_START_S = 60.0  # numba compiles the plant before the simulator listens


@dataclass
class Outcome:
    program: str
    code: int | None
    seconds: float
    line: str
    sim: dict[str, Any] = field(default_factory=dict)


class Sim:
    """``quadmrac sim`` on free loopback ports, its stderr drained into a file."""

    def __init__(
        self, workdir: Path, module: str = "quadmrac_offboard.cli", config: str | None = None
    ) -> None:
        self.port, self.client_port = free_udp_port(), free_udp_port()
        self.report_path = workdir / "sim_report.json"
        self.err_path = workdir / "sim.stderr"
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                module,
                "sim",
                "--clock",
                "realtime",
                "--bind",
                f"127.0.0.1:{self.port}",
                "--remote",
                f"127.0.0.1:{self.client_port}",
                "--tlog",
                str(workdir / "vehicle.tlog"),
                "--report",
                str(self.report_path),
                *(["--config", config] if config else []),
            ],
            stderr=subprocess.PIPE,
            text=True,
            cwd=REPO,
        )
        self.ready = threading.Event()
        self._drain = threading.Thread(target=self._pump, args=(self.err_path.open("w"),))
        self._drain.start()

    def _pump(self, out: TextIO) -> None:
        assert self.proc.stderr is not None
        with out:
            for line in self.proc.stderr:
                out.write(line)
                out.flush()
                if "listening on" in line:
                    self.ready.set()

    def wait_ready(self) -> None:
        if not self.ready.wait(SIM_START_S):
            raise RuntimeError(f"quadmrac sim did not start in {SIM_START_S:g} s")

    def stop(self) -> dict[str, Any]:
        """SIGTERM, wait for the graceful exit, return the report ({} if none)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self._drain.join(timeout=5)
        try:
            return dict(json.loads(self.report_path.read_text()))
        except (OSError, ValueError):
            return {}


def result_line(stdout: str) -> str:
    """The program's COMPLETED/STOPPED line (the last one), else its last output line."""
    lines = [ln for ln in stdout.splitlines() if ln.strip()]
    for ln in reversed(lines):
        if ln.startswith(("COMPLETED", "STOPPED")):
            return ln
    return f"(no result line) {lines[-1] if lines else '(no output)'}"


def run_one(
    name: str,
    timeout_s: float,
    out: Path,
    diagnose: bool,
    sim_module: str,
    sim_config: str | None = None,
) -> Outcome:
    workdir = out / name
    workdir.mkdir(parents=True, exist_ok=True)
    sim = Sim(workdir, sim_module, sim_config)
    try:
        sim.wait_ready()
        cmd = [
            sys.executable,
            "-m",
            f"tests.clients.{name}",
            "--url",
            f"udpin://127.0.0.1:{sim.client_port}",
            "--timeout",
            f"{timeout_s:g}",
        ]
        if diagnose and name in HEALTH_GATED:
            cmd.append("--no-health-gate")
        t0 = time.monotonic()
        with (
            (workdir / "client.stdout").open("w") as so,
            (workdir / "client.stderr").open("w") as se,
        ):
            # Its own session, so a program that overruns is ended with its children
            # (MAVProxy) by the group id of the process started here.
            proc = subprocess.Popen(cmd, stdout=so, stderr=se, cwd=REPO, start_new_session=True)
            try:
                code: int | None = proc.wait(timeout=timeout_s + 30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
                code = None
        seconds = time.monotonic() - t0
        line = result_line((workdir / "client.stdout").read_text())
        if code is None:
            line = f"(killed after {timeout_s + 30:g} s) {line}"
    finally:
        report = sim.stop()
    return Outcome(name, code, seconds, line, report)


def sim_summary(rep: dict[str, Any]) -> str:
    """What the vehicle did not act on, and how it ended."""
    if not rep:
        return "no simulator report"
    rej = ", ".join(f"{k} x{v}" for k, v in sorted(rep.get("rejected", {}).items()))
    ev = ",".join(e["kind"] for e in rep.get("events", []))
    return f"end mode {rep.get('mode')}; events [{ev}]; rejected [{rej}]"


def table(rows: list[Outcome]) -> str:
    w = max(len(r.program) for r in rows)
    head = f"{'program':<{w}}  exit  seconds  where it stopped"
    out = [head, "-" * len(head)]
    for r in rows:
        code = "kill" if r.code is None else str(r.code)
        out.append(f"{r.program:<{w}}  {code:>4}  {r.seconds:7.1f}  {r.line}")
    return "\n".join(out)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0] if __doc__ else "")
    p.add_argument("programs", nargs="*", help=f"subset of: {' '.join(PROGRAMS)}")
    p.add_argument("--out", default=None, help="directory for logs (default: a new temp dir)")
    p.add_argument(
        "--diagnose",
        action="store_true",
        help="pass --no-health-gate to the programs that wait for a global position",
    )
    p.add_argument(
        "--sim-module",
        default="quadmrac_offboard.cli",
        help="module run as `python -m MODULE sim ...` (another entry point for experiments)",
    )
    p.add_argument(
        "--sim-config",
        default=None,
        help="--config for the simulator (default: none, the simulator's own default)",
    )
    args = p.parse_args()
    names = args.programs or list(PROGRAMS)
    unknown = [n for n in names if n not in PROGRAMS]
    if unknown:
        p.error(f"unknown programs: {' '.join(unknown)}")
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="quadmrac_clients_"))
    out.mkdir(parents=True, exist_ok=True)
    print(f"logs in {out}", flush=True)
    rows: list[Outcome] = []
    for name in names:
        print(f"running {name} ...", flush=True)
        r = run_one(name, PROGRAMS[name], out, args.diagnose, args.sim_module, args.sim_config)
        print(f"  exit {r.code}, {r.seconds:.1f} s: {r.line}", flush=True)
        rows.append(r)
    text = table(rows)
    sims = "\n".join(f"{r.program}: {sim_summary(r.sim)}" for r in rows)
    (out / "table.txt").write_text(text + "\n\nsimulator side:\n" + sims + "\n")
    (out / "results.json").write_text(
        json.dumps(
            [
                {
                    "program": r.program,
                    "exit": r.code,
                    "seconds": round(r.seconds, 1),
                    "line": r.line,
                    "sim": r.sim,
                }
                for r in rows
            ],
            indent=2,
        )
        + "\n"
    )
    print()
    print(text)
    print("\nsimulator side:")
    print(sims)
    return 0 if all(r.code == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
