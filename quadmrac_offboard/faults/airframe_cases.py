"""Airframes and faults the controller was not designed for (issue 21), one flight each.

The cases of docs/extended_mrac.md, each flown by one law for one seed:

| case | plant | change | scored over |
|---|---|---|---|
| ``airframe_f450`` | JSBSim's F450 | its own m, J, arm, motors (Λ 1.8x, 1.6x yaw) | t >= 20 s |
| ``rotor1_70`` | the paper's | rotor 1 at 70 % efficiency from t = 20 s | t >= 30 s |
| ``mass_inertia_up`` | the paper's | mass +30 %, Jx, Jy, Jz +30 % from t = 0 | t >= 20 s |
| ``mass_inertia_down`` | the paper's | mass +30 %, Jx, Jy, Jz -30 % from t = 0 | t >= 20 s |

The controller is always designed from the config's nominal [plant] (the paper's
parameters). A flight is the vehicle's plant backend (sim_bridge: ``PaperPlant`` or
``JsbsimPlant``, the physics ``quadmrac sim`` steps) driven in process by the controller's
online face (control/controller.py: ``MracController.step``, the compiled step a flight
calls), at the config's control period, with the backend's own sensor noise seeded by the
seed: no MAVLink in between, so a flight is a function of (case, law, base config, seed).
The demo over MAVLink flies the same loop (docs/extended_mrac.md compares the two).

For the fault report (not wired here): ``for case in CASES: for law in LAWS: for seed in
seeds: run_case(case, law, seed, base)`` returns plain data (JSON-able); the row of a
(case, law) is the median over seeds of ``true_angle_rms_max``, with ``inside_bounds``
required of every seed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadmrac_offboard.common.config import ExperimentConfig, bundled_config_path, load_config
from quadmrac_offboard.control.actuator_model import actuator_models
from quadmrac_offboard.control.build import controller_for
from quadmrac_offboard.control.controller import MracController
from quadmrac_offboard.control.layout import (
    AXES,
    D_XM0,
    D_XM1,
    EXT_ESTIMATES,
    N_DA,
    N_EXT,
    P_STRUCT,
    P_X_HI,
    P_X_LO,
)
from quadmrac_offboard.control.reference import N_R, command_at, command_matrix
from sim_bridge.inner_loops import SP_ACTUATOR
from sim_bridge.plant_backend import PaperPlant, PlantBackend
from sim_bridge.server import warm_up

# The base flight: the demo's (250 Hz actuator setpoints, 0.1 rad square waves of 40 s
# period on roll, pitch and yaw, 0.08 rad of angle noise), 50 s.
BASE_CONFIG = "demo.toml"
DURATION_S = 50.0
FLIGHT_STREAM = 0  # the plant's noise stream of a first flight (as after one arming)


@dataclass(frozen=True)
class AirframeCase:
    name: str
    description: str
    backend: str  # "paper" or "jsbsim"
    # Plant changes (t_s, parameter, value) in PlantBackend.set_physical's names.
    events: tuple[tuple[float, str, float], ...]
    window_s: float  # the rms is taken over t >= window_s
    target_rad: float  # issue 21's target for the true angle error (worst axis)


def _scaled(
    f_mass: float, f_j: float, base: ExperimentConfig
) -> tuple[tuple[float, str, float], ...]:
    p = base.plant
    return (
        (0.0, "mass_kg", p.mass_kg * f_mass),
        (0.0, "jx_kgm2", p.jx_kgm2 * f_j),
        (0.0, "jy_kgm2", p.jy_kgm2 * f_j),
        (0.0, "jz_kgm2", p.jz_kgm2 * f_j),
    )


_PAPER = ExperimentConfig()  # the paper's nominal plant (the [plant] defaults)
CASES: dict[str, AirframeCase] = {
    c.name: c
    for c in (
        AirframeCase(
            "airframe_f450",
            "JSBSim's F450: m 1.40 kg, J 0.019/0.019/0.025 kg·m², arm 0.233 m, 50 ms motors",
            "jsbsim",
            (),
            20.0,
            0.02,
        ),
        AirframeCase(
            "rotor1_70",
            "rotor 1 at 70 % efficiency from t = 20 s",
            "paper",
            ((20.0, "motor1_efficiency", 0.7),),
            30.0,
            0.03,
        ),
        AirframeCase(
            "mass_inertia_up",
            "mass +30 %, inertia +30 % (Λ -23 %)",
            "paper",
            _scaled(1.3, 1.3, _PAPER),
            20.0,
            0.02,
        ),
        AirframeCase(
            "mass_inertia_down",
            "mass +30 %, inertia -30 % (Λ +43 %)",
            "paper",
            _scaled(1.3, 0.7, _PAPER),
            20.0,
            0.02,
        ),
    )
}

# The laws compared: (mrac.law, mrac.structure of every axis).
LAWS: dict[str, tuple[str, str]] = {
    "extended": ("emod", "extended"),
    "paper": ("emod", "paper"),
    "none": ("none", "paper"),
}
LAW_LABELS = {"extended": "extended (e-mod)", "paper": "paper's e-mod", "none": "non-adaptive"}


def with_full_controller(cfg: ExperimentConfig) -> ExperimentConfig:
    """``cfg`` with the gyro-aided angle and the actuator model on every axis (the full
    controller of docs/extended_mrac.md; the actuator model needs the extended structure)."""
    return cfg.replace(mrac__angle_filter_k=[1.0] * 3, mrac__actuator__identify=[True] * 3)


def case_config(base: ExperimentConfig, law: str, seed: int) -> ExperimentConfig:
    """The base config flown by ``law`` (a key of LAWS) with ``seed``."""
    name, structure = LAWS[law]
    return base.replace(
        mrac__law=name, mrac__structure=[structure] * 3, run__seed=seed, run__duration_s=DURATION_S
    )


def plant_for(case: AirframeCase, cfg: ExperimentConfig) -> PlantBackend:
    if case.backend == "jsbsim":
        from sim_bridge.jsbsim_plant import JsbsimPlant

        return JsbsimPlant(cfg)
    return PaperPlant(cfg)


def run_case(
    case: str | AirframeCase,
    law: str,
    seed: int,
    base: ExperimentConfig | None = None,
    duration_s: float = DURATION_S,
    trace: bool = False,
) -> dict[str, Any]:
    """One flight of ``case`` by ``law`` with ``seed``: its metrics as plain data.

    ``true_angle_rms``: per axis, rms over t >= the case's window of (true angle - reference
    model angle), rad; ``true_e_rms``: the same of ‖x - xm‖ (angle and rate); their worst
    axis as ``*_max``; ``estimate_peak_abs``: per axis the largest |estimate| over the
    flight (layout.EXT_ESTIMATES: ΔKx0, ΔKx1, ΔKr, Θ̂, d̂); ``actuator_models``: per axis
    the actuator model compensated at the end (control/actuator_model.py: active, tau_s,
    beta, samples; inactive unless mrac.actuator.identify); ``inside_bounds``: every
    estimate of every extended axis stayed in its projection box at every sample. With
    ``trace``, also ``trace``: arrays ``t_s``, ``err`` (n x 6: true angle and rate - xm per
    axis), ``estimates`` (n x 3 x N_EXT), ``u`` (n x 4), for figures (not JSON-able)."""
    c = CASES[case] if isinstance(case, str) else case
    base = load_config(bundled_config_path(BASE_CONFIG)) if base is None else base
    cfg = case_config(base, law, seed).replace(run__duration_s=duration_s)
    t0 = time.perf_counter()
    plant = plant_for(c, cfg)
    warm_up(plant)
    plant.reset(FLIGHT_STREAM)
    ctrl = MracController(controller_for(cfg, "actuator"))
    cp = command_matrix(cfg.command)
    h = cfg.run.control_period_s
    n_phys = max(1, round(h / plant.dt))
    n = round(duration_s / h)
    r4 = np.zeros(N_R)
    err = np.full((n, 6), np.nan)  # true (angle, rate) - xm per axis
    est_lo = np.zeros((3, N_EXT))
    est_hi = np.zeros((3, N_EXT))
    est_tr = np.full((n, 3, N_EXT), np.nan) if trace else None
    u_tr = np.full((n, 4), np.nan) if trace else None
    pending = sorted(c.events)
    crashed = False
    for k in range(n):
        t = k * h
        while pending and t >= pending[0][0] - 1e-12:
            _, name, value = pending.pop(0)
            plant.set_physical(name, value)
        meas = plant.measurement()
        x = plant.truth()
        command_at(cp, t, r4)
        u = ctrl.step(meas, r4, h)
        for i in range(3):
            err[k, 2 * i] = x[2 * i] - ctrl.diag[i * N_DA + D_XM0]
            err[k, 2 * i + 1] = x[2 * i + 1] - ctrl.diag[i * N_DA + D_XM1]
        est = ctrl.extended_estimates()
        np.minimum(est_lo, est, out=est_lo)
        np.maximum(est_hi, est, out=est_hi)
        if est_tr is not None and u_tr is not None:
            est_tr[k] = est
            u_tr[k] = u
        if not plant.step(SP_ACTUATOR, u.copy(), n_phys) or not np.all(np.isfinite(x)):
            crashed = True
            break
    w = err[round(c.window_s / h) :]
    w = w[np.all(np.isfinite(w), axis=1)]
    ang = np.sqrt(np.mean(w[:, 0::2] ** 2, axis=0)) if len(w) else np.full(3, np.nan)
    nrm = np.sqrt(np.mean(w[:, 0::2] ** 2 + w[:, 1::2] ** 2, axis=0)) if len(w) else ang
    lo_box = ctrl.axp[:, P_X_LO : P_X_LO + N_EXT]
    hi_box = ctrl.axp[:, P_X_HI : P_X_HI + N_EXT]
    ext = ctrl.axp[:, P_STRUCT] != 0
    inside = bool(np.all((est_lo[ext] >= lo_box[ext]) & (est_hi[ext] <= hi_box[ext])))
    peak = np.maximum(np.abs(est_lo), np.abs(est_hi))
    if crashed:
        ang = nrm = np.full(3, math.inf)
    out: dict[str, Any] = {
        "case": c.name,
        "law": law,
        "seed": seed,
        "backend": c.backend,
        "window_s": c.window_s,
        "target_rad": c.target_rad,
        "crashed": crashed,
        "true_angle_rms": {ax: float(ang[i]) for i, ax in enumerate(AXES)},
        "true_e_rms": {ax: float(nrm[i]) for i, ax in enumerate(AXES)},
        "true_angle_rms_max": float(np.max(ang)),
        "true_e_rms_max": float(np.max(nrm)),
        "estimate_peak_abs": {
            ax: dict(zip(EXT_ESTIMATES, map(float, peak[i]), strict=True))
            for i, ax in enumerate(AXES)
        },
        "estimates_final": {
            ax: dict(zip(EXT_ESTIMATES, map(float, row), strict=True))
            for ax, row in zip(AXES, ctrl.extended_estimates(), strict=True)
        },
        "inside_bounds": inside,
        "actuator_models": dict(zip(AXES, actuator_models(ctrl.state, ctrl.axp), strict=True)),
        "wall_s": time.perf_counter() - t0,
    }
    if trace:
        out["trace"] = {"t_s": np.arange(n) * h, "err": err, "estimates": est_tr, "u": u_tr}
    return out


def median_row(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The seeds of one (case, law): medians of the true errors, all-seeds bounds flag."""
    ang = [r["true_angle_rms_max"] for r in results]
    nrm = [r["true_e_rms_max"] for r in results]
    return {
        "case": results[0]["case"],
        "law": results[0]["law"],
        "seeds": [r["seed"] for r in results],
        "true_angle_rms_max_median": float(np.median(ang)),
        "true_angle_rms_max_range": [float(np.min(ang)), float(np.max(ang))],
        "true_e_rms_max_median": float(np.median(nrm)),
        "per_axis_angle_median": {
            ax: float(np.median([r["true_angle_rms"][ax] for r in results])) for ax in AXES
        },
        "inside_bounds": all(r["inside_bounds"] for r in results),
        "crashed": sum(r["crashed"] for r in results),
        "target_rad": results[0]["target_rad"],
    }
