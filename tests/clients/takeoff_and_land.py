"""MAVSDK-Python examples/takeoff_and_land.py ported to mavsdk 4.x, logic unchanged.

Prints STATUSTEXTs, waits for a global position and home, arms, takes off, waits 10 s,
lands. Every porting change is marked PORTING; print() is print_(), the step log that names
where the program stopped.
Acceptance (after the example's steps): the vehicle climbed to at least 1.5 m (PX4 takes off
to MIS_TAKEOFF_ALT, 2.5 m by default) and was in AUTO.LAND (LAND) after land().
"""

from __future__ import annotations

import argparse
import asyncio
import logging

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from tests.clients.common import (
    Progress,
    Watch,
    connect,
    main_async,
    until,
    wait_global_position,
)

# Enable INFO level logging by default so that INFO messages are shown
logging.basicConfig(level=logging.INFO)


async def run(args: argparse.Namespace, print_: Progress) -> str:
    # PORTING: the example starts print_status_text before waiting for the connection; in
    # 4.x the telemetry plugin needs the System, so it starts right after the connection.
    print_("Waiting for drone to connect...")
    # PORTING: System() + connect() + core.connection_state() -> common.connect (see there).
    _mavsdk, drone = await connect(args.url, print_)
    print_("-- Connected to drone!")
    # PORTING: plugins are objects over the System, not attributes of it.
    action, telemetry = ActionAsync(drone), TelemetryAsync(drone)
    # PORTING: print_status_text(drone) is the Watch's status_text feed (same printout).
    watch = Watch(telemetry, print_).start()  # also the acceptance observer

    print_("Waiting for drone to have a global position estimate...")
    # PORTING: telemetry.health() -> telemetry.subscribe_health() (in common).
    await wait_global_position(telemetry, print_, args.no_health_gate)
    print_("-- Global position estimate OK")

    print_("-- Arming")
    await action.arm()

    print_("-- Taking off")
    await action.takeoff()

    await asyncio.sleep(10)

    print_("-- Landing")
    await action.land()

    # Acceptance (not in the example): the flight mode after land(), and the climb.
    land = await until(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.LAND, 3.0)
    watch.check(watch.max_rel_alt > 1.5, "the vehicle did not climb 1.5 m in the 10 s")
    watch.check(land is not None, "HEARTBEAT did not show LAND within 3 s of land()")
    return watch.summary()


if __name__ == "__main__":
    main_async(run, __doc__, timeout_s=60.0)
