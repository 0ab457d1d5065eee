"""The demo's wall time and the controller's latency.

    python benchmarks/bench_demo.py [--realtime] [--runs 3] [--duration S] [--load N] [--rt P]
        [--baseline DIR]

Runs `quadmrac demo` (lockstep, or on the wall clock with --realtime; a 50 s flight) and
prints medians of the wall time, the flight-only rate (simulated seconds per wall second)
and the controller's telemetry-to-setpoint latency (summary.json's latency_us: from the
moment the controller's process reads a datagram holding an ATTITUDE to the moment its
setpoint is handed to the socket; the kernel's wake-up of the process is not in it, see
bench_realtime.py for the wire's jitter). ``--load N`` runs N CPU-bound processes (a
pure-Python spin each) beside both programs for the whole run; ``--rt`` is passed to the
demo (its default: SCHED_FIFO where permitted for both programs in real time).
``--baseline DIR``: the same runs of another checkout (``git archive ... | tar -x -C DIR``),
in turn with this tree's, run after run, so both see the same load."""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--realtime", action="store_true", help="fly on the wall clock")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=None, help="flight seconds (demo's 50)")
    ap.add_argument("--load", type=int, default=0, help="CPU-bound processes beside it")
    ap.add_argument("--rt", default=None, choices=("auto", "fifo", "nice", "off"))
    ap.add_argument("--baseline", help="another checkout to measure alongside, in turn")
    args = ap.parse_args()
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
    try:
        run_all(args)
    finally:
        for h in hogs:
            h.kill()
            h.wait()


def _demo(args: argparse.Namespace, tree: Path) -> tuple[float, dict[str, Any]]:
    """One `quadmrac demo` of the checkout at ``tree``: its wall time and summary."""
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
        cwd=tree,
        env=dict(os.environ, PYTHONPATH=str(tree)),
    )
    return time.perf_counter() - t, json.loads((out / "summary.json").read_text())


def run_all(args: argparse.Namespace) -> None:
    trees = {"this tree": Path(__file__).resolve().parent.parent}
    if args.baseline:
        trees["baseline"] = Path(args.baseline).resolve()
    runs: dict[str, list[tuple[float, dict[str, Any]]]] = {name: [] for name in trees}
    for _ in range(args.runs):
        for name, tree in trees.items():
            runs[name].append(_demo(args, tree))
    clock = "real time" if args.realtime else "lockstep"
    for name, rs in runs.items():
        walls = [w for w, _ in rs]
        speed = [s["speed_vs_real_time"] for _, s in rs]
        p50 = [s["latency_us"]["p50"] for _, s in rs]
        p99 = [s["latency_us"]["p99"] for _, s in rs]
        if len(trees) > 1:
            print(f"{name}:")
        sched = rs[-1][1]["scheduling"]
        print(f"load: {args.load} CPU-bound processes; controller scheduling: {sched}")
        print(
            f"demo wall ({args.duration or 50:g} s flight, {clock}, incl. process start): "
            f"median {statistics.median(walls):.2f} s"
        )
        print(
            f"{clock} flight only (first to last control step): "
            f"median {statistics.median(speed):.1f}x real time "
            f"(runs: {', '.join(f'{x:.1f}' for x in speed)})"
        )
        print(
            f"controller latency ATTITUDE -> setpoint: p50 {statistics.median(p50):.0f} us, "
            f"p99 {statistics.median(p99):.0f} us (runs: {', '.join(f'{x:.0f}' for x in p99)})"
        )


if __name__ == "__main__":
    main()
