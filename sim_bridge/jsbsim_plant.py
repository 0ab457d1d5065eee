"""JSBSim's bundled F450 quadrotor behind :class:`~sim_bridge.plant_backend.PlantBackend`.

The autopilot's inner loops give u = [F, u_φ, u_θ, τ_ψ] in the paper's convention (N, N,
N, N m; roll and pitch torque = arm × u); this backend mixes it to four rotor thrusts for
the F450's X frame and turns each thrust into a throttle through a static thrust curve
measured once, at start-up, with the vehicle held down (JSBSim's ``forces/hold-down``).
Throttles go in through the F450's external ESC inputs ``fcs/cmd{FR,AL,FL,AR}_ext_nd``.
Mass and inertia come from the F450's Mass.xml, not from the [plant] section; the paper's
ζ perturbation is not applied (JSBSim brings its own aerodynamics); the sensor noise of
the [sensor] section is.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from quadmrac_offboard.common.config import ExperimentConfig
from sim_bridge.geo import MapProjection
from sim_bridge.inner_loops import (
    IL_F_MAX,
    IL_MASS,
    IL_TAU_MAX,
    N_IS,
    N_SP,
    SP_ACTUATOR,
    SP_ATTITUDE,
    SP_OFF,
    SP_TRAJECTORY,
    inner_u,
)
from sim_bridge.plant_backend import PREFLIGHT_STREAM, inner_loop_vector, noise_stds, steps_of
from sim_bridge.position_control import N_PC, N_PS, position_control

FT = 0.3048
LBF = 4.4482216
SLUG_FT2 = 1.3558179
LBFFT = 1.3558179
ROTORS = ("FR", "AL", "FL", "AR")  # the F450's engine order 0..3
JSBSIM_DT = 0.001  # JSBSim's own step: 1 kHz (its models are not meant for the paper's 5 kHz)
CURVE_POINTS = 21


@contextmanager
def _quiet_stdout() -> Iterator[None]:
    """JSBSim prints its banner and warnings about the F450's files (a format-version notice,
    sensor properties it cannot tie) on fds 1 and 2, where `quadmrac sim` writes its report;
    send them to /dev/null while the model loads. Load failures raise our own error."""
    import ctypes

    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = (os.dup(1), os.dup(2))
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        libc.fflush(None)  # C++ buffers what it printed; drop it before the fds come back
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(null)
        os.close(saved[0])
        os.close(saved[1])


def _load_f450(home: tuple[float, float, float]) -> Any:
    import jsbsim

    with _quiet_stdout():
        fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir())
        fdm.set_debug_level(0)
        if not fdm.load_model("F450"):
            raise ValueError("--backend jsbsim: JSBSim could not load its F450 model")
        fdm.set_dt(JSBSIM_DT)
        fdm["ic/terrain-elevation-ft"] = 0.0
        fdm["ic/h-agl-ft"] = 0.5  # dropped onto its gear, where it settles at rest
        fdm["ic/lat-geod-deg"] = home[0]
        fdm["ic/long-gc-deg"] = home[1]
        fdm["ic/psi-true-deg"] = 0.0
        if not fdm.run_ic():
            raise ValueError("--backend jsbsim: JSBSim rejected the initial conditions")
    for i in range(len(ROTORS)):
        fdm[f"propulsion/engine[{i}]/set-running"] = 1
    return fdm


class JsbsimPlant:
    """The F450 in JSBSim, stepped at 1 kHz, seen through the paper's state vector."""

    name = "jsbsim"

    def __init__(self, cfg: ExperimentConfig) -> None:
        self.cfg = cfg
        self.dt = JSBSIM_DT
        v = cfg.vehicle
        self.fdm = _load_f450((v.home_lat_deg, v.home_lon_deg, v.home_alt_m))
        self.mass = float(self.fdm["inertia/mass-slugs"]) * 14.593903
        self.j = np.array([float(self.fdm[f"inertia/i{a}{a}-slugs_ft2"]) * SLUG_FT2 for a in "xyz"])
        xs = [float(self.fdm[f"propulsion/engine[{i}]/x-position"]) for i in range(4)]
        ys = [float(self.fdm[f"propulsion/engine[{i}]/y-position"]) for i in range(4)]
        # Structural frame: x aft, y right, inches. Body: x forward.
        self.rx = -np.array(xs) * 0.0254
        self.ry = np.array(ys) * 0.0254
        self._settle()
        self.eta = np.ones(4)  # rotor efficiencies (faults)
        self.throttle_grid, self.thrust_curve, self.kappa = self._thrust_curve()
        self.f_rotor_max = float(self.thrust_curve[-1])
        # u -> rotor thrusts, in the paper's convention so that the two backends take the
        # same set-points: u = [F, u_φ, u_θ, τ_ψ] with τx = l u_φ, τy = l u_θ (a thrust
        # difference across the arm l, here the rotors' distance from the centre).
        # τx = -Σ y_i T_i, τy = Σ x_i T_i (thrust along -z body); τz = κ Σ s_i T_i, s the
        # propeller's sense: more thrust on the sense -1 pair (FL, AR) turns the body
        # nose-left (r < 0), measured on this model.
        self.arm = float(np.mean(np.hypot(self.rx, self.ry)))
        sense = np.array(
            [float(self.fdm[f"propulsion/engine[{i}]/propeller-sense"]) for i in range(4)]
        )
        mix = np.vstack([np.ones(4), -self.ry / self.arm, self.rx / self.arm, self.kappa * sense])
        self.unmix = np.linalg.inv(mix)
        lam = np.array([self.arm / self.j[0], self.arm / self.j[1], 1.0 / self.j[2]])
        self.il = inner_loop_vector(cfg, lam)
        self.il[IL_MASS] = self.mass
        self.il[IL_F_MAX] = min(cfg.vehicle.thrust_max_n, 4.0 * self.f_rotor_max)
        umax = np.abs(mix[1:, :]) @ np.full(4, self.f_rotor_max / 2.0)
        self.il[IL_TAU_MAX : IL_TAU_MAX + 3] = np.minimum(cfg.vehicle.torque_max, umax)
        self.ist = np.zeros(N_IS)
        self.inner_every = steps_of(cfg.vehicle.inner_period_s, self.dt)
        _, self.sens_std = noise_stds(cfg)
        self.u = np.zeros(4)
        self.t_cmd = np.zeros(4)
        self._sp = np.zeros(N_SP)
        self._x = np.zeros(8)
        self.noise = np.zeros(8)
        self.k = 0
        self._fresh = True
        self._h = np.zeros(4)
        self.pc = np.zeros(N_PC)
        self.ps = np.zeros(N_PS)
        self.att = np.zeros(4)
        self.pos_every = steps_of(cfg.vehicle.position_period_s, self.dt)
        # Steady wind from the [plant] section (JSBSim's own atmosphere; no gusts here).
        wn, we = cfg.plant.wind_ned_mps
        self.fdm["atmosphere/wind-north-fps"] = wn / FT
        self.fdm["atmosphere/wind-east-fps"] = we / FT
        self.reset(PREFLIGHT_STREAM)

    # ------------------------------------------------------------------ set-up
    def _settle(self) -> None:
        for _ in range(1000):
            self.fdm.run()
        self.h0 = float(self.fdm["position/h-agl-ft"]) * FT
        self.fdm.run_ic()
        for i in range(len(ROTORS)):
            self.fdm[f"propulsion/engine[{i}]/set-running"] = 1

    def _thrust_curve(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Static thrust per rotor against throttle, and the torque-to-thrust ratio κ."""
        grid = np.linspace(0.0, 1.0, CURVE_POINTS)
        thrust = np.zeros(CURVE_POINTS)
        kappas = []
        self.fdm["forces/hold-down"] = 1
        for j, t in enumerate(grid):
            self._throttles(np.full(4, t))
            for _ in range(400):
                self.fdm.run()
            thrust[j] = float(self.fdm["propulsion/engine[0]/thrust-lbs"]) * LBF
            tq = abs(float(self.fdm["propulsion/engine[0]/propeller-torque-ftlb"])) * LBFFT
            if thrust[j] > 0.5:
                kappas.append(tq / thrust[j])
        self.fdm["forces/hold-down"] = 0
        self._throttles(np.zeros(4))
        self.fdm.run_ic()
        thrust = np.maximum.accumulate(np.maximum(thrust, 0.0))  # monotone for inversion
        return grid, thrust, float(np.median(kappas))

    def _throttles(self, t: np.ndarray) -> None:
        for i, name in enumerate(ROTORS):
            self.fdm[f"fcs/cmd{name}_ext_nd"] = float(t[i])

    # ------------------------------------------------------------------ interface
    def reset(self, stream: int) -> None:
        self._throttles(np.zeros(4))
        # Not run_ic(): that leaves the engines' and propellers' state (rpm) as it was;
        # a flight must start from exactly the same state every time.
        self.fdm.reset_to_initial_conditions(0)
        for i in range(len(ROTORS)):
            self.fdm[f"propulsion/engine[{i}]/set-running"] = 1
        self.ist[:] = 0.0
        self.u[:] = 0.0
        self.k = 0
        self.rng = np.random.default_rng([self.cfg.run.seed, stream])
        self.noise[:] = self.rng.standard_normal(8) * self.sens_std
        self._fresh = True
        self.origin = MapProjection(
            float(self.fdm["position/lat-geod-deg"]), float(self.fdm["position/long-gc-deg"])
        )
        self.ps[:] = 0.0
        self._read()

    def _read(self) -> None:
        f = self.fdm
        x = self._x
        x[0] = float(f["attitude/phi-rad"])
        x[1] = float(f["velocities/phidot-rad_sec"])
        x[2] = float(f["attitude/theta-rad"])
        x[3] = float(f["velocities/thetadot-rad_sec"])
        # JSBSim's ψ lives in [0, 2π); the paper's state is continuous: unwrap against
        # the last reading (the first reading of a flight is wrapped to (-π, π]).
        psi = float(f["attitude/psi-rad"])
        if self._fresh:
            x[4] = (psi + math.pi) % (2.0 * math.pi) - math.pi
            self._fresh = False
        else:
            x[4] += (psi - x[4] + math.pi) % (2.0 * math.pi) - math.pi
        x[5] = float(f["velocities/psidot-rad_sec"])
        x[6] = float(f["position/h-agl-ft"]) * FT - self.h0
        x[7] = -float(f["velocities/v-down-fps"]) * FT
        h = self._h
        h[0], h[1] = self.origin.project(
            float(f["position/lat-geod-deg"]), float(f["position/long-gc-deg"])
        )
        h[2] = float(f["velocities/v-north-fps"]) * FT
        h[3] = float(f["velocities/v-east-fps"]) * FT

    def _apply(self) -> None:
        t = self.unmix @ self.u
        np.clip(t, 0.0, self.f_rotor_max, out=t)
        self.t_cmd[:] = t
        # A damaged rotor (efficiency η) gives η of the thrust its throttle should give.
        self._throttles(np.interp(t * self.eta, self.thrust_curve, self.throttle_grid))

    def step(self, kind: int, sp: np.ndarray, n: int) -> bool:
        self._sp[:] = 0.0
        m = min(len(sp), N_SP)
        self._sp[:m] = sp[:m]
        direct = kind in (SP_ACTUATOR, SP_OFF)
        h = self.dt * self.inner_every
        if direct:
            inner_u(kind, self._sp, self._x, self.il, self.ist, h, self.u)
            self._apply()
        for _ in range(n):
            if kind == SP_TRAJECTORY and self.k % self.pos_every == 0:
                x, hz = self._x, self._h
                pos = np.array([hz[0], hz[1], -x[6]])
                vel = np.array([hz[2], hz[3], -x[7]])
                hp = self.dt * self.pos_every
                position_control(self._sp, pos, vel, x[4], self.pc, self.ps, hp, self.att)
            if not direct and self.k % self.inner_every == 0:
                if kind == SP_TRAJECTORY:
                    inner_u(SP_ATTITUDE, self.att, self._x, self.il, self.ist, h, self.u)
                else:
                    inner_u(kind, self._sp, self._x, self.il, self.ist, h, self.u)
                self._apply()
            self.fdm.run()
            self.k += 1
            self._read()
        self.noise[:] = self.rng.standard_normal(8) * self.sens_std
        return bool(np.all(np.isfinite(self._x)))

    def truth(self) -> np.ndarray:
        return self._x.copy()

    def measurement(self) -> np.ndarray:
        return self._x + self.noise

    def horizontal(self) -> np.ndarray:
        return self._h.copy()

    def set_position_control(self, pc: np.ndarray) -> None:
        self.pc[:] = pc

    def reset_position_control(self) -> None:
        self.ps[:] = 0.0

    def thrust_n(self) -> float:
        return sum(float(self.fdm[f"propulsion/engine[{i}]/thrust-lbs"]) for i in range(4)) * LBF

    def rotor_speeds(self) -> np.ndarray:
        rpm = [float(self.fdm[f"propulsion/engine[{i}]/propeller-rpm"]) for i in range(4)]
        return np.array(rpm) * (2.0 * math.pi / 60.0)

    def hover_thrust_n(self) -> float:
        return self.mass * self.cfg.plant.g_mps2

    def set_physical(self, name: str, value: float) -> None:
        if name.startswith("motor") and name.endswith("_efficiency") and name[5:6] in "1234":
            self.eta[int(name[5]) - 1] = value
            return
        raise ValueError(
            f"the jsbsim backend takes {name} from the F450's Mass.xml; it cannot change in flight"
        )
