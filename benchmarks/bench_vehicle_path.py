"""The vehicle's work per lockstep period, with and without its in-flight path.

    python benchmarks/bench_vehicle_path.py [--periods 3000] [--runs 3] [--profile]
        [--baseline DIR]

A real SimServer (configs/demo.toml, lockstep, a GCS link, --tlog and --truth to a
temporary directory, as `quadmrac demo` runs the vehicle) takes one client's actuator
setpoints, each handed to its ``_receive`` as the socket would hand it, in one process:
its sends are kept, not put on a socket, so the figure is the vehicle's own work per
period (decode, handle, one period's physics, supervision, the period's telemetry packed,
the tlog and truth rows), not the system calls or the other process; and the thread's
CPU time over all the periods, per period (the mean: the periods the path leaves to the
general path, or splits, count in it as they count in a flight's speed). The client arms the
vehicle in OFFBOARD and then climbs slowly, so the flight stays in the air (armed) for
the whole measurement. Run in turn with ``steady=False`` (the general path) in the same
minutes; the wall time of each call, median and p99 in µs, medians of the runs.
``--profile``: Python function calls per period, and the top of a cProfile of each.
``--baseline DIR``: the same measurement of another checkout (``git archive main | tar -x
-C DIR``), its path on (one without the path: its general path), in a subprocess, in turn.
"""

from __future__ import annotations

import argparse
import cProfile
import inspect
import io
import json
import math
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from quadmrac_offboard.common.codec import MavCodec
from quadmrac_offboard.common.config import bundled_config_path, load_config
from sim_bridge.autopilot import LINK_ONBOARD
from sim_bridge.server import SimServer

HOVER = 1.79 * 9.81 / 40.0  # the paper's vehicle: m g / thrust_max
CLIENT = ("127.0.0.1", 14540)


def _nowhere(data: bytes, addr: object = None) -> None:
    """Stands in for a socket's send: the datagram goes nowhere."""


def _steady_arg(steady: bool) -> dict[str, Any]:
    """SimServer's ``steady``, if this checkout has the path (an older one: its general
    path is measured)."""
    return {"steady": steady} if "steady" in inspect.signature(SimServer).parameters else {}


def _server(steady: bool, tmp: Path) -> tuple[SimServer, bytes]:
    cfg = load_config(bundled_config_path("demo.toml"))
    srv = SimServer(
        cfg,
        bind=("127.0.0.1", 0),
        remote=CLIENT,
        clock="lockstep",
        tlog=tmp / f"vehicle-{steady}.tlog",
        truth=tmp / f"truth-{steady}.csv",
        gcs=("127.0.0.1", 14550),
        **_steady_arg(steady),
    )
    srv.endpoint.send = _nowhere  # type: ignore[method-assign]
    assert srv.gcs_endpoint is not None
    srv.gcs_endpoint.send = _nowhere  # type: ignore[method-assign]
    c = MavCodec(255, 190)
    mav = c.mav

    def setpoint(thrust: float) -> bytes:
        m = mav.set_actuator_control_target_encode(0, 0, 1, 1, [0, 0, 0, thrust] + [0] * 4)
        return bytes(c.pack(m))

    # as SimServer.run starts a lockstep vehicle: the t = 0 telemetry waits for a client
    srv._held, srv.ap.outbox = srv.ap.outbox, []
    srv.ap.gcs_outbox = []
    srv._boot_heartbeat()
    srv.flush()
    srv._receive(bytes(c.pack(mav.heartbeat_encode(18, 8, 0, 0, 0, 3))), CLIENT, LINK_ONBOARD)
    for cmd, p1, p2 in ((511, 30, 4000), (176, 1, 6), (400, 1, 0)):  # ATTITUDE, OFFBOARD, arm
        m = mav.command_long_encode(1, 1, cmd, 0, p1, p2, 0, 0, 0, 0, 0)
        srv._receive(bytes(c.pack(m)), CLIENT, LINK_ONBOARD)
        srv._receive(setpoint(HOVER * 1.05), CLIENT, LINK_ONBOARD)
    for _ in range(250):  # 1 s up at 5 % over hover, then at hover: a slow climb
        srv._receive(setpoint(HOVER * 1.05), CLIENT, LINK_ONBOARD)
    return srv, setpoint(HOVER)


def measure(steady: bool, periods: int) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        srv, sp = _server(steady, Path(tmp))
        ns: list[int] = []
        steady_path = getattr(srv, "steady", None)
        taken0 = steady_path.taken if steady_path is not None else 0
        clock = time.perf_counter_ns
        cpu0 = time.thread_time_ns()
        for _ in range(periods):
            t0 = clock()
            srv._receive(sp, CLIENT, LINK_ONBOARD)
            ns.append(clock() - t0)
        cpu = time.thread_time_ns() - cpu0
        assert srv.ap.armed, "the vehicle came down: the measurement is not of a flight"
        taken = steady_path.taken - taken0 if steady_path is not None else 0
        if srv.tlog is not None:
            srv.tlog.close()
    us = sorted(n / 1000 for n in ns)
    return {
        "median_us": statistics.median(us),
        "p99_us": us[int(0.99 * len(us))],
        "cpu_mean_us": cpu / 1000 / periods,
        "taken": taken,
    }


def profile(steady: bool, periods: int, top: int = 12) -> str:
    with tempfile.TemporaryDirectory() as tmp:
        srv, sp = _server(steady, Path(tmp))
        pr = cProfile.Profile()
        pr.enable()
        for _ in range(periods):
            srv._receive(sp, CLIENT, LINK_ONBOARD)
        pr.disable()
        if srv.tlog is not None:
            srv.tlog.close()
    out = io.StringIO()
    st = pstats.Stats(pr, stream=out)
    out.write(f"Python function calls per period: {st.total_calls / periods:.0f}\n")  # type: ignore[attr-defined]
    st.sort_stats("tottime").print_stats(top)
    return out.getvalue()


def _baseline(dirpath: str, periods: int) -> dict[str, float]:
    r = subprocess.run(
        [sys.executable, __file__, "--periods", str(periods), "--json"],
        cwd=dirpath,
        env=dict(os.environ, PYTHONPATH=dirpath),
        check=True,
        capture_output=True,
        text=True,
    )
    return dict(json.loads(r.stdout.strip().splitlines()[-1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=3000)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--baseline", help="another checkout to measure alongside, in turn")
    ap.add_argument("--json", action="store_true", help="one run (the path on), as JSON")
    args = ap.parse_args()
    if args.json:
        print(json.dumps(measure(True, args.periods)))
        return
    runs: dict[str, list[dict[str, float]]] = {"in-flight path": [], "general path": []}
    if args.baseline:
        runs["baseline"] = []
    for _ in range(args.runs):  # in turn, so all see the same load
        runs["in-flight path"].append(measure(True, args.periods))
        runs["general path"].append(measure(False, args.periods))
        if args.baseline:
            runs["baseline"].append(_baseline(args.baseline, args.periods))
    for name, rs in runs.items():
        med = statistics.median(r["median_us"] for r in rs)
        tail = statistics.median(r["p99_us"] for r in rs)
        each = ", ".join(f"{r['median_us']:.1f}" for r in rs)
        cpu = [r.get("cpu_mean_us", math.nan) for r in rs]  # (older copies: not measured)
        print(
            f"{name:15}: vehicle per period median {med:.1f} µs, p99 {tail:.1f} µs "
            f"(runs: {each}); CPU per period, mean {statistics.median(cpu):.1f} µs "
            f"(runs: {', '.join(f'{c:.1f}' for c in cpu)}); "
            f"periods taken by the path: {int(rs[0]['taken'])} of {args.periods}"
        )
    if args.profile:
        for steady in (True, False):
            print(f"\n{'in-flight' if steady else 'general'} path:")
            print(profile(steady, args.periods))


if __name__ == "__main__":
    main()
