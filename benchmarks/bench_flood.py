"""Floods against a flight: the true tracking error with 10k, 50k and 100k datagrams/s of
junk, HEARTBEATs or COMMAND_LONGs from one other source, side by side with no flood.

    python benchmarks/bench_flood.py [--seconds 15] [--rates 10000,50000,100000]

Each flight: `quadmrac sim` (real time, its true state to a CSV) and `quadmrac fly` on
loopback, both on --config (default demo.toml: the paper's vehicle and sensor noise, the
MRAC at 250 Hz on the actuator output; on px4.toml's noise-free vehicle and rates output
the true error is ~1e-8 whatever happens, which measures nothing); a flooder process of
its own sends at the rate from one port to the vehicle's port or to the controller's. Printed per
flight: the true attitude error (the plant's angles against the MRAC's reference model,
rms over the flight after its first 2 s, worst axis), the control steps per second, the
datagrams the flooder managed to send, and what each side shed.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from quadmrac_offboard.cli.demo import merge_truth
from quadmrac_offboard.common.udp import free_udp_port
from quadmrac_offboard.results import read_trace_csv

CLI = [sys.executable, "-m", "quadmrac_offboard.cli"]
FLOODER = r"""
import socket, sys, time
from quadmrac_offboard.common.codec import MavCodec
port, rate, kind, seconds = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3], float(sys.argv[4])
c = MavCodec(77, 1)
if kind == "junk":
    data = b"\x13\x37" * 16
elif kind == "heartbeat":
    data = c.pack(c.mav.heartbeat_encode(6, 8, 0, 0, 4))
else:
    data = c.pack(c.mav.command_long_encode(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0))  # disarm
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setblocking(False)
batch = max(1, int(rate / 1000))
sent = dropped = 0
t0 = t_next = time.perf_counter()
while time.perf_counter() - t0 < seconds:
    for _ in range(batch):
        try:
            s.sendto(data, ("127.0.0.1", port))
            sent += 1
        except BlockingIOError:
            dropped += 1
    t_next += batch / rate
    d = t_next - time.perf_counter()
    if d > 0:
        time.sleep(d)
print(sent, dropped, time.perf_counter() - t0)
"""


def true_error(trace: Path) -> float:
    t = read_trace_csv(trace)
    keep = (t["t_s"] >= 2.0) & np.isfinite(t["true_phi"])
    worst = 0.0
    for ang, ax in (("phi", "roll"), ("theta", "pitch"), ("psi", "yaw")):
        e = t[f"true_{ang}"][keep] - t[f"xm_{ax}"][keep]
        worst = max(worst, float(np.sqrt(np.mean(e**2))) if e.size else math.nan)
    return worst


def flight(config: str, seconds: float, rate: float, kind: str, target: str) -> dict[str, Any]:
    out = Path(tempfile.mkdtemp())
    sim_port, ctl_port = free_udp_port(), free_udp_port()
    sim = subprocess.Popen(
        CLI
        + ["sim", "--bind", f"127.0.0.1:{sim_port}", "--remote", f"127.0.0.1:{ctl_port}"]
        + ["--gcs", "none", "--truth", str(out / "truth.csv")]
        + ["--report", str(out / "vehicle.json"), "--config", config, "-q"],
        stderr=subprocess.PIPE,
        text=True,
    )
    fly = subprocess.Popen(
        CLI
        + ["fly", "--connect", f"udpin:127.0.0.1:{ctl_port}", "--duration", str(seconds)]
        + ["--summary", str(out / "s.json"), "--trace", str(out / "trace.csv")]
        + ["--config", config, "-q"],
        stderr=subprocess.PIPE,
        text=True,
    )
    flooder = None
    try:
        if rate:
            time.sleep(8.0)  # connect, pre-stream, OFFBOARD, arm: the flood hits the flight
            port = sim_port if target == "vehicle" else ctl_port
            flooder = subprocess.Popen(
                [sys.executable, "-c", FLOODER, str(port), str(rate), kind, str(seconds)],
                stdout=subprocess.PIPE,
                text=True,
            )
        fly.communicate(timeout=seconds + 120)
    finally:
        fly.kill()
        sim.terminate()
        sim.communicate(timeout=20)
    sent = 0
    if flooder is not None:
        so, _ = flooder.communicate(timeout=seconds + 30)
        sent = int(so.split()[0]) if so.strip() else 0
    s = json.loads((out / "s.json").read_text())
    merge_truth(out / "trace.csv", out / "truth.csv")
    rep = json.loads((out / "vehicle.json").read_text())
    others_v = rep["links"]["onboard"]["others"]
    others_c = s["link"]["others"]
    return {
        "error": s["error"],
        "true_e_rms": true_error(out / "trace.csv"),
        "steps_per_s": s["samples"] / max(s["duration_s"], 1e-9),
        "sent": sent,
        "vehicle_shed": others_v["shed"] + others_v["flood_shed"],
        "controller_shed": others_c["shed"] + others_c["flood_shed"],
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--rates", default="10000,50000,100000")
    ap.add_argument("--kinds", default="junk,heartbeat,command_long")
    ap.add_argument("--targets", default="vehicle,controller")
    ap.add_argument("--config", default="demo")
    args = ap.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    print(f"{'flood':<34} {'true e_rms':>10} {'steps/s':>8} {'sent/s':>9} {'shed v/c':>15}")

    def show(name: str, r: dict[str, Any]) -> None:
        shed = f"{r['vehicle_shed']}/{r['controller_shed']}"
        print(
            f"{name:<34} {r['true_e_rms']:>10.3e} {r['steps_per_s']:>8.1f} "
            f"{r['sent'] / args.seconds:>9.0f} {shed:>15}"
            + (f"  {r['error']}" if r["error"] else ""),
            flush=True,
        )

    show("none", flight(args.config, args.seconds, 0.0, "", ""))
    for target in args.targets.split(","):
        for kind in args.kinds.split(","):
            for rate in rates:
                show(
                    f"{rate / 1000:.0f}k/s {kind} -> {target}",
                    flight(args.config, args.seconds, rate, kind, target),
                )
    show("none (again)", flight(args.config, args.seconds, 0.0, "", ""))


if __name__ == "__main__":
    main()
