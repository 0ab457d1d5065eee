"""MAVSDK-Python examples/failure_injection.py ported to mavsdk 4.x, logic unchanged.

Waits for a global position, sets SYS_FAILURE_EN = 1, arms, takes off, goes 20 m up with
goto_location, injects a GPS failure (SENSOR_GPS, OFF), waits 20 s, sets SYS_FAILURE_EN = 0.
Every porting change is marked PORTING; print() is print_(), the step log that names where
the program stopped.
Acceptance (after the example's steps): the vehicle climbed, and the GPS failure showed as
is_global_position_ok going false (PX4: the GPS stops publishing, the estimator loses its
global position, SYS_STATUS clears the GPS health bit).
"""

from __future__ import annotations

import argparse
import asyncio

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.failure import FailureAsync, FailureType, FailureUnit
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from tests.clients.common import Progress, Watch, connect, main_async, wait_global_position

global_ok_after_injection: list[bool] = []  # acceptance bookkeeping, not in the example


async def run(args: argparse.Namespace, print_: Progress) -> str:
    print_("Waiting for drone to connect...")
    # PORTING: System() + connect() + core.connection_state() -> common.connect (see there).
    _mavsdk, drone = await connect(args.url, print_)
    print_("-- Connected to drone!")
    # PORTING: plugins are objects over the System, not attributes of it.
    action, telemetry = ActionAsync(drone), TelemetryAsync(drone)
    param, failure = ParamAsync(drone), FailureAsync(drone)
    watch = Watch(telemetry, print_).start()  # acceptance observer, not in the example

    print_("Waiting for drone to have a global position estimate...")
    # PORTING: telemetry.health() -> telemetry.subscribe_health() (in common).
    await wait_global_position(telemetry, print_, args.no_health_gate)
    print_("-- Global position estimate OK")

    print_("-- Enabling failure injection")
    await param.set_param_int("SYS_FAILURE_EN", 1)

    print_("-- Arming")
    await action.arm()

    print_("-- Taking off")
    await action.takeoff()

    await asyncio.sleep(5)

    goto_lat = 0.0
    goto_lon = 0.0
    goto_alt = 0.0
    # PORTING: drone.telemetry.position() -> telemetry.subscribe_position()
    async for position in telemetry.subscribe_position():
        # Only need position once
        if position.latitude_deg and position.longitude_deg:
            goto_lat = position.latitude_deg
            goto_lon = position.longitude_deg
            goto_alt = position.absolute_altitude_m
            break

    print_("-- Flying up")
    flying_alt = goto_alt + 20.0  # To fly drone 20m above the ground plane
    await action.goto_location(goto_lat, goto_lon, flying_alt, 0)

    await asyncio.sleep(5)

    print_("-- Injecting GPS failure")
    await failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, instance=0)
    health_task = asyncio.ensure_future(watch_global_ok(telemetry))  # acceptance

    print_("-- Waiting 20s before exiting script...")
    await asyncio.sleep(20)

    print_("-- Disabling failure injection")
    await param.set_param_int("SYS_FAILURE_EN", 0)

    health_task.cancel()
    watch.check(watch.max_rel_alt > 1.5, "the vehicle did not climb 1.5 m")
    watch.check(
        False in global_ok_after_injection,
        "is_global_position_ok stayed true for 20 s after the GPS failure",
    )
    return watch.summary()


async def watch_global_ok(telemetry: TelemetryAsync) -> None:
    async for health in telemetry.subscribe_health():
        global_ok_after_injection.append(bool(health.is_global_position_ok))


if __name__ == "__main__":
    main_async(run, __doc__, timeout_s=90.0)
