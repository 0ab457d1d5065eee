"""The demo's wall time and the controller's latency: `python benchmarks/bench_demo.py`.

Runs `quadmrac demo` (lockstep, 50 s flight) three times and prints medians of the wall
time, the flight-only rate (simulated seconds per wall second) and the controller's
telemetry-to-setpoint latency (from summary.json)."""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    walls, p50, p99, speed = [], [], [], []
    for _ in range(3):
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
            ],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        walls.append(time.perf_counter() - t)
        s = json.loads((out / "summary.json").read_text())
        p50.append(s["latency_us"]["p50"])
        p99.append(s["latency_us"]["p99"])
        speed.append(s["speed_vs_real_time"])
    print(
        "demo wall (50 s flight, lockstep, incl. process start): "
        f"median {statistics.median(walls):.2f} s"
    )
    print(
        "lockstep flight only (first to last control step): "
        f"median {statistics.median(speed):.1f}x real time"
    )
    print(
        f"controller latency ATTITUDE -> setpoint: p50 {statistics.median(p50):.0f} us, "
        f"p99 {statistics.median(p99):.0f} us"
    )


if __name__ == "__main__":
    main()
