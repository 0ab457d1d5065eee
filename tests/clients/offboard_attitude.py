"""MAVSDK-Python examples/offboard_attitude.py ported to mavsdk 4.x, logic unchanged.

Arms, sets one attitude setpoint, starts offboard at once, flies 70 % thrust up, rolls
+/-30 deg, hovers, stops offboard, lands. Every porting change is marked PORTING.
Acceptance (after the example's steps): OFFBOARD was reached and the vehicle climbed.
print() is print_(), the step log that names where the program stopped.
"""

from __future__ import annotations

import argparse
import asyncio

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync, OffboardError
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from tests.clients.common import (
    Progress,
    Stop,
    Watch,
    connect,
    main_async,
    mavsdk_error,
    wait_global_position,
)


async def run(args: argparse.Namespace, print_: Progress) -> str:
    """Does Offboard control using attitude commands."""

    print_("Waiting for drone to connect...")
    # PORTING: System() + connect() + core.connection_state() -> common.connect (see there).
    _mavsdk, drone = await connect(args.url, print_)
    print_("-- Connected to drone!")
    # PORTING: plugins are objects over the System, not attributes of it.
    action, offboard, telemetry = ActionAsync(drone), OffboardAsync(drone), TelemetryAsync(drone)
    watch = Watch(telemetry, print_).start()  # acceptance observer, not in the example

    print_("Waiting for drone to have a global position estimate...")
    # PORTING: telemetry.health() -> telemetry.subscribe_health() (in common).
    await wait_global_position(telemetry, print_, args.no_health_gate)
    print_("-- Global position estimate OK")

    print_("-- Arming")
    await action.arm()

    print_("-- Setting initial setpoint")
    await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))

    print_("-- Starting offboard")
    try:
        await offboard.start()
    except OffboardError as error:
        # PORTING: error._result.result -> error.result
        print_(f"Starting offboard mode failed with error code: {error.result.name}")
        print_("-- Disarming")
        await action.disarm()
        # PORTING: the example returns (exit 0) here; as an acceptance test this is a stop.
        raise Stop(mavsdk_error(error), "-- Starting offboard") from None

    print_("-- Go up at 70% thrust")
    await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.7))
    await asyncio.sleep(2)

    print_("-- Roll 30 at 60% thrust")
    await offboard.set_attitude(Attitude(30.0, 0.0, 0.0, 0.6))
    await asyncio.sleep(2)

    print_("-- Roll -30 at 60% thrust")
    await offboard.set_attitude(Attitude(-30.0, 0.0, 0.0, 0.6))
    await asyncio.sleep(2)

    print_("-- Hover at 60% thrust")
    await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.6))
    await asyncio.sleep(2)

    print_("-- Stopping offboard")
    try:
        await offboard.stop()
    except OffboardError as error:
        print_(f"Stopping offboard mode failed with error code: {error.result.name}")
        # PORTING: the example only prints this; an acceptance test stops.
        raise Stop(mavsdk_error(error)) from None

    print_("-- Landing")  # PORTING: the example lands without printing a step
    await action.land()

    watch.check("OFFBOARD" in watch.modes, "HEARTBEAT never showed OFFBOARD")
    watch.check(watch.max_rel_alt > 1.0, "the vehicle did not climb 1 m at 60-70 % thrust")
    return watch.summary()


if __name__ == "__main__":
    main_async(run, __doc__, timeout_s=60.0)
