"""One interface for the vehicle's physics, and the paper's plant behind it.

The autopilot only calls what :class:`PlantBackend` declares, so the paper's model and
JSBSim's quadrotor (:mod:`sim_bridge.jsbsim_plant`) are interchangeable; the conformance
test in tests/test_plant_backends.py holds both to it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from quadmrac_offboard.common.config import ExperimentConfig, InitialConfig, PlantConfig
from quadmrac_offboard.common.jit import entry_for
from sim_bridge import rng as rng_mod
from sim_bridge.disturbances import N_DR, measure, noise_model
from sim_bridge.dynamics import (
    MODEL_DECENTRALIZED,
    N_X,
    PL_ETA1,
    PL_G,
    PL_JX,
    PL_JY,
    PL_JZ,
    PL_MASS,
    PL_MODEL,
    PL_TAU_M,
    X_W,
    control_effectiveness,
    hover_rotor_speed,
    plant_vector,
    refresh_derived,
    rotor_speed_command,
)
from sim_bridge.inner_loops import (
    IL_ATT_P,
    IL_F_MAX,
    IL_G,
    IL_LAMBDA,
    IL_LAND_V,
    IL_MASS,
    IL_RATE_I,
    IL_RATE_MAX,
    IL_RATE_P,
    IL_TAU_MAX,
    N_IL,
    N_IS,
    N_SP,
    fly,
    load_setpoint,
)
from sim_bridge.position_control import N_PC, N_PS
from sim_bridge.stepping import draws_at
from sim_bridge.translation import (
    HP_DRAG,
    HP_GUST_A,
    HP_GUST_STD,
    HP_WIND,
    N_HP,
    N_HX,
    collective_thrust,
)

GUST_STREAM = 0x6057  # the gusts' own random stream (flight n: GUST_STREAM + n)

PREFLIGHT_STREAM = 0x7FFF  # noise stream while disarmed; flight n uses stream n - 1


class PlantBackend(Protocol):
    """What the autopilot needs from a physics engine."""

    name: str
    dt: float  # physics step (s)

    def reset(self, stream: int) -> None:
        """Back to the configured initial state, random stream ``stream`` restarted."""

    def step(self, kind: int, sp: np.ndarray, n: int) -> bool:
        """n physics steps under set-point kind/values; False if the state blew up."""

    def truth(self) -> np.ndarray:
        """[φ, φ̇, θ, θ̇, ψ, ψ̇, z, ż] (rad, rad/s, m up, m/s up)."""

    def measurement(self) -> np.ndarray:
        """The same with the sensor noise model applied."""

    def horizontal(self) -> np.ndarray:
        """[north, east, v_north, v_east] (m, m/s), NED from the take-off point."""

    def set_position_control(self, pc: np.ndarray) -> None:
        """The position controller's parameters (sim_bridge.position_control PC_*)."""

    def reset_position_control(self) -> None:
        """Clear the position controller's integrators (a new flight, a new controller)."""

    def thrust_n(self) -> float:
        """Total rotor thrust now (N)."""

    def rotor_speeds(self) -> np.ndarray:
        """Rotor speeds (rad/s)."""

    def hover_thrust_n(self) -> float:
        """Thrust that balances the weight (N)."""

    def set_physical(self, name: str, value: float) -> None:
        """Change a physical parameter in flight (mass_kg, jx_kgm2, jy_kgm2, jz_kgm2,
        motorN_efficiency for N = 1..4); ValueError if this backend cannot."""


def plant_from_config(p: PlantConfig) -> np.ndarray:
    """The plant parameter vector of a [plant] config section."""
    return plant_vector(
        mass_kg=p.mass_kg,
        arm_m=p.arm_m,
        jx_kgm2=p.jx_kgm2,
        jy_kgm2=p.jy_kgm2,
        jz_kgm2=p.jz_kgm2,
        g_mps2=p.g_mps2,
        thrust_coeff=p.thrust_coeff,
        drag_coeff=p.drag_coeff,
        rotor_inertia_kgm2=p.rotor_inertia_kgm2,
        rotor_min_rad_s=p.rotor_min_rad_s,
        rotor_max_rad_s=p.rotor_max_rad_s,
        motor_tau_s=p.motor_tau_s,
        model=p.model,
        gyroscopic=p.gyroscopic,
        ground=p.ground,
    )


def noise_stds(cfg: ExperimentConfig) -> tuple[np.ndarray, np.ndarray]:
    """Standard deviations of ζ (6: angle and rate row per axis) and of the sensor noise
    (8, in measurement order)."""
    pz, s = cfg.perturbation, cfg.sensor
    zeta_std = np.array([pz.angle_std, pz.rate_std] * 3)
    sens_std = np.array([s.angle_std_rad, s.rate_std_rad_s] * 3 + [s.z_std_m, s.vz_std_mps])
    sens_std[0:6:2] *= np.asarray(s.angle_axis_scale)
    return zeta_std, sens_std


def noise_model_of(cfg: ExperimentConfig, dt: float) -> np.ndarray:
    """The noise model vector (sim_bridge.disturbances NM_*) of a config at physics step
    dt: ζ and sensor-noise standard deviations, ζmax, the hold periods in steps."""
    zeta_std, sens_std = noise_stds(cfg)
    return noise_model(
        zeta_std,
        cfg.perturbation.zeta_max,
        steps_of(cfg.perturbation.hold_s, dt),
        sens_std,
        steps_of(cfg.sensor.hold_s, dt),
    )


def initial_state(ini: InitialConfig, pl: np.ndarray) -> np.ndarray:
    """The plant state at t = 0 of a flight or batch run."""
    x0 = np.zeros(N_X)
    x0[0], x0[2], x0[4] = ini.attitude_rad
    x0[1], x0[3], x0[5] = ini.rates_rad_s
    x0[6], x0[7] = ini.z_m, ini.vz_mps
    if ini.hover_rotors:
        x0[X_W : X_W + 4] = hover_rotor_speed(pl)
    return x0


def inner_loop_vector(cfg: ExperimentConfig, lam: np.ndarray) -> np.ndarray:
    """Inner-loop parameters from the vehicle config and the control effectiveness Λ."""
    v = cfg.vehicle
    il = np.zeros(N_IL)
    il[IL_ATT_P : IL_ATT_P + 3] = v.attitude_p
    il[IL_RATE_P : IL_RATE_P + 3] = v.rate_p
    il[IL_RATE_I : IL_RATE_I + 3] = v.rate_i
    il[IL_RATE_MAX : IL_RATE_MAX + 3] = v.rate_max
    il[IL_LAMBDA : IL_LAMBDA + 3] = lam
    il[IL_TAU_MAX : IL_TAU_MAX + 3] = v.torque_max
    il[IL_F_MAX] = v.thrust_max_n
    il[IL_MASS] = cfg.plant.mass_kg
    il[IL_G] = cfg.plant.g_mps2
    il[IL_LAND_V] = v.land_speed_mps
    return il


def steps_of(period: float, dt: float) -> int:
    return max(1, round(period / dt))


def horizontal_vector(p: PlantConfig, dt: float) -> np.ndarray:
    """The translation's parameters (sim_bridge.translation HP_*) of a [plant] section."""
    hp = np.zeros(N_HP)
    hp[HP_DRAG] = p.drag_xy_ns_m / p.mass_kg
    hp[HP_WIND : HP_WIND + 2] = p.wind_ned_mps
    hp[HP_GUST_STD] = p.gust_std_mps
    hp[HP_GUST_A] = float(np.exp(-dt / p.gust_tau_s))
    return hp


class PaperPlant:
    """Equations (9)-(12) with mixing (8), ζ and sensor noise: the batch kernel's stepping."""

    name = "paper"

    def __init__(self, cfg: ExperimentConfig) -> None:
        p = cfg.plant
        self.cfg = cfg
        self.dt = cfg.run.dt_s
        self.pl = plant_from_config(p)
        self.il = inner_loop_vector(cfg, control_effectiveness(self.pl))
        self.ist = np.zeros(N_IS)
        self.inner_every = steps_of(cfg.vehicle.inner_period_s, self.dt)
        self.nm = noise_model_of(cfg, self.dt)
        self.x0 = initial_state(cfg.initial, self.pl)
        self.x = self.x0.copy()
        self.u = np.zeros(4)
        self.work = np.zeros((6, N_X))
        self.dr = np.zeros(N_DR)
        self._meas = np.zeros(8)
        self.k = 0
        self._sp = np.zeros(N_SP)
        self.hx = np.zeros(N_HX)
        self.hp = horizontal_vector(p, self.dt)
        self.ws = np.zeros(4)
        self.pc = np.zeros(N_PC)
        self.ps = np.zeros(N_PS)
        self.att = np.zeros(4)
        self.pos_every = steps_of(cfg.vehicle.position_period_s, self.dt)
        self._fly: Callable[..., int] | None = None
        self._load: Callable[..., None] = load_setpoint
        self._head: tuple[object, ...] = ()
        self.reset(PREFLIGHT_STREAM)

    def reset(self, stream: int) -> None:
        self.x[:] = self.x0
        self.k = 0
        self.ist[:] = 0.0
        self.rng = rng_mod.new_state(self.cfg.run.seed, stream)
        draws_at(0, self.rng, self.nm, self.dr)
        self.hx[:] = 0.0
        self.grng = rng_mod.new_state(self.cfg.run.seed, GUST_STREAM + stream)
        self.ps[:] = 0.0
        self._tail: tuple[object, ...] | None = None  # _fly_tail(), taken again after a reset

    def set_position_control(self, pc: np.ndarray) -> None:
        self.pc[:] = pc

    def reset_position_control(self) -> None:
        self.ps[:] = 0.0

    def horizontal(self) -> np.ndarray:
        return self.hx[:4].copy()

    def _fly_head(self) -> tuple[object, ...]:
        """fly's arguments between the kind and n (arrays never replaced)."""
        return (self._sp, self.il, self.ist, self.inner_every, self.pl, self.x, self.u)

    def _fly_tail(self) -> tuple[object, ...]:
        """fly's arguments after k (the generators are new arrays after a reset)."""
        return (
            self.dt,
            self.work,
            self.rng,
            self.nm,
            self.dr,
            self.hx,
            self.hp,
            self.grng,
            self.ws,
            self.pc,
            self.ps,
            self.pos_every,
            self.att,
        )

    def step(self, kind: int, sp: np.ndarray, n: int) -> bool:
        if self._fly is None:
            # the compiled entry points: these arguments keep their types (every array the
            # plant's own, assigned in __init__ and reset with the same dtypes), so the
            # dispatcher's matching of 23 argument types is skipped (common/jit.py)
            self._head = self._fly_head()
            self._fly = entry_for(fly, (1, *self._head, 1, self.k, *self._fly_tail()))
            self._load = entry_for(load_setpoint, (self._sp, self._sp))
        self._load(self._sp, np.asarray(sp, dtype=np.float64))
        tail = self._tail
        if tail is None:  # after a reset
            tail = self._tail = self._fly_tail()
        k = self._fly(int(kind), *self._head, int(n), self.k, *tail)
        if k < 0:
            return False
        self.k = int(k)
        return True

    def truth(self) -> np.ndarray:
        return self.x[:8].copy()

    def measurement(self) -> np.ndarray:
        measure(self.x, self.dr, self._meas)
        return self._meas.copy()

    def thrust_n(self) -> float:
        # compiled: the battery model asks every advance (the rotors' efficiencies in)
        return collective_thrust(self.pl, self.x, self.u, self.ws)

    def rotor_speeds(self) -> np.ndarray:
        if self.pl[PL_TAU_M] > 0.0:
            return self.x[X_W : X_W + 4].copy()
        w = np.zeros(4)  # no motor lag: the rotors are at their command
        rotor_speed_command(self.pl, self.u, w)
        return w

    def hover_thrust_n(self) -> float:
        return float(self.pl[PL_MASS] * self.pl[PL_G])

    def set_physical(self, name: str, value: float) -> None:
        idx = {"mass_kg": PL_MASS, "jx_kgm2": PL_JX, "jy_kgm2": PL_JY, "jz_kgm2": PL_JZ}
        idx.update({f"motor{i + 1}_efficiency": PL_ETA1 + i for i in range(4)})
        if name not in idx:
            raise ValueError(f"unknown physical parameter {name!r}; known: {sorted(idx)}")
        if name.endswith("_efficiency") and self.pl[PL_MODEL] == MODEL_DECENTRALIZED:
            raise ValueError(f"{name}: the decentralized model (18)-(20) has no rotors")
        self.pl[idx[name]] = value
        refresh_derived(self.pl)
        self.il[IL_LAMBDA : IL_LAMBDA + 3] = control_effectiveness(self.pl)
        self.il[IL_MASS] = self.pl[PL_MASS]
