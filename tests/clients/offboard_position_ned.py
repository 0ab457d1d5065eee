"""MAVSDK-Python examples/offboard_position_ned.py ported to mavsdk 4.x, logic unchanged.

Arms, sets the NED position setpoint (0, 0, 0), starts offboard at once, goes to 5 m up,
5 m north, 10 m east, back down, stops offboard. Every porting change is marked PORTING;
print() is print_(), the step log that names where the program stopped.
(The two long step texts lose the source's line-continuation whitespace.)
Acceptance (after the example's steps): OFFBOARD was reached and the local position came
within 2 m of (0, 0, -5) and (5, 10, -5).
"""

from __future__ import annotations

import argparse
import asyncio
import logging

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError, PositionNedYaw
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

# Enable INFO level logging by default so that INFO messages are shown
logging.basicConfig(level=logging.INFO)


async def run(args: argparse.Namespace, print_: Progress) -> str:
    """Does Offboard control using position NED coordinates."""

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
    await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))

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

    print_("-- Go 0m North, 0m East, -5m Down within local coordinate system")
    await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -5.0, 0.0))
    await asyncio.sleep(10)

    print_("-- Go 5m North, 0m East, -5m Down within local coordinate system, turn to face East")
    await offboard.set_position_ned(PositionNedYaw(5.0, 0.0, -5.0, 90.0))
    await asyncio.sleep(10)

    print_("-- Go 5m North, 10m East, -5m Down within local coordinate system")
    await offboard.set_position_ned(PositionNedYaw(5.0, 10.0, -5.0, 90.0))
    await asyncio.sleep(15)

    print_("-- Go 0m North, 10m East, 0m Down within local coordinate system, turn to face South")
    await offboard.set_position_ned(PositionNedYaw(0.0, 10.0, 0.0, 180.0))
    await asyncio.sleep(10)

    print_("-- Stopping offboard")
    try:
        await offboard.stop()
    except OffboardError as error:
        print_(f"Stopping offboard mode failed with error code: {error.result.name}")
        # PORTING: the example only prints this; an acceptance test stops.
        raise Stop(mavsdk_error(error), "-- Stopping offboard") from None

    watch.check("OFFBOARD" in watch.modes, "HEARTBEAT never showed OFFBOARD")
    watch.check(watch.closest_m(0.0, 0.0, -5.0) < 2.0, "never within 2 m of NED (0, 0, -5)")
    watch.check(watch.closest_m(5.0, 10.0, -5.0) < 2.0, "never within 2 m of NED (5, 10, -5)")
    return watch.summary()


if __name__ == "__main__":
    main_async(run, __doc__, timeout_s=80.0)
