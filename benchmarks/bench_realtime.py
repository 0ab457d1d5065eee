"""Real-time clock of `quadmrac sim`: ATTITUDE jitter at 250 Hz and drift against the wall.

    python benchmarks/bench_realtime.py [--seconds 60] [--load 2] [--rt auto|fifo|nice|off]

Starts the simulator in real time with ATTITUDE at 250 Hz, listens on its client port with a
plain socket (no MAVLink library in the way: arrival times are taken right at recvfrom), and
prints the inter-arrival jitter |Δt - 4 ms| (median, p99, max) both on the wire (the
kernel's receive timestamps, SO_TIMESTAMPNS) and as the reading process sees it, and the
drift of the vehicle's clock (ATTITUDE.time_boot_ms) against the wall clock between the
first and the last sample. It asks for ATTITUDE at 250 Hz (SET_MESSAGE_INTERVAL, as a
client of PX4 does: the vehicle's default is PX4's 100 Hz). ``--load N`` runs N CPU-bound
processes (a pure-Python spin each) for the whole measurement; ``--rt`` is the simulator's
scheduling (its default: auto, SCHED_FIFO where permitted).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from quadmrac_offboard.common.udp import free_udp_port

ATTITUDE_ID = 30
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux: kernel receive timestamps


def kernel_time(ancillary: list[tuple[int, int, bytes]]) -> float:
    """The kernel's receive timestamp (s) of a datagram, from SCM_TIMESTAMPNS."""
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
            sec, nsec = struct.unpack("qq", data[:16])
            return sec + nsec * 1e-9
    return math.nan


def attitude_times(data: bytes) -> list[int]:
    """time_boot_ms of every ATTITUDE frame (MAVLink 2) in a datagram."""
    out, i = [], 0
    while i + 10 <= len(data):
        if data[i] != 0xFD:
            break
        mlen, flags = data[i + 1], data[i + 2]
        msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
        if msgid == ATTITUDE_ID:  # MAVLink 2 drops trailing zero bytes: pad them back
            payload = data[i + 10 : i + 10 + mlen].ljust(4, b"\0")
            out.append(struct.unpack_from("<I", payload)[0])
        i += 10 + mlen + 2 + (13 if flags & 1 else 0)
    return out


def ask_250hz() -> bytes:
    """MAV_CMD_SET_MESSAGE_INTERVAL (511) for ATTITUDE every 4000 µs, from a GCS id."""
    from pymavlink.dialects.v20 import common as m

    mav = m.MAVLink(None, srcSystem=255, srcComponent=190)
    cmd = m.MAVLink_command_long_message(1, 1, 511, 0, ATTITUDE_ID, 4000, 0, 0, 0, 0, 0)
    return bytes(cmd.pack(mav))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="measurement length")
    ap.add_argument("--load", type=int, default=0, help="CPU-bound processes beside it")
    ap.add_argument("--rt", default="auto", choices=("auto", "fifo", "nice", "off"))
    args = ap.parse_args()
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
    port, client = free_udp_port(), free_udp_port()
    report_path = Path(tempfile.mkdtemp()) / "report.json"
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    sock.bind(("127.0.0.1", client))
    sim = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "quadmrac_offboard.cli",
            "sim",
            "--bind",
            f"127.0.0.1:{port}",
            "--remote",
            f"127.0.0.1:{client}",
            "--clock",
            "realtime",
            "--quiet",
            "--gcs",
            "none",
            "--rt",
            args.rt,
            "--report",
            str(report_path),
        ],
        stderr=subprocess.DEVNULL,
    )
    arrivals: list[tuple[float, int]] = []
    kernel: list[float] = []
    silences = 0
    try:
        sock.settimeout(30)
        sock.recvfrom(4096)  # the first heartbeat: the simulator is up
        for _ in range(3):  # a datagram can be lost; asking again changes nothing
            sock.sendto(ask_250hz(), ("127.0.0.1", port))
        sock.settimeout(1.0)
        end = time.perf_counter() + 2.0  # let the stream settle after start-up
        while time.perf_counter() < end:
            sock.recvfrom(4096)
        end = time.perf_counter() + args.seconds
        while time.perf_counter() < end:
            try:
                data, anc, _, _ = sock.recvmsg(4096, 256)
            except TimeoutError:  # counted and reported; only a dead simulator ends the run
                silences += 1
                if sim.poll() is not None:
                    raise SystemExit(f"the simulator exited ({sim.returncode})") from None
                continue
            t = time.perf_counter()
            kt = kernel_time(anc)
            arrivals.extend((t, ms) for ms in attitude_times(data))
            kernel.extend(kt for _ in attitude_times(data))
    finally:
        sim.terminate()
        sim.wait(timeout=20)
        sock.close()
        for h in hogs:
            h.kill()
            h.wait()
    gaps = [b[0] - a[0] for a, b in itertools.pairwise(arrivals)]
    jitter_ms = sorted(abs(g - 0.004) * 1e3 for g in gaps)
    p99 = jitter_ms[int(0.99 * (len(jitter_ms) - 1))]
    kj = sorted(abs(b - a - 0.004) * 1e3 for a, b in itertools.pairwise(kernel))
    kp99 = kj[int(0.99 * (len(kj) - 1))]
    wall = arrivals[-1][0] - arrivals[0][0]
    vehicle = (arrivals[-1][1] - arrivals[0][1]) / 1e3
    rate = len(arrivals) / wall
    print(f"{len(arrivals)} ATTITUDE samples over {wall:.1f} s wall ({rate:.1f} Hz)")
    print(f"silences longer than 1 s: {silences}")
    print(
        f"jitter |dt - 4 ms| on the wire (kernel receive timestamps): median "
        f"{statistics.median(kj):.3f} ms, p99 {kp99:.3f} ms, max {kj[-1]:.3f} ms"
    )
    print(
        f"jitter |dt - 4 ms| as a Python reader sees it (after its wake-up): median "
        f"{statistics.median(jitter_ms):.3f} ms, p99 {p99:.3f} ms, max {jitter_ms[-1]:.3f} ms"
    )
    rep = json.loads(report_path.read_text())
    print(f"load: {args.load} CPU-bound processes; simulator scheduling: {rep['scheduling']}")
    print(
        f"simulator: {rep['late_ticks']} ticks late by more than a tick, "
        f"{rep['clock_slips']} clock slips (stalls over 250 ms)"
    )
    print(
        f"vehicle clock vs wall: {vehicle:.3f} s vs {wall:.3f} s, drift "
        f"{(vehicle - wall) * 1e3:+.1f} ms ({(vehicle - wall) / wall * 1e6:+.0f} ppm)"
    )


if __name__ == "__main__":
    main()
