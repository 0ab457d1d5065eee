"""Conformance of the plant backends (the paper's model and JSBSim's F450) to the one
interface the autopilot uses: same state convention, same set-point kinds, same signs,
seeded and repeatable. Bounds are loose on purpose: the two vehicles differ in mass,
inertia and actuators; what must agree is the behaviour the autopilot relies on."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from quadmrac_offboard.common.config import ExperimentConfig
from sim_bridge.inner_loops import SP_ACTUATOR, SP_ATTITUDE, SP_HOLD, SP_LAND, SP_OFF, SP_RATES
from sim_bridge.plant_backend import PaperPlant, PlantBackend

pytest.importorskip("jsbsim")
from sim_bridge.jsbsim_plant import JsbsimPlant

BACKENDS: dict[str, Callable[[ExperimentConfig], PlantBackend]] = {
    "paper": PaperPlant,
    "jsbsim": JsbsimPlant,
}


@pytest.fixture(params=sorted(BACKENDS))
def plant(request: pytest.FixtureRequest, paper_cfg: ExperimentConfig) -> PlantBackend:
    # Start on the ground at rest, as the vehicle does before arming; no ζ perturbation so
    # both backends see the same (deterministic) world.
    cfg = paper_cfg.replace(
        initial__attitude_rad=[0.0, 0.0, 0.0],
        initial__rates_rad_s=[0.0, 0.0, 0.0],
        perturbation__angle_std=0.0,
        perturbation__rate_std=0.0,
    )
    p = BACKENDS[request.param](cfg)
    p.reset(0)
    return p


def secs(p: PlantBackend, s: float) -> int:
    return max(1, round(s / p.dt))


def test_interface_shapes_and_rest(plant: PlantBackend) -> None:
    x = plant.truth()
    assert x.shape == (8,) and np.all(np.isfinite(x))
    assert abs(x[6]) < 0.01 and np.allclose(x[[0, 1, 2, 3, 5, 7]], 0.0, atol=1e-6)
    assert plant.measurement().shape == (8,)
    assert plant.rotor_speeds().shape == (4,)
    assert 5.0 < plant.hover_thrust_n() < 50.0
    # Off: the motors give nothing and the vehicle stays on the ground.
    assert plant.step(SP_OFF, np.zeros(4), secs(plant, 1.0))
    assert abs(plant.truth()[6]) < 0.01 and plant.thrust_n() < 1e-6


def test_hold_climbs_to_setpoint_and_stays(plant: PlantBackend) -> None:
    assert plant.step(SP_HOLD, np.array([1.0, 0.0, 0.0, 0.0]), secs(plant, 8.0))
    x = plant.truth()
    assert abs(x[6] - 1.0) < 0.15, x  # the hold loop's tolerance after 8 s
    assert abs(x[7]) < 0.2 and abs(x[0]) < 0.02 and abs(x[2]) < 0.02
    assert abs(plant.thrust_n() - plant.hover_thrust_n()) < 0.1 * plant.hover_thrust_n()


def test_land_descends(plant: PlantBackend) -> None:
    plant.step(SP_HOLD, np.array([1.5, 0.0, 0.0, 0.0]), secs(plant, 6.0))
    z0 = plant.truth()[6]
    plant.step(SP_LAND, np.zeros(4), secs(plant, 1.0))
    assert plant.truth()[7] < -0.3 and plant.truth()[6] < z0


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_attitude_setpoint_sign_and_tracking(plant: PlantBackend, axis: int) -> None:
    plant.step(SP_HOLD, np.array([1.5, 0.0, 0.0, 0.0]), secs(plant, 5.0))
    sp = np.array([0.0, 0.0, 0.0, plant.hover_thrust_n()])
    sp[axis] = 0.15
    plant.step(SP_ATTITUDE, sp, secs(plant, 1.0))
    got = plant.truth()[2 * axis]
    assert abs(got - 0.15) < 0.03, f"axis {axis}: {got:.3f} rad for 0.15"


def test_rate_setpoint_turns_yaw(plant: PlantBackend) -> None:
    plant.step(SP_HOLD, np.array([1.5, 0.0, 0.0, 0.0]), secs(plant, 5.0))
    plant.step(SP_RATES, np.array([0.0, 0.0, 0.5, plant.hover_thrust_n()]), secs(plant, 1.0))
    assert abs(plant.truth()[5] - 0.5) < 0.1


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_actuator_torque_sign(plant: PlantBackend, axis: int) -> None:
    """A positive torque set-point accelerates the axis positively (same convention)."""
    plant.step(SP_HOLD, np.array([1.5, 0.0, 0.0, 0.0]), secs(plant, 5.0))
    rate0 = plant.truth()[2 * axis + 1]
    u = np.array([plant.hover_thrust_n(), 0.0, 0.0, 0.0])
    u[1 + axis] = 0.3 if axis < 2 else 0.05
    plant.step(SP_ACTUATOR, u, secs(plant, 0.1))
    assert plant.truth()[2 * axis + 1] - rate0 > 0.05


def test_seeded_and_repeatable(plant: PlantBackend) -> None:
    def run() -> np.ndarray:
        plant.reset(3)
        out = []
        for _ in range(50):
            plant.step(SP_HOLD, np.array([1.0, 0.0, 0.0, 0.0]), secs(plant, 0.02))
            out.append(plant.measurement())
        return np.array(out)

    a, b = run(), run()
    assert np.array_equal(a, b)
    plant.reset(4)
    plant.step(SP_HOLD, np.array([1.0, 0.0, 0.0, 0.0]), secs(plant, 0.02))
    assert not np.array_equal(plant.measurement(), a[0])  # another stream, other noise


def test_blow_up_is_reported_not_raised(plant: PlantBackend) -> None:
    ok = plant.step(SP_ACTUATOR, np.array([math.inf, 0.0, 0.0, 0.0]), 10)
    assert ok is False or np.all(np.isfinite(plant.truth()))


def test_translation_follows_the_thrust_vector(plant: PlantBackend) -> None:
    """Both backends move north when pitched nose-down and east when rolled right (NED,
    PX4's conventions), and the position controller flies both to a point."""
    from sim_bridge.inner_loops import N_SP, SP_TRAJECTORY
    from sim_bridge.position_control import TS_POS, TS_YAW, params_vector
    from sim_bridge.vehicle_params import make_table

    plant.step(SP_HOLD, np.array([1.5, 0.0, 0.0, 0.0]), secs(plant, 5.0))
    f = plant.hover_thrust_n() * 1.02
    plant.step(SP_ATTITUDE, np.array([0.1, -0.1, 0.0, f]), secs(plant, 1.5))
    h = plant.horizontal()
    assert h[0] > 0.3 and h[1] > 0.3 and h[2] > 0.3 and h[3] > 0.3, h
    assert isinstance(plant, PaperPlant | JsbsimPlant)  # the fixture's backends
    cfg = plant.cfg
    t = make_table(cfg, plant.dt, lambda n, v: None)
    fmax = cfg.vehicle.thrust_max_n
    plant.set_position_control(params_vector(t.value, fmax, plant.hover_thrust_n() / fmax))
    sp = np.full(N_SP, np.nan)
    sp[TS_POS : TS_POS + 3] = [-3.0, 2.0, -2.0]
    sp[TS_YAW] = 0.0
    plant.step(SP_TRAJECTORY, sp, secs(plant, 15.0))
    h, x = plant.horizontal(), plant.truth()
    assert abs(h[0] + 3.0) < 0.3 and abs(h[1] - 2.0) < 0.3 and abs(x[6] - 2.0) < 0.3, (h, x[6])
