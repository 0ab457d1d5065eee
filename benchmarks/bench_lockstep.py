"""The simulator's lockstep rate with one minimal offboard client on loopback.

    python benchmarks/bench_lockstep.py [--seconds 50] [--runs 3] [--position]

`quadmrac sim --clock lockstep` advances one control period (4 ms) per setpoint. The client
here does as little as a client can: it arms the vehicle, switches it to OFFBOARD, then
sends one pre-packed SET_ACTUATOR_CONTROL_TARGET (hover thrust) per ATTITUDE it receives,
polling its socket. So the figure is the simulator's cost per period plus the loopback
round trip, not a controller's. The full MRAC loop (quadmrac demo) is bench_demo.py.

``--position``: the vehicle's own position controller flies instead (configs/px4.toml,
1 kHz physics): the client asks for ATTITUDE at 250 Hz and sends one pre-packed
SET_POSITION_TARGET_LOCAL_NED per ATTITUDE, a point 3 m up and 5 m north, so the
position and velocity loops, the inner loops and the translation all run every period.
"""

from __future__ import annotations

import argparse
import socket
import statistics
import subprocess
import sys
import time

from quadmrac_offboard.common.codec import MavCodec
from quadmrac_offboard.common.udp import free_udp_port

HOVER = 1.79 * 9.81 / 40.0  # the paper's vehicle: m g / thrust_max


def has_attitude(data: bytes) -> int:
    """time_boot_ms of the first ATTITUDE frame (MAVLink 2) in a datagram, else -1."""
    i = 0
    while i + 10 <= len(data) and data[i] == 0xFD:
        mlen = data[i + 1]
        if data[i + 7] == 30 and data[i + 8] == 0 and data[i + 9] == 0:
            # MAVLink 2 drops trailing zero bytes: read no further than the payload
            return int.from_bytes(data[i + 10 : i + 10 + min(4, mlen)].ljust(4, b"\0"), "little")
        i += 12 + mlen + (13 if data[i + 2] & 1 else 0)
    return -1


def one_run(seconds: float, position: bool = False) -> float:
    port, client = free_udp_port(), free_udp_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", client))
    sim = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "quadmrac_offboard.cli",
            "sim",
            "--clock",
            "lockstep",
            "--bind",
            f"127.0.0.1:{port}",
            "--remote",
            f"127.0.0.1:{client}",
            "--config",
            "configs/px4.toml" if position else "configs/demo.toml",
            "--quiet",
        ],
        stderr=subprocess.DEVNULL,
    )
    vehicle = ("127.0.0.1", port)
    c = MavCodec(255, 190)
    sp = c.pack(c.mav.set_actuator_control_target_encode(0, 0, 1, 1, [0, 0, 0, HOVER] + [0] * 4))
    climb = c.pack(
        c.mav.set_actuator_control_target_encode(0, 0, 1, 1, [0, 0, 0, 1.05 * HOVER] + [0] * 4)
    )
    if position:  # type_mask 0x09F8: position and yaw (MAVSDK's set_position_ned)
        sp = c.pack(
            c.mav.set_position_target_local_ned_encode(
                0, 1, 1, 1, 0x09F8, 5.0, 0.0, -3.0, 0, 0, 0, 0, 0, 0, 0.0, 0.0
            )
        )
    try:
        sock.settimeout(30)
        sock.recvfrom(65535)  # boot heartbeat
        sock.setblocking(False)

        def exchange(frame: bytes) -> int:
            """Send, then poll until a datagram with ATTITUDE comes back."""
            sock.sendto(frame, vehicle)
            end = time.perf_counter() + 2.0
            while time.perf_counter() < end:
                try:
                    data = sock.recv(65535)
                except BlockingIOError:
                    continue
                ms = has_attitude(data)
                if ms >= 0:
                    return ms
            raise SystemExit("the simulator stopped answering")

        sock.sendto(
            c.pack(c.mav.command_long_encode(1, 1, 511, 0, 30, 4000, 0, 0, 0, 0, 0)), vehicle
        )
        for _ in range(300):  # 1.2 s of setpoints (PX4 needs one; the old rule needed 1 s)
            exchange(sp)
        for cmd in (
            c.mav.command_long_encode(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0),
            c.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        ):
            sock.sendto(c.pack(cmd), vehicle)
            exchange(sp)
        if not position:
            # 1 s at 5 % over hover, then hover: a slow climb. At hover from the ground it
            # never took off, and PX4's COM_DISARM_PRFLT disarmed it 10 s later, so the
            # measurement was mostly of a disarmed vehicle (before 2026-12-24).
            for _ in range(250):
                exchange(climb)
        n = round(seconds / 0.004)
        t0_ms = exchange(sp)
        t = time.perf_counter()
        for _ in range(n):
            last_ms = exchange(sp)
        wall = time.perf_counter() - t
    finally:
        sim.terminate()
        sim.wait(timeout=20)
        sock.close()
    simulated = (last_ms - t0_ms) / 1000.0
    return simulated / wall


def in_process(seconds: float, position: bool) -> float:
    """The vehicle's own work per period without sockets or a second process: decode the
    setpoint, advance 4 ms, pack the telemetry. What the lockstep rate would be with a
    free round trip."""
    from quadmrac_offboard.common.config import bundled_config_path, load_config
    from sim_bridge.autopilot import Autopilot
    from sim_bridge.plant_backend import PaperPlant
    from sim_bridge.server import warm_up

    cfg = load_config(bundled_config_path("px4.toml" if position else "demo.toml"))
    plant = PaperPlant(cfg)
    warm_up(plant)
    ap = Autopilot(cfg, plant)
    client, vehicle = MavCodec(255, 190), MavCodec(1, 1)
    mav = client.mav
    if position:
        sp = client.pack(
            mav.set_position_target_local_ned_encode(
                0, 1, 1, 1, 0x09F8, 5.0, 0.0, -3.0, 0, 0, 0, 0, 0, 0, 0.0, 0.0
            )
        )
    else:
        sp = client.pack(
            mav.set_actuator_control_target_encode(0, 0, 1, 1, [0, 0, 0, HOVER] + [0] * 4)
        )
    for cmd in ((511, 30, 4000), (176, 1, 6), (400, 1, 0)):
        data = client.pack(mav.command_long_encode(1, 1, cmd[0], 0, cmd[1], cmd[2], 0, 0, 0, 0, 0))
        for f in vehicle.feed(sp + data):
            ap.handle(f)
    period = round(0.004 / ap.dt)
    n = round(seconds / 0.004)
    t = time.perf_counter()
    for _ in range(n):
        for f in vehicle.feed(sp):
            ap.handle(f)
        ap.advance(period)
        msgs, ap.outbox = ap.outbox, []
        for m in msgs:
            vehicle.pack(m)
    return seconds / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=50.0, help="simulated flight per run")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--position", action="store_true", help="position setpoints (px4.toml)")
    ap.add_argument(
        "--no-sockets", action="store_true", help="the vehicle's work only, in this process"
    )
    args = ap.parse_args()
    if args.no_sockets:
        r = [in_process(args.seconds, args.position) for _ in range(args.runs)]
        print(f"in process (no sockets): median {statistics.median(r):.1f}x real time")
        return
    rates = [one_run(args.seconds, args.position) for _ in range(args.runs)]
    what = "position controller" if args.position else "minimal client"
    print(
        f"lockstep, 250 Hz, {what}: median {statistics.median(rates):.1f}x real time "
        f"(runs: {', '.join(f'{r:.1f}' for r in rates)})"
    )


if __name__ == "__main__":
    main()
