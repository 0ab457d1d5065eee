"""MAVSDK-Python examples/offboard_velocity_body.py ported to mavsdk 4.x, logic unchanged.

Arms, sets a zero body-velocity setpoint, starts offboard at once, climbs while turning,
turns back, flies a circle forwards and one sideways, stops offboard. Every porting change is
marked PORTING; print() is print_(), the step log that names where the program stopped.
Acceptance (after the example's steps): OFFBOARD was reached, the vehicle climbed, turned
and moved horizontally.
"""

from __future__ import annotations

import argparse
import asyncio

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError, VelocityBodyYawspeed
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
    """Does Offboard control using velocity body coordinates."""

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
    await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))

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

    print_("-- Turn clock-wise and climb")
    await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, -1.0, 60.0))
    await asyncio.sleep(5)

    print_("-- Turn back anti-clockwise")
    await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, -60.0))
    await asyncio.sleep(5)

    print_("-- Wait for a bit")
    await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
    await asyncio.sleep(2)

    print_("-- Fly a circle")
    await offboard.set_velocity_body(VelocityBodyYawspeed(5.0, 0.0, 0.0, 30.0))
    await asyncio.sleep(15)

    print_("-- Wait for a bit")
    await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
    await asyncio.sleep(5)

    print_("-- Fly a circle sideways")
    await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, -5.0, 0.0, 30.0))
    await asyncio.sleep(15)

    print_("-- Wait for a bit")
    await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
    await asyncio.sleep(8)

    print_("-- Stopping offboard")
    try:
        await offboard.stop()
    except OffboardError as error:
        print_(f"Stopping offboard mode failed with error code: {error.result.name}")
        # PORTING: the example only prints this; an acceptance test stops.
        raise Stop(mavsdk_error(error), "-- Stopping offboard") from None

    watch.check("OFFBOARD" in watch.modes, "HEARTBEAT never showed OFFBOARD")
    watch.check(watch.max_rel_alt > 2.0, "the vehicle did not climb 2 m (1 m/s up for 5 s)")
    watch.check(watch.yaw_span_deg() > 90.0, "the heading did not turn 90 deg (60 deg/s, 5 s)")
    watch.check(watch.max_horizontal_m() > 5.0, "no horizontal motion (5 m/s circles)")
    return watch.summary()


if __name__ == "__main__":
    main_async(run, __doc__, timeout_s=120.0)
