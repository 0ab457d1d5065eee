"""The pymavlink OFFBOARD recipe for PX4: stream SET_ATTITUDE_TARGET, arm, switch to
OFFBOARD, check the HEARTBEAT, disarm.

1. ``wait_heartbeat``;
2. start streaming SET_ATTITUDE_TARGET at 20 Hz (type_mask 7: body rates ignored, level
   attitude, thrust 0.3 — below hover, so the vehicle stays on the ground) and keep it up
   through every later step; PRESTREAM_S of stream before the first command (PX4 needs one
   setpoint younger than COM_OF_LOSS_T = 1 s, PX4_BEHAVIOUR.md 2.1);
3. arm: COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM (400), param1 = 1 → COMMAND_ACK ACCEPTED
   and the HEARTBEAT's SAFETY_ARMED bit;
4. OFFBOARD: ``master.set_mode('OFFBOARD')`` = COMMAND_LONG MAV_CMD_DO_SET_MODE (176),
   param1 29, param2 6 → COMMAND_ACK ACCEPTED, HEARTBEAT custom_mode 0x00060000, armed;
5. the HEARTBEAT stays OFFBOARD and armed for 2 s of stream;
6. disarm (param1 = 0) → ACK ACCEPTED, then the stream stops.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from pymavlink import mavutil

from tests.clients.common import Progress, Stop, main_sync
from tests.clients.pymavlink_common import MAV_RESULT, connect, describe, px4_mode, wait_ack
from tests.clients.pymavlink_common import wait_heartbeat_where as wait_hb

OFFBOARD = 6
RATE_HZ = 20.0
PRESTREAM_S = 0.5
THRUST = 0.3
ATTITUDE_ONLY = 7  # ignore roll, pitch and yaw rate: attitude + thrust


class Stream:
    """SET_ATTITUDE_TARGET at RATE_HZ, sent from whatever wait is running (one thread)."""

    def __init__(self, master: Any) -> None:
        self.master = master
        self.next = 0.0
        self.count = 0
        self.t0 = time.monotonic()

    def __call__(self) -> None:
        now = time.monotonic()
        if now < self.next:
            return
        self.next = max(self.next + 1.0 / RATE_HZ, now)
        self.master.mav.set_attitude_target_send(
            int((now - self.t0) * 1000),
            self.master.target_system,
            self.master.target_component,
            ATTITUDE_ONLY,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            THRUST,
        )
        self.count += 1

    def run_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self()
            time.sleep(0.005)


def run(args: argparse.Namespace, print_: Progress) -> str:
    master = connect(args.url)

    print_("wait_heartbeat")
    hb = master.wait_heartbeat(timeout=10)
    if hb is None:
        raise Stop("no HEARTBEAT in 10 s")
    print(f"Heartbeat: {describe(hb)}", flush=True)

    print_(f"Streaming SET_ATTITUDE_TARGET at {RATE_HZ:g} Hz for {PRESTREAM_S:g} s")
    stream = Stream(master)
    stream.run_for(PRESTREAM_S)

    print_("Arming (MAV_CMD_COMPONENT_ARM_DISARM 1)")
    master.mav.command_long_send(
        master.target_system,
        master.target_component,
        mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
        0,
        1,
        0,
        0,
        0,
        0,
        0,
        0,
    )
    ack = wait_ack(master, 400, print_, between=stream)
    if ack.result != 0:
        raise Stop(f"arm answered {MAV_RESULT.get(ack.result, ack.result)}")
    wait_hb(master, lambda m: m.base_mode & 128, 3.0, "SAFETY_ARMED", print_, stream)

    print_("Switching to OFFBOARD (set_mode: MAV_CMD_DO_SET_MODE 29, 6, 0)")
    master.set_mode("OFFBOARD")
    ack = wait_ack(master, mavutil.mavlink.MAV_CMD_DO_SET_MODE, print_, between=stream)
    if ack.result != 0:
        raise Stop(f"DO_SET_MODE(OFFBOARD) answered {MAV_RESULT.get(ack.result, ack.result)}")

    print_("Checking HEARTBEAT: OFFBOARD and armed")
    hb = wait_hb(
        master,
        lambda m: px4_mode(m.custom_mode) == (OFFBOARD, 0) and m.base_mode & 128,
        3.0,
        "OFFBOARD and armed",
        print_,
        stream,
    )
    print(f"Heartbeat: {describe(hb)}", flush=True)

    print_("Holding OFFBOARD for 2 s of stream")
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        m = wait_hb(master, lambda m: True, 2.0, "a heartbeat", print_, stream)
        if px4_mode(m.custom_mode) != (OFFBOARD, 0) or not m.base_mode & 128:
            raise Stop(f"left OFFBOARD/armed with the stream running: {describe(m)}")

    print_("Disarming (MAV_CMD_COMPONENT_ARM_DISARM 0)")
    master.mav.command_long_send(
        master.target_system, master.target_component, 400, 0, 0, 0, 0, 0, 0, 0, 0
    )
    ack = wait_ack(master, 400, print_, between=stream)
    if ack.result != 0:
        raise Stop(f"disarm answered {MAV_RESULT.get(ack.result, ack.result)}")
    return f"{stream.count} setpoints; OFFBOARD and armed, then disarmed"


if __name__ == "__main__":
    main_sync(run, __doc__, timeout_s=30.0)
