"""The demo's wall time and the controller's latency.

    python benchmarks/bench_demo.py [--realtime] [--runs 3] [--duration S] [--load N] [--rt P]

Runs `quadmrac demo` (lockstep, or on the wall clock with --realtime; a 50 s flight) and
prints medians of the wall time, the flight-only rate (simulated seconds per wall second)
and the controller's telemetry-to-setpoint latency (summary.json's latency_us: from the
moment the controller's process reads a datagram holding an ATTITUDE to the moment its
setpoint is handed to the socket; the kernel's wake-up of the process is not in it, see
bench_realtime.py for the wire's jitter). ``--load N`` runs N CPU-bound processes (a
pure-Python spin each) beside both programs for the whole run; ``--rt`` is passed to the
demo (its default: SCHED_FIFO where permitted for both programs in real time)."""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--realtime", action="store_true", help="fly on the wall clock")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=None, help="flight seconds (demo's 50)")
    ap.add_argument("--load", type=int, default=0, help="CPU-bound processes beside it")
    ap.add_argument("--rt", default=None, choices=("auto", "fifo", "nice", "off"))
    args = ap.parse_args()
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
    try:
        run_all(args)
    finally:
        for h in hogs:
            h.kill()
            h.wait()


def run_all(args: argparse.Namespace) -> None:
    walls, p50, p99, speed = [], [], [], []
    for _ in range(args.runs):
        out = Path(tempfile.mkdtemp())
        t = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "quadmrac_offboard.cli",
                "demo",
                "--out",
                str(out),
                "--quiet",
                "--no-compare",
                *(["--realtime"] if args.realtime else []),
                *(["--duration", str(args.duration)] if args.duration else []),
                *(["--rt", args.rt] if args.rt else []),
            ],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        walls.append(time.perf_counter() - t)
        s = json.loads((out / "summary.json").read_text())
        p50.append(s["latency_us"]["p50"])
        p99.append(s["latency_us"]["p99"])
        speed.append(s["speed_vs_real_time"])
    clock = "real time" if args.realtime else "lockstep"
    print(f"load: {args.load} CPU-bound processes; controller scheduling: {s['scheduling']}")
    print(
        f"demo wall ({args.duration or 50:g} s flight, {clock}, incl. process start): "
        f"median {statistics.median(walls):.2f} s"
    )
    print(
        f"{clock} flight only (first to last control step): "
        f"median {statistics.median(speed):.1f}x real time"
    )
    print(
        f"controller latency ATTITUDE -> setpoint: p50 {statistics.median(p50):.0f} us, "
        f"p99 {statistics.median(p99):.0f} us (runs: {', '.join(f'{x:.0f}' for x in p99)})"
    )


if __name__ == "__main__":
    main()
