"""Batch simulation from an ExperimentConfig: one run with traces, or many without.

This is the Python face of :mod:`quadmrac_offboard.experiments.kernel`: it turns the
configuration into the kernel's vectors, and the kernel's accumulators into the norms of
PAPER.md §5 (control/scoring.py: discrete 2-norm, time-weighted L2, RMS, sup after 5 s).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.errors import QuadmracError
from quadmrac_offboard.control.build import ControllerVectors, axis_bounds, controller_for
from quadmrac_offboard.control.reference import command_matrix
from quadmrac_offboard.control.scoring import N_MT, RunMetrics, metrics_from_vector
from quadmrac_offboard.control.trace import TR_T, column, empty_rows
from quadmrac_offboard.experiments.kernel import (
    N_TM,
    SCRATCH_SHAPE,
    TM_CTRL_EVERY,
    TM_DT,
    TM_METRIC_EVERY,
    TM_N_STEPS,
    TM_RECORD_EVERY,
    TM_SUP_START,
    WORK_SHAPE,
    run_kernel,
    run_many,
)
from quadmrac_offboard.results import table
from sim_bridge import rng as rng_mod
from sim_bridge.disturbances import noise_model
from sim_bridge.plant_backend import initial_state, noise_stds, plant_from_config

# The batch model is the paper's plant driven by torques: it flies this output.
BATCH_OUTPUT = "actuator"


@dataclass(frozen=True)
class RunInputs:
    """Everything the kernel takes for one run."""

    pl: np.ndarray
    ctrl: ControllerVectors
    cp: np.ndarray
    nm: np.ndarray  # noise model (sim_bridge.disturbances NM_*)
    x0: np.ndarray
    tm: np.ndarray  # timing (kernel TM_*), shared by the runs of a batch
    seed: int

    @property
    def record_every(self) -> int:
        return int(self.tm[TM_RECORD_EVERY])

    @property
    def n_steps(self) -> int:
        return int(self.tm[TM_N_STEPS])

    @property
    def sample_period_s(self) -> float:
        return float(self.tm[TM_METRIC_EVERY] * self.tm[TM_DT])


def _steps(period: float, dt: float, name: str) -> int:
    n = round(period / dt)
    if n < 1 or abs(n * dt - period) > 1e-9 * max(1.0, period):
        raise ValueError(f"{name} = {period} s is not a whole multiple of run.dt_s = {dt} s")
    return int(n)


def plant_of(cfg: ExperimentConfig) -> np.ndarray:
    """The plant parameter vector of a config."""
    return plant_from_config(cfg.plant)


def timing_of(cfg: ExperimentConfig) -> np.ndarray:
    """The kernel's timing vector (TM_*) of a config."""
    dt = cfg.run.dt_s
    ctrl_every = _steps(cfg.run.control_period_s, dt, "run.control_period_s")
    metric_every = _steps(cfg.metrics.sample_period_s, dt, "metrics.sample_period_s")
    if metric_every % ctrl_every:
        raise ValueError("metrics.sample_period_s must be a multiple of run.control_period_s")
    tm = np.zeros(N_TM)
    tm[TM_N_STEPS] = round(cfg.run.duration_s / dt)
    tm[TM_CTRL_EVERY] = ctrl_every
    tm[TM_DT] = dt
    tm[TM_METRIC_EVERY] = metric_every
    tm[TM_SUP_START] = math.ceil(cfg.metrics.sup_after_s / dt - 1e-9)
    tm[TM_RECORD_EVERY] = _steps(cfg.metrics.record_period_s, dt, "metrics.record_period_s")
    return tm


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
        designs[key] = controller_for(cfg, BATCH_OUTPUT)
    pz, s = cfg.perturbation, cfg.sensor
    zeta_std, sens_std = noise_stds(cfg)
    nm = noise_model(
        zeta_std,
        pz.zeta_max,
        _steps(pz.hold_s, dt, "perturbation.hold_s"),
        sens_std,
        _steps(s.hold_s, dt, "sensor.hold_s"),
    )
    return RunInputs(
        pl=pl,
        ctrl=designs[key],
        cp=command_matrix(cfg.command),
        nm=nm,
        x0=initial_state(cfg.initial, pl),
        tm=timing_of(cfg),
        seed=cfg.run.seed,
    )


@dataclass(frozen=True)
class RunResult:
    """One run: its norms, its trace (control/trace.py's columns) and its bounds."""

    cfg: ExperimentConfig
    metrics: RunMetrics
    trace: np.ndarray
    bounds: dict[str, Any]

    def col(self, name: str) -> np.ndarray:
        return self.trace[:, column(name)]

    def table(self) -> Any:
        """The trace with named columns (a pandas DataFrame, or a structured array)."""
        return table(self.trace)


def simulate(cfg: ExperimentConfig, record: bool = True) -> RunResult:
    """One closed-loop run of the batch model."""
    ri = prepare(cfg)
    every = ri.record_every
    n_rec = (ri.n_steps + every - 1) // every if record else 0
    rec = empty_rows(n_rec)
    tm = ri.tm.copy()
    if not record:
        tm[TM_RECORD_EVERY] = 0
    m = np.zeros(N_MT)
    c = ri.ctrl
    run_kernel(
        ri.pl,
        c.axp,
        c.alt,
        c.theta0,
        c.theta_ideal,
        ri.cp,
        ri.nm,
        ri.x0,
        tm,
        rec,
        m,
        rng_mod.new_state(ri.seed),
        np.zeros(WORK_SHAPE),
        np.zeros(SCRATCH_SHAPE),
    )
    metrics = metrics_from_vector(m, c.theta_ideal, ri.sample_period_s)
    sigma = cfg.mrac.sigma if cfg.mrac.sigma > 0 else float("nan")
    bounds = axis_bounds(c, sigma, cfg.perturbation.zeta_max) if sigma == sigma else {}
    if record and metrics.diverged:
        rec = rec[~np.isnan(rec[:, TR_T])]
    return RunResult(cfg=cfg, metrics=metrics, trace=rec, bounds=bounds)


def simulate_batch(cfgs: Sequence[ExperimentConfig]) -> list[RunMetrics]:
    """Many runs in parallel (no traces). All must share dt, duration and sampling; each
    run draws from its own stream (seed, index) so results do not depend on threads."""
    if not cfgs:
        return []
    designs: dict[Any, ControllerVectors] = {}
    ris = [prepare(c, designs) for c in cfgs]
    r0 = ris[0]
    for r in ris[1:]:
        if not np.array_equal(r.tm, r0.tm):
            raise ValueError("a batch must share run timing and metric sampling")
    n = len(ris)
    metrics = np.zeros((n, N_MT))
    tm = r0.tm.copy()
    tm[TM_RECORD_EVERY] = 0
    run_many(
        np.stack([r.pl for r in ris]),
        np.stack([r.ctrl.axp for r in ris]),
        np.stack([r.ctrl.alt for r in ris]),
        np.stack([r.ctrl.theta0 for r in ris]),
        np.stack([r.ctrl.theta_ideal for r in ris]),
        np.stack([r.cp for r in ris]),
        np.stack([r.nm for r in ris]),
        np.stack([r.x0 for r in ris]),
        tm,
        metrics,
        np.stack([rng_mod.new_state(r.seed) for r in ris]),
    )
    return [
        metrics_from_vector(metrics[j], ris[j].ctrl.theta_ideal, r0.sample_period_s)
        for j in range(n)
    ]
