"""MAVSDK-Python examples/mission.py ported to mavsdk 4.x, logic unchanged.

Uploads the example's three waypoints (25 m up, about 35 m from PX4 SITL's default home,
which is also quadmrac sim's home) with return-to-launch after the mission, waits for a
global position, arms, starts the mission and returns once the vehicle has been in the air
and landed again. Every porting change is marked PORTING; print() is print_(), the step log
that names where the program stopped.
Acceptance (after the example's steps): mission progress reached its last item.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
from collections.abc import Sequence

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from tests.clients.common import Progress, Watch, connect, main_async, wait_global_position

# Enable INFO level logging by default so that INFO messages are shown
logging.basicConfig(level=logging.INFO)

progress_seen: list[tuple[int, int]] = []  # acceptance bookkeeping, not in the example


def item(lat: float, lon: float) -> MissionItem:
    """PORTING: the example spells out the same constructor call three times."""
    return MissionItem(
        lat,
        lon,
        25,
        10,
        True,
        float("nan"),
        float("nan"),
        MissionItem.CameraAction.NONE,
        float("nan"),
        float("nan"),
        float("nan"),
        float("nan"),
        float("nan"),
        MissionItem.VehicleAction.NONE,
    )


async def run(args: argparse.Namespace, print_: Progress) -> str:
    print_("Waiting for drone to connect...")
    # PORTING: System() + connect() + core.connection_state() -> common.connect (see there).
    _mavsdk, drone = await connect(args.url, print_)
    print_("-- Connected to drone!")
    # PORTING: plugins are objects over the System, not attributes of it.
    action, mission, telemetry = ActionAsync(drone), MissionAsync(drone), TelemetryAsync(drone)
    watch = Watch(telemetry, print_).start()  # acceptance observer, not in the example

    print_mission_progress_task = asyncio.ensure_future(print_mission_progress(mission))

    running_tasks = [print_mission_progress_task]
    termination_task = asyncio.ensure_future(observe_is_in_air(telemetry, running_tasks))

    mission_items = []
    mission_items.append(item(47.398039859999997, 8.5455725400000002))
    mission_items.append(item(47.398036222362471, 8.5450146439425509))
    mission_items.append(item(47.397825620791885, 8.5450092830163271))

    mission_plan = MissionPlan(mission_items)

    await mission.set_return_to_launch_after_mission(True)

    print_("-- Uploading mission")
    await mission.upload_mission(mission_plan)

    print_("Waiting for drone to have a global position estimate...")
    # PORTING: telemetry.health() -> telemetry.subscribe_health() (in common).
    await wait_global_position(telemetry, print_, args.no_health_gate)
    print_("-- Global position estimate OK")

    print_("-- Arming")
    await action.arm()

    print_("-- Starting mission")
    await mission.start_mission()

    # PORTING: a step line for the wait, so a stop here is named.
    print_("-- Waiting for the mission to end (in air, then landed)")
    await termination_task

    last = progress_seen[-1] if progress_seen else (0, 0)
    watch.check(
        last[1] >= 3 and last[0] >= last[1],
        f"mission progress ended at {last[0]}/{last[1]}, not at its last item",
    )
    return f"progress {last[0]}/{last[1]}; {watch.summary()}"


async def print_mission_progress(mission: MissionAsync) -> None:
    # PORTING: drone.mission.mission_progress() -> mission.subscribe_mission_progress()
    async for mission_progress in mission.subscribe_mission_progress():
        progress_seen.append((mission_progress.current, mission_progress.total))
        print(f"Mission progress: {mission_progress.current}/{mission_progress.total}")


async def observe_is_in_air(
    telemetry: TelemetryAsync, running_tasks: Sequence[asyncio.Future[None]]
) -> None:
    """Monitors whether the drone is flying or not and
    returns after landing"""

    was_in_air = False

    # PORTING: drone.telemetry.in_air() -> telemetry.subscribe_in_air()
    async for is_in_air in telemetry.subscribe_in_air():
        if is_in_air:
            was_in_air = is_in_air

        if was_in_air and not is_in_air:
            for task in running_tasks:
                task.cancel()
                try:  # noqa: SIM105 (the example's code)
                    await task
                except asyncio.CancelledError:
                    pass
            # PORTING: get_event_loop() -> get_running_loop() (same loop, inside a coroutine)
            await asyncio.get_running_loop().shutdown_asyncgens()

            return


if __name__ == "__main__":
    main_async(run, __doc__, timeout_s=180.0)
