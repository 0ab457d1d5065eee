"""MAVSDK-Python examples/telemetry.py ported to mavsdk 4.x, extended as the acceptance
brief asks: besides the example's battery, gps_info, in_air and position printers it prints
attitude, flight_mode and health, and runs for a few seconds instead of forever.

Every porting change is marked PORTING; print() is print_(), the step log that names where
the program stopped. Acceptance: every stream delivered within the window, and GPS info shows
a 3D fix (PX4 SITL's simulated GPS has one a few seconds after boot).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
from collections import Counter
from typing import Any

from mavsdk.asyncio.plugins.telemetry import FixType, TelemetryAsync

from tests.clients.common import Progress, Stop, connect, health_text, main_async

# Enable INFO level logging by default so that INFO messages are shown
logging.basicConfig(level=logging.INFO)

WINDOW_S = 5.0  # PORTING: the example runs until Ctrl-C; the brief: "for a few seconds"
seen: Counter[str] = Counter()  # acceptance bookkeeping, not in the example
last: dict[str, Any] = {}


async def run(args: argparse.Namespace, print_: Progress) -> str:
    # Init the drone
    # PORTING: System() + connect(); a 4.x System exists once the autopilot is heard, so
    # there is a wait for it here that the example does not need (common.connect).
    print_("Waiting for drone to connect...")
    _mavsdk, drone = await connect(args.url, print_)
    telemetry = TelemetryAsync(drone)  # PORTING: drone.telemetry -> TelemetryAsync(drone)

    # Start the tasks
    print_(f"Reading telemetry for {WINDOW_S:g} s")
    _tasks = [
        asyncio.create_task(print_battery(telemetry)),
        asyncio.create_task(print_gps_info(telemetry)),
        asyncio.create_task(print_in_air(telemetry)),
        asyncio.create_task(print_position(telemetry)),
        # Added by the brief: attitude, flight mode, health.
        asyncio.create_task(print_attitude(telemetry)),
        asyncio.create_task(print_flight_mode(telemetry)),
        asyncio.create_task(print_health(telemetry)),
    ]

    # Keep the program running indefinitely
    # PORTING: exit_event.wait() -> a WINDOW_S window.
    await asyncio.sleep(WINDOW_S)

    print_("Checking what arrived")
    wanted = ("battery", "gps_info", "in_air", "position", "attitude", "flight_mode", "health")
    missing = [k for k in wanted if not seen[k]]
    counts = ", ".join(f"{k} {seen[k]}" for k in wanted)
    if missing:
        raise Stop(f"no {', '.join(missing)} in {WINDOW_S:g} s (samples: {counts})")
    gps = last["gps_info"]
    if gps.fix_type < FixType.FIX_3D:
        raise Stop(f"GPS info without a 3D fix: {gps.fix_type.name}, {gps.num_satellites} sats")
    return f"samples: {counts}"


def _note(key: str, value: Any) -> None:
    seen[key] += 1
    last[key] = value


# PORTING: drone.telemetry.X() -> telemetry.subscribe_X() in each printer below.
async def print_battery(telemetry: TelemetryAsync) -> None:
    async for battery in telemetry.subscribe_battery():
        _note("battery", battery)
        print(f"Battery: {battery.remaining_percent}")


async def print_gps_info(telemetry: TelemetryAsync) -> None:
    async for gps_info in telemetry.subscribe_gps_info():
        _note("gps_info", gps_info)
        print(f"GPS info: {gps_info}")


async def print_in_air(telemetry: TelemetryAsync) -> None:
    async for in_air in telemetry.subscribe_in_air():
        _note("in_air", in_air)
        print(f"In air: {in_air}")


async def print_position(telemetry: TelemetryAsync) -> None:
    async for position in telemetry.subscribe_position():
        _note("position", position)
        print(position)


async def print_attitude(telemetry: TelemetryAsync) -> None:
    async for attitude in telemetry.subscribe_attitude_euler():
        _note("attitude", attitude)
        print(f"Attitude: {attitude}")


async def print_flight_mode(telemetry: TelemetryAsync) -> None:
    async for flight_mode in telemetry.subscribe_flight_mode():
        _note("flight_mode", flight_mode)
        print(f"FlightMode: {flight_mode.name}")


async def print_health(telemetry: TelemetryAsync) -> None:
    async for health in telemetry.subscribe_health():
        _note("health", health)
        print(health_text(health))


if __name__ == "__main__":
    # Start the main function
    main_async(run, __doc__, timeout_s=30.0)
