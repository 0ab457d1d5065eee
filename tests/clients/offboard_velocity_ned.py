"""MAVSDK-Python examples/offboard_velocity_ned.py ported to mavsdk 4.x, logic unchanged.

Arms, sets a zero NED-velocity setpoint, starts offboard at once, goes up, north, south,
west, east, turns, goes down, stops offboard. Every porting change is marked PORTING;
print() is print_(), the step log that names where the program stopped.
Acceptance (after the example's steps): OFFBOARD was reached, the vehicle climbed and moved
horizontally.
"""

from __future__ import annotations

import argparse
import asyncio

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError, VelocityNedYaw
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
    """Does Offboard control using velocity NED coordinates."""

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
    await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))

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

    print_("-- Go up 2 m/s")
    await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -2.0, 0.0))
    await asyncio.sleep(4)

    print_("-- Go North 2 m/s, turn to face East")
    await offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 90.0))
    await asyncio.sleep(4)

    print_("-- Go South 2 m/s, turn to face West")
    await offboard.set_velocity_ned(VelocityNedYaw(-2.0, 0.0, 0.0, 270.0))
    await asyncio.sleep(4)

    print_("-- Go West 2 m/s, turn to face East")
    await offboard.set_velocity_ned(VelocityNedYaw(0.0, -2.0, 0.0, 90.0))
    await asyncio.sleep(4)

    print_("-- Go East 2 m/s")
    await offboard.set_velocity_ned(VelocityNedYaw(0.0, 2.0, 0.0, 90.0))
    await asyncio.sleep(4)

    print_("-- Turn to face South")
    await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 180.0))
    await asyncio.sleep(2)

    print_("-- Go down 1 m/s, turn to face North")
    await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 1.0, 0.0))
    await asyncio.sleep(4)

    print_("-- Stopping offboard")
    try:
        await offboard.stop()
    except OffboardError as error:
        print_(f"Stopping offboard mode failed with error code: {error.result.name}")
        # PORTING: the example only prints this; an acceptance test stops.
        raise Stop(mavsdk_error(error), "-- Stopping offboard") from None

    watch.check("OFFBOARD" in watch.modes, "HEARTBEAT never showed OFFBOARD")
    watch.check(watch.max_rel_alt > 4.0, "the vehicle did not climb 4 m (2 m/s up for 4 s)")
    watch.check(watch.max_horizontal_m() > 4.0, "no horizontal motion (2 m/s legs of 4 s)")
    return watch.summary()


if __name__ == "__main__":
    main_async(run, __doc__, timeout_s=80.0)
