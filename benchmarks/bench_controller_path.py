"""The controller's Python work per control period, as `quadmrac demo` flies it.

    python benchmarks/bench_controller_path.py [--seconds 20] [--runs 3] [--no-profile]
        [--baseline DIR] [--side controller|vehicle]

A real FlyApp (configs/demo.toml, actuator output, --tlog and --trace to a temporary
directory, as the demo's `quadmrac fly` runs) is driven against the simulated vehicle's
own logic (sim_bridge's Autopilot and the paper's plant) on the vehicle's clock, in one
process without sockets: each turn the vehicle's messages are packed and batched into
datagrams as its server sends them, handed to ``FlyApp._from_vehicle`` (decode -> session
-> step -> setpoint -> pack -> tlog -> the transport's ``send``, here a list), and the
controller's frames are decoded and handled by the vehicle, which then advances one
control period (the lockstep clock).

Measured: the CPU time of the calls into the controller per period of the in-flight phase
(``time.thread_time_ns``, so the other developers' processes on the machine do not count;
the vehicle's own work is outside the timed calls), median, mean and p99 in µs (the
mean counts the periods that also build the ground-station diagnostics or write a block of
the trace: the flight's speed pays for them, the median does not see them); then a cProfile
of the same calls (tottime, top 15), in a second flight so the profiler's cost does not
enter the timings. ``--side vehicle``: the same of the vehicle's calls instead (its frames
packed and batched, the controller's handled, one period's advance; no sockets, no tlog).

``--baseline DIR``: the same measurement of another checkout (``git archive main | tar -x
-C DIR``), run in a subprocess, alternating with this tree's run after run, so both see the
same load.
"""

from __future__ import annotations

import argparse
import asyncio
import cProfile
import io
import json
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from quadmrac_offboard.common.transports import OnData
    from quadmrac_offboard.common.udp import Addr

VEHICLE_ADDR = ("127.0.0.1", 14580)


class CaptureTransport:
    """Stands in for the UDP transport: what the controller sends is kept, in order."""

    local: Addr = ("127.0.0.1", 0)  # (the Transport protocol's; never bound)

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    async def open(self, on_data: OnData) -> None:
        pass  # nothing to open: the benchmark hands the datagrams to the app itself

    def send(self, data: bytes, peer: Addr | None = None) -> None:
        self.sent.append(data)

    def close(self) -> None:
        pass


def _flight(seconds: float, profiler: cProfile.Profile | None, side: str) -> list[int]:
    """One demo flight; CPU ns per in-flight period of ``side``: the controller's calls,
    or the vehicle's (packing its frames into datagrams, handling the controller's, one
    period's advance)."""
    from quadmrac_offboard.common.codec import MavCodec
    from quadmrac_offboard.common.config import bundled_config_path, load_config
    from quadmrac_offboard.offboard.app import FlyApp
    from quadmrac_offboard.offboard.session import Phase
    from sim_bridge.autopilot import Autopilot
    from sim_bridge.plant_backend import PaperPlant
    from sim_bridge.server import batch_frames, warm_up

    cfg = load_config(bundled_config_path("demo.toml"))
    plant = PaperPlant(cfg)
    warm_up(plant)
    ap = Autopilot(cfg, plant)
    import sim_bridge.server as server

    # the vehicle's link codec as its server makes it (older copies: a plain codec)
    make_codec = getattr(server, "vehicle_codec", None)
    vc = make_codec(cfg) if make_codec else MavCodec(cfg.vehicle.sysid, cfg.vehicle.compid)
    period = round(cfg.run.control_period_s / ap.dt)
    per_period: list[int] = []
    ctrl = side == "controller"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        app = FlyApp(
            cfg,
            connect="udpout:127.0.0.1:14580",  # a stream peer: no address to learn
            tlog=out / "controller.tlog",
            duration_s=seconds,
            progress=False,
            trace=out / "trace.csv",
            keep_trace=False,  # as `quadmrac fly --trace` runs
        )
        cap = CaptureTransport()
        app.transport = cap
        s = app.session
        s.start(time.monotonic())
        clock = time.thread_time_ns
        while not s.finished and ap.now < seconds + 60.0:
            flying = s.phase == Phase.FLY
            # the profile: the calls, not the clock
            prof = profiler if profiler is not None and flying else None
            t0 = clock()
            if prof is not None and not ctrl:
                prof.enable()
            msgs, ap.outbox = ap.outbox, []
            datagrams = [d for d, _ in batch_frames([vc.pack(m) for m in msgs])]
            if prof is not None and not ctrl:
                prof.disable()
            vehicle = clock() - t0
            spent = 0
            for d in datagrams:
                if prof is not None and ctrl:
                    prof.enable()
                    app._from_vehicle(d, VEHICLE_ADDR)
                    prof.disable()
                    continue
                t0 = clock()
                app._from_vehicle(d, VEHICLE_ADDR)
                spent += clock() - t0
            t0 = clock()
            if prof is not None and not ctrl:
                prof.enable()
            for raw in cap.sent:
                for f in vc.feed(raw):
                    ap.handle(f)
            cap.sent.clear()
            ap.advance(period)
            if prof is not None and not ctrl:
                prof.disable()
            vehicle += clock() - t0
            if flying and s.phase == Phase.FLY and datagrams:
                per_period.append(spent if ctrl else vehicle)
        if app._timer is not None:
            app._timer.cancel()
        assert app.trace_writer is not None  # asked for
        app.trace_writer.close()
        if app.tlog is not None:
            app.tlog.close()
        if s.error:
            raise SystemExit(f"the flight failed: {s.error}")
    return per_period


def flight(
    seconds: float, profiler: cProfile.Profile | None = None, side: str = "controller"
) -> list[int]:
    async def main() -> list[int]:  # FlyApp arms its timer on the running loop
        return _flight(seconds, profiler, side)

    return asyncio.run(main())


def p99(xs: list[float]) -> float:
    return statistics.quantiles(xs, n=100)[98]


def measure(seconds: float, side: str = "controller") -> dict[str, float]:
    ns = flight(seconds, side=side)
    us = [x / 1000.0 for x in ns]
    return {
        "median_us": statistics.median(us),
        "mean_us": statistics.fmean(us),  # with the periods that write a trace block
        "p99_us": p99(us),
        "periods": len(us),
    }


def profile_top(seconds: float, side: str, top: int = 15) -> str:
    pr = cProfile.Profile()
    flight(seconds, pr, side)
    buf = io.StringIO()
    pstats.Stats(pr, stream=buf).sort_stats("tottime").print_stats(top)
    return buf.getvalue()


def _baseline(dirpath: str, seconds: float, side: str) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=dirpath)
    r = subprocess.run(
        [sys.executable, __file__, "--seconds", str(seconds), "--json"]
        + (["--side", side] if side != "controller" else []),  # older copies: no --side
        cwd=dirpath,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    )
    return dict(json.loads(r.stdout.strip().splitlines()[-1]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0, help="flight length (vehicle s)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--no-profile", action="store_true")
    ap.add_argument("--baseline", help="another checkout to measure alongside, in turn")
    ap.add_argument("--json", action="store_true", help="one run, its figures as JSON")
    ap.add_argument(
        "--side",
        choices=("controller", "vehicle"),
        default="controller",
        help="whose calls are timed and profiled (the vehicle's: pack, handle, advance)",
    )
    args = ap.parse_args()
    if args.json:
        print(json.dumps(measure(args.seconds, args.side)))
        return
    import numba

    print(
        f"Python {sys.version.split()[0]}, numba {numba.__version__}; "
        f"{args.seconds:g} s flights (demo.toml, actuator output, tlog + trace)"
    )
    runs: dict[str, list[dict[str, float]]] = {"this tree": []}
    if args.baseline:
        runs["baseline"] = []
    for _ in range(args.runs):
        if args.baseline:
            runs["baseline"].append(_baseline(args.baseline, args.seconds, args.side))
        runs["this tree"].append(measure(args.seconds, args.side))
    for name, rs in runs.items():
        med = statistics.median(r["median_us"] for r in rs)
        mean = statistics.median(r["mean_us"] for r in rs)
        tail = statistics.median(r["p99_us"] for r in rs)
        each = ", ".join(f"{r['median_us']:.1f}" for r in rs)
        means = ", ".join(f"{r['mean_us']:.1f}" for r in rs)
        print(
            f"{name:10}: {args.side} CPU per period: median {med:.1f} µs, mean {mean:.1f} µs, "
            f"p99 {tail:.1f} µs (medians of {len(rs)} runs of {int(rs[0]['periods'])} "
            f"periods; runs: {each}; means: {means})"
        )
    if not args.no_profile:
        print("\ncProfile of the in-flight calls (tottime):")
        print(profile_top(args.seconds, args.side))


if __name__ == "__main__":
    main()
