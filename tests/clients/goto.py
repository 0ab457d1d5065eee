"""MAVSDK-Python examples/goto.py ported to mavsdk 4.x, logic unchanged.

Waits for a global position, reads home's AMSL altitude, arms, takes off, and one second
later sends goto_location to (47.397606, 8.543060) 20 m above home (about 190 m west of PX4
SITL's default home, which is also quadmrac sim's home); then stays connected. Every porting
change is marked PORTING; print() is print_(), the step log that names where the program
stopped.
PORTING: the example's endless "Staying connected" loop ends once the vehicle is within
ARRIVED_M of the target (acceptance), or at --timeout.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import math

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from tests.clients.common import (
    Progress,
    Stop,
    Watch,
    connect,
    main_async,
    metres_between,
    wait_global_position,
)

# Enable INFO level logging by default so that INFO messages are shown
logging.basicConfig(level=logging.INFO)

TARGET = (47.397606, 8.543060)
ARRIVED_M = 5.0  # acceptance: horizontal distance to the target, and 3 m in altitude


async def run(args: argparse.Namespace, print_: Progress) -> str:
    print_("Waiting for drone to connect...")
    # PORTING: System() + connect() + core.connection_state() -> common.connect (see there).
    _mavsdk, drone = await connect(args.url, print_)
    print_("-- Connected to drone!")
    # PORTING: plugins are objects over the System, not attributes of it.
    action, telemetry = ActionAsync(drone), TelemetryAsync(drone)
    watch = Watch(telemetry, print_).start()  # acceptance observer, not in the example

    print_("Waiting for drone to have a global position estimate...")
    # PORTING: telemetry.health() -> telemetry.subscribe_health() (in common).
    await wait_global_position(telemetry, print_, args.no_health_gate)
    print_("-- Global position state is good enough for flying.")

    print_("Fetching amsl altitude at home location....")
    # PORTING: drone.telemetry.home() -> telemetry.subscribe_home()
    absolute_altitude = math.nan
    async for terrain_info in telemetry.subscribe_home():
        absolute_altitude = terrain_info.absolute_altitude_m
        break

    print_("-- Arming")
    await action.arm()

    print_("-- Taking off")
    await action.takeoff()

    await asyncio.sleep(1)
    # To fly drone 20m above the ground plane
    flying_alt = absolute_altitude + 20.0
    # goto_location() takes Absolute MSL altitude
    print_(f"-- Going to {TARGET[0]}, {TARGET[1]} at {flying_alt:.1f} m AMSL")  # PORTING: step
    await action.goto_location(TARGET[0], TARGET[1], flying_alt, 0)

    while True:
        print("Staying connected, press Ctrl-C to exit")
        # PORTING (acceptance): leave the loop once there, instead of never.
        d = metres_between(watch.lat, watch.lon, *TARGET)
        print_.note = f"{d:.0f} m from the target, {watch.abs_alt - flying_alt:+.1f} m in alt"
        if d < ARRIVED_M and abs(watch.abs_alt - flying_alt) < 3.0:
            return f"arrived: {print_.note}; {watch.summary()}"
        if not watch.armed and watch.was_armed:
            raise Stop(f"the vehicle disarmed on the way ({watch.summary()})")
        await asyncio.sleep(1)


if __name__ == "__main__":
    main_async(run, __doc__, timeout_s=120.0)
