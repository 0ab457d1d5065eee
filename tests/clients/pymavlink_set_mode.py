"""The pymavlink flight-mode recipe (pymavlink / ArduSub "change flight mode" example:
``wait_heartbeat``, set the mode, then ``recv_match(type='COMMAND_ACK')`` until the ACK of
MAV_CMD_DO_SET_MODE), done for PX4 both ways the recipe shows:

1. ``master.set_mode('LOITER')``: pymavlink's PX4 path, COMMAND_LONG MAV_CMD_DO_SET_MODE
   (176) with param1 = base mode 29, param2 = main mode 4 (AUTO), param3 = sub mode 3
   (LOITER, i.e. HOLD);
2. ``master.mav.set_mode_send(target, base_mode, custom_mode)``: the legacy SET_MODE (11)
   message, to ALTCTL (custom_mode 0x00020000); PX4 turns it into a DO_SET_MODE command and
   answers with COMMAND_ACK(command 176).

Each change must be ACKed ACCEPTED and show in the HEARTBEAT. Also checked: the mode the
vehicle reports at boot (PX4 without RC: AUTO.LOITER, custom_mode 0x03040000). All steps
run; the result names the first that failed.
"""

from __future__ import annotations

import argparse

from pymavlink import mavutil

from tests.clients.common import Progress, Stop, main_sync
from tests.clients.pymavlink_common import (
    MAV_RESULT,
    Steps,
    connect,
    describe,
    px4_mode,
    wait_ack,
    wait_heartbeat_where,
)

AUTO, SUB_LOITER, ALTCTL = 4, 3, 2


def run(args: argparse.Namespace, print_: Progress) -> str:
    master = connect(args.url)
    step = Steps(print_)

    print_("wait_heartbeat")
    hb = master.wait_heartbeat(timeout=10)
    if hb is None:
        raise Stop("no HEARTBEAT in 10 s")
    boot = describe(hb)
    print(
        f"Heartbeat from system {master.target_system} component {master.target_component}: {boot}",
        flush=True,
    )
    boot_mode = px4_mode(int(hb.custom_mode))

    def do_set_mode() -> None:
        mode = "LOITER"
        if mode not in master.mode_mapping():
            raise Stop(f"Unknown mode : {mode}; try {list(master.mode_mapping())}")
        master.set_mode(mode)  # PX4: COMMAND_LONG DO_SET_MODE(29, 4, 3)
        ack = wait_ack(master, mavutil.mavlink.MAV_CMD_DO_SET_MODE, print_)
        if ack.result != 0:
            raise Stop(f"DO_SET_MODE(LOITER) answered {MAV_RESULT.get(ack.result, ack.result)}")
        wait_heartbeat_where(
            master, lambda m: px4_mode(m.custom_mode) == (AUTO, SUB_LOITER), 3.0, "LOITER", print_
        )

    def legacy_set_mode() -> None:
        base = mavutil.px4_map["ALTCTL"][0]
        master.mav.set_mode_send(master.target_system, base, ALTCTL << 16)
        ack = wait_ack(master, mavutil.mavlink.MAV_CMD_DO_SET_MODE, print_)
        if ack.result != 0:
            raise Stop(f"SET_MODE(ALTCTL) answered {MAV_RESULT.get(ack.result, ack.result)}")
        wait_heartbeat_where(
            master, lambda m: px4_mode(m.custom_mode) == (ALTCTL, 0), 3.0, "ALTCTL", print_
        )

    def boot_check() -> None:
        if boot_mode != (AUTO, SUB_LOITER):
            raise Stop(f"booted in {boot}; PX4 without RC boots in AUTO.LOITER (0x03040000)")

    step("set_mode LOITER (COMMAND_LONG MAV_CMD_DO_SET_MODE), recv_match COMMAND_ACK", do_set_mode)
    step("set_mode_send ALTCTL (SET_MODE message), recv_match COMMAND_ACK", legacy_set_mode)
    step("boot mode", boot_check)
    step.finish()
    return f"boot mode {boot}; LOITER and ALTCTL set and ACKed"


if __name__ == "__main__":
    main_sync(run, __doc__, timeout_s=30.0)
