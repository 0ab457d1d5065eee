"""The real ``mavsdk`` package (its bundled native core, over real UDP) connects to
``quadmrac sim``, reads its telemetry, arms it, flies it in OFFBOARD with set_attitude,
set_attitude_rate and set_actuator_control, stops offboard, lands and disarms it."""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator
from typing import Any, TypeVar

import pytest

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import (  # noqa: E402
    ActuatorControl,
    ActuatorControlGroup,
    Attitude,
    AttitudeRate,
    OffboardAsync,
)
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync  # noqa: E402

from tests.sim_process import SimProcess  # noqa: E402

T = TypeVar("T")
# Normalised hover thrust of the simulator's default vehicle (configs/px4.toml: full thrust
# twice the weight, MPC_THR_HOVER 0.5). The take-off runs above it, the rest a little
# below, so the vehicle stays low and lands fast.
HOVER = 0.5


async def first(gen: AsyncIterator[T], limit_s: float = 5.0) -> T:
    async def one() -> T:
        async for v in gen:
            return v
        raise AssertionError("stream ended")

    return await asyncio.wait_for(one(), limit_s)


async def until(gen: AsyncIterator[T], ok: Any, limit_s: float, what: str) -> T:
    async def scan() -> T:
        async for v in gen:
            if ok(v):
                return v
        raise AssertionError("stream ended")

    try:
        return await asyncio.wait_for(scan(), limit_s)
    except TimeoutError:
        raise AssertionError(f"timed out waiting for {what}") from None


async def fly(sim_proc: SimProcess) -> dict[str, Any]:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{sim_proc.client_port}")
        system = await m.first_autopilot(30.0)
        assert system is not None, "MAVSDK found no autopilot"
        assert await system.has_autopilot() and await system.is_connected()
        tel, act, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)

        # Telemetry: every topic MAVSDK feeds from the vehicle's streams.
        e = await first(tel.subscribe_attitude_euler())
        q = await first(tel.subscribe_attitude_quaternion())
        assert math.isfinite(e.roll_deg) and abs(q.w**2 + q.x**2 + q.y**2 + q.z**2 - 1) < 1e-4
        pos = await first(tel.subscribe_position())
        home = await first(tel.subscribe_home(), limit_s=10)
        assert abs(pos.latitude_deg - home.latitude_deg) < 1e-5
        assert (await first(tel.subscribe_health())).is_armable
        assert await first(tel.subscribe_armed()) is False
        assert await first(tel.subscribe_landed_state()) == LandedState.ON_GROUND
        assert await first(tel.subscribe_battery()) is not None

        # Offboard with set_attitude: MAVSDK streams the setpoint at 20 Hz from the first
        # set_* call; the vehicle takes OFFBOARD after 1 s of stream (the PX4 docs' rule).
        await off.set_attitude(Attitude(0.0, 0.0, 0.0, HOVER + 0.1))
        await asyncio.sleep(1.3)
        await act.arm()
        await off.start()
        assert await off.is_active()
        await until(tel.subscribe_flight_mode(), lambda v: v == FlightMode.OFFBOARD, 5, "OFFBOARD")
        await until(tel.subscribe_in_air(), bool, 10, "take-off")
        await off.set_attitude(Attitude(8.0, 0.0, 0.0, HOVER - 0.02))
        rolled = await until(
            tel.subscribe_attitude_euler(), lambda v: v.roll_deg > 6.0, 5, "roll to 8 deg"
        )

        # set_attitude_rate: a yaw rate of 30 deg/s turns the heading.
        await off.set_attitude(Attitude(0.0, 0.0, 0.0, HOVER - 0.02))
        await asyncio.sleep(0.5)
        await off.set_attitude_rate(AttitudeRate(0.0, 0.0, 30.0, HOVER - 0.02))
        yaw_rate = await until(
            tel.subscribe_attitude_angular_velocity_body(),
            lambda v: v.yaw_rad_s > math.radians(20),
            5,
            "yaw rate 30 deg/s",
        )

        # set_actuator_control: group 0 torques and thrust straight to the plant.
        await off.set_actuator_control(
            ActuatorControl([ActuatorControlGroup([0.0, 0.0, 0.0, HOVER - 0.02] + [0.0] * 4)])
        )
        await asyncio.sleep(1.0)
        alt = await first(tel.subscribe_position())

        await off.stop()
        hold = await until(
            tel.subscribe_flight_mode(), lambda v: v != FlightMode.OFFBOARD, 5, "leave OFFBOARD"
        )
        await act.land()
        await until(tel.subscribe_landed_state(), lambda v: v == LandedState.ON_GROUND, 40, "land")
        # PX4 disarms itself after landing (COM_DISARM_LAND); MAVSDK's disarm also works.
        armed = await first(tel.subscribe_armed())
        if armed:
            await act.disarm()
        await until(tel.subscribe_armed(), lambda v: v is False, 10, "disarm")
        return {
            "roll_deg": rolled.roll_deg,
            "yaw_rate": yaw_rate.yaw_rad_s,
            "rel_alt_m": alt.relative_altitude_m,
            "hold": hold,
        }


def test_mavsdk_flies_the_vehicle(sim_proc: SimProcess) -> None:
    out = asyncio.run(asyncio.wait_for(fly(sim_proc), 120))
    rep = sim_proc.stop()
    assert out["rel_alt_m"] > 0.3, out
    assert out["hold"] == FlightMode.HOLD, out  # offboard stop: PX4 falls back to Hold
    kinds = [e["kind"] for e in rep["events"]]
    assert "armed" in kinds and "disarmed" in kinds, kinds
    assert rep["handled"].get("SET_ATTITUDE_TARGET", 0) > 20
    assert rep["handled"].get("SET_ACTUATOR_CONTROL_TARGET", 0) > 10
    # What MAVSDK sent that the vehicle did not act on, by reason: nothing it needed.
    assert not any(k.startswith("error handling") for k in rep["rejected"]), rep["rejected"]
