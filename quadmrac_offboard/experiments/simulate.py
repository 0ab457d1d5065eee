"""Batch simulation from an ExperimentConfig: one run with traces, or many without.

This is the Python face of :mod:`quadmrac_offboard.experiments.kernel`: it turns the
configuration into the kernel's vectors, and the kernel's accumulators into the norms of
PAPER.md §5 (discrete 2-norm, time-weighted L2, RMS, sup after 5 s).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadmrac_offboard.common.config import AxisCommand, ExperimentConfig
from quadmrac_offboard.common.errors import QuadmracError
from quadmrac_offboard.control.build import ControllerVectors, axis_bounds, build_controller
from quadmrac_offboard.control.layout import AXES
from quadmrac_offboard.experiments.kernel import (
    CMD_CODES,
    K_AMP,
    K_DELAY,
    K_KIND,
    K_OFFSET,
    K_PERIOD,
    MT_ALT_SUM_E2,
    MT_DIVERGED,
    MT_MAX_THETA_ABS,
    MT_N,
    MT_SUM_E2,
    MT_SUM_TH2,
    MT_SUP_E,
    MT_SUP_TH,
    MT_T_END,
    MT_THETA_FINAL,
    MT_Z_FINAL,
    N_K,
    N_MT,
    N_REC,
    REC_COLUMNS,
    SCRATCH_SHAPE,
    WORK_SHAPE,
    run_kernel,
    run_many,
)
from sim_bridge import rng as rng_mod
from sim_bridge.plant_backend import initial_state, noise_stds, plant_from_config


@dataclass(frozen=True)
class RunInputs:
    """Everything the kernel takes for one run."""

    pl: np.ndarray
    ctrl: ControllerVectors
    cp: np.ndarray
    zeta_std: np.ndarray
    zeta_max: float
    zeta_hold: int
    sens_std: np.ndarray
    sens_hold: int
    x0: np.ndarray
    n_steps: int
    ctrl_every: int
    dt: float
    metric_every: int
    sup_start: int
    record_every: int
    seed: int


def _steps(period: float, dt: float, name: str) -> int:
    n = round(period / dt)
    if n < 1 or abs(n * dt - period) > 1e-9 * max(1.0, period):
        raise ValueError(f"{name} = {period} s is not a whole multiple of run.dt_s = {dt} s")
    return int(n)


def _command_row(c: AxisCommand) -> np.ndarray:
    row = np.zeros(N_K)
    row[K_KIND] = CMD_CODES[c.kind]
    row[K_AMP] = c.amplitude
    row[K_PERIOD] = c.period_s
    row[K_OFFSET] = c.offset
    row[K_DELAY] = c.delay_s
    return row


def command_matrix(cfg: ExperimentConfig) -> np.ndarray:
    """The (4, N_K) command parameters (roll, pitch, yaw, altitude) of ``command_at``."""
    c = cfg.command
    return np.stack([_command_row(a) for a in (c.roll, c.pitch, c.yaw, c.altitude)])


def plant_of(cfg: ExperimentConfig) -> np.ndarray:
    """The plant parameter vector of a config."""
    return plant_from_config(cfg.plant)


def prepare(
    cfg: ExperimentConfig, designs: dict[Any, ControllerVectors] | None = None
) -> RunInputs:
    """Config -> kernel inputs (the controller designed from the nominal plant).

    ``designs`` memoises the design (Lyapunov solves, 0.4 ms per run) across the runs of a
    batch that share plant, reference model and gains, as a grid over seeds does."""
    if cfg.command.csv:
        raise QuadmracError(
            "command.csv is flown by quadmrac fly (and replay --reference config); the batch "
            "simulator takes the analytic shapes of [command] only"
        )
    dt = cfg.run.dt_s
    pl = plant_of(cfg)
    designs = {} if designs is None else designs
    key = (cfg.plant, cfg.reference, cfg.mrac, cfg.altitude)
    if key not in designs:
        designs[key] = build_controller(*key)
    ctrl = designs[key]
    cp = command_matrix(cfg)
    pz, s = cfg.perturbation, cfg.sensor
    zeta_std, sens_std = noise_stds(cfg)
    x0 = initial_state(cfg.initial, pl)
    ctrl_every = _steps(cfg.run.control_period_s, dt, "run.control_period_s")
    metric_every = _steps(cfg.metrics.sample_period_s, dt, "metrics.sample_period_s")
    if metric_every % ctrl_every:
        raise ValueError("metrics.sample_period_s must be a multiple of run.control_period_s")
    return RunInputs(
        pl=pl,
        ctrl=ctrl,
        cp=cp,
        zeta_std=zeta_std,
        zeta_max=pz.zeta_max,
        zeta_hold=_steps(pz.hold_s, dt, "perturbation.hold_s"),
        sens_std=sens_std,
        sens_hold=_steps(s.hold_s, dt, "sensor.hold_s"),
        x0=x0,
        n_steps=round(cfg.run.duration_s / dt),
        ctrl_every=ctrl_every,
        dt=dt,
        metric_every=metric_every,
        sup_start=math.ceil(cfg.metrics.sup_after_s / dt - 1e-9),
        record_every=_steps(cfg.metrics.record_period_s, dt, "metrics.record_period_s"),
        seed=cfg.run.seed,
    )


@dataclass(frozen=True)
class AxisMetrics:
    """The norms of one axis (names as in tables.json)."""

    e_norm_discrete: float
    e_l2: float
    e_rms: float
    e_sup: float
    theta_err_norm_discrete: float
    theta_err_l2: float
    theta_err_sup: float
    theta_hat_final: float
    theta_hat_max_abs: float
    theta_ideal: float


@dataclass(frozen=True)
class RunMetrics:
    axes: dict[str, AxisMetrics]
    altitude_e_rms: float
    z_final_m: float
    diverged: bool
    t_end_s: float
    sample_period_s: float


def metrics_from_vector(m: np.ndarray, theta_ideal: np.ndarray, sample_period: float) -> RunMetrics:
    """Kernel accumulators -> norms. ‖x‖_discrete = sqrt(Σ|x_k|²) over the samples,
    L2 = sqrt(Σ|x_k|² Ts), RMS = sqrt(Σ|x_k|²/N)."""
    n = max(m[MT_N], 1.0)
    axes = {}
    for i, name in enumerate(AXES):
        se = m[MT_SUM_E2 + i]
        st = m[MT_SUM_TH2 + i]
        axes[name] = AxisMetrics(
            e_norm_discrete=math.sqrt(se),
            e_l2=math.sqrt(se * sample_period),
            e_rms=math.sqrt(se / n),
            e_sup=float(m[MT_SUP_E + i]),
            theta_err_norm_discrete=math.sqrt(st),
            theta_err_l2=math.sqrt(st * sample_period),
            theta_err_sup=float(m[MT_SUP_TH + i]),
            theta_hat_final=float(m[MT_THETA_FINAL + i]),
            theta_hat_max_abs=float(m[MT_MAX_THETA_ABS + i]),
            theta_ideal=float(theta_ideal[i]),
        )
    return RunMetrics(
        axes=axes,
        altitude_e_rms=math.sqrt(m[MT_ALT_SUM_E2] / n),
        z_final_m=float(m[MT_Z_FINAL]),
        diverged=bool(m[MT_DIVERGED]),
        t_end_s=float(m[MT_T_END]),
        sample_period_s=sample_period,
    )


@dataclass(frozen=True)
class RunResult:
    """One run: its norms, its traces (columns REC_COLUMNS) and its bounds."""

    cfg: ExperimentConfig
    metrics: RunMetrics
    trace: np.ndarray
    bounds: dict[str, Any]

    def col(self, name: str) -> np.ndarray:
        return self.trace[:, REC_COLUMNS.index(name)]


def simulate(cfg: ExperimentConfig, record: bool = True) -> RunResult:
    """One closed-loop run of the batch model."""
    ri = prepare(cfg)
    n_rec = (ri.n_steps + ri.record_every - 1) // ri.record_every if record else 0
    rec = np.full((n_rec, N_REC), np.nan)
    m = np.zeros(N_MT)
    rng = rng_mod.new_state(ri.seed)
    run_kernel(
        ri.pl,
        ri.ctrl.axp,
        ri.ctrl.alt,
        ri.ctrl.theta0,
        ri.ctrl.theta_ideal,
        ri.cp,
        ri.zeta_std,
        ri.zeta_max,
        ri.zeta_hold,
        ri.sens_std,
        ri.sens_hold,
        ri.x0,
        ri.n_steps,
        ri.ctrl_every,
        ri.dt,
        ri.metric_every,
        ri.sup_start,
        ri.record_every if record else 0,
        rec,
        m,
        rng,
        np.zeros(WORK_SHAPE),
        np.zeros(SCRATCH_SHAPE),
    )
    metrics = metrics_from_vector(m, ri.ctrl.theta_ideal, ri.metric_every * ri.dt)
    sigma = cfg.mrac.sigma if cfg.mrac.sigma > 0 else float("nan")
    bounds = axis_bounds(ri.ctrl, sigma, cfg.perturbation.zeta_max) if sigma == sigma else {}
    if record and metrics.diverged:
        rec = rec[~np.isnan(rec[:, 0])]
    return RunResult(cfg=cfg, metrics=metrics, trace=rec, bounds=bounds)


def simulate_batch(cfgs: Sequence[ExperimentConfig]) -> list[RunMetrics]:
    """Many runs in parallel (no traces). All must share dt, duration and sampling;
    each run draws from its own stream (seed, index) so results do not depend on threads."""
    if not cfgs:
        return []
    designs: dict[Any, ControllerVectors] = {}
    ris = [prepare(c, designs) for c in cfgs]
    r0 = ris[0]
    for r in ris[1:]:
        if (
            r.n_steps,
            r.ctrl_every,
            r.dt,
            r.metric_every,
            r.sup_start,
            r.zeta_hold,
            r.sens_hold,
        ) != (
            r0.n_steps,
            r0.ctrl_every,
            r0.dt,
            r0.metric_every,
            r0.sup_start,
            r0.zeta_hold,
            r0.sens_hold,
        ):
            raise ValueError("a batch must share run timing, noise hold and metric sampling")
    n = len(ris)
    metrics = np.zeros((n, N_MT))
    rngs = np.stack([rng_mod.new_state(r.seed) for r in ris])
    run_many(
        np.stack([r.pl for r in ris]),
        np.stack([r.ctrl.axp for r in ris]),
        np.stack([r.ctrl.alt for r in ris]),
        np.stack([r.ctrl.theta0 for r in ris]),
        np.stack([r.ctrl.theta_ideal for r in ris]),
        np.stack([r.cp for r in ris]),
        np.stack([r.zeta_std for r in ris]),
        np.array([r.zeta_max for r in ris]),
        r0.zeta_hold,
        np.stack([r.sens_std for r in ris]),
        r0.sens_hold,
        np.stack([r.x0 for r in ris]),
        r0.n_steps,
        r0.ctrl_every,
        r0.dt,
        r0.metric_every,
        r0.sup_start,
        metrics,
        rngs,
    )
    return [
        metrics_from_vector(metrics[j], ris[j].ctrl.theta_ideal, r0.metric_every * r0.dt)
        for j in range(n)
    ]
