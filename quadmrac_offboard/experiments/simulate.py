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
from quadmrac_offboard.control.layout import P_LAW
from quadmrac_offboard.control.reference import command_matrix
from quadmrac_offboard.control.scoring import N_MT, RunMetrics, metrics_from_vector
from quadmrac_offboard.control.trace import N_TRACE, TR_T, column, empty_rows
from quadmrac_offboard.experiments.kernel import (
    N_TM,
    SCRATCH_SHAPE,
    TM_CTRL_EVERY,
    TM_DT,
    TM_METRIC_EVERY,
    TM_N_STEPS,
    TM_RECORD_EVERY,
    TM_SUP_START,
    TM_TRUTH,
    WORK_SHAPE,
    run_kernel,
    run_many,
)
from quadmrac_offboard.experiments.lane_kernel import LANES, lane_eligible, run_lanes
from quadmrac_offboard.results import table
from sim_bridge import rng as rng_mod
from sim_bridge.disturbances import noise_model
from sim_bridge.plant_backend import initial_state, noise_stds, plant_from_config

# The batch model is the paper's plant driven by torques: it flies this output.
BATCH_OUTPUT = "actuator"
NO_SCALE = (1.0, 1.0, 1.0)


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
    tm[TM_TRUTH] = 1.0
    return tm


def prepare(
    cfg: ExperimentConfig,
    designs: dict[Any, ControllerVectors] | None = None,
    zeta_axis_scale: Sequence[float] = NO_SCALE,
) -> RunInputs:
    """Config -> kernel inputs (the controller designed from the nominal plant).

    ``designs`` memoises the design (Lyapunov solves, 0.4 ms per run) across the runs of a
    batch that share plant, reference model and gains, as a grid over seeds does.
    ``zeta_axis_scale`` scales ζ's std per axis (roll, pitch, yaw): the calibration's
    process-disturbance readings give yaw its own level, as ``sensor.angle_axis_scale``
    does for the sensor noise; the config has no such field for ζ (see docs/reproduction.md)."""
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
    zeta_std = zeta_std * np.repeat(np.asarray(zeta_axis_scale, dtype=float), 2)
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


def bounds_of(cfg: ExperimentConfig, ctrl: ControllerVectors | None = None) -> dict[str, Any]:
    """c1, c2 per axis of a run (none for the laws without σ)."""
    if not cfg.mrac.sigma > 0:
        return {}
    c = ctrl if ctrl is not None else controller_for(cfg, BATCH_OUTPUT)
    return axis_bounds(c, cfg.mrac.sigma, cfg.perturbation.zeta_max)


def simulate(
    cfg: ExperimentConfig, record: bool = True, zeta_axis_scale: Sequence[float] = NO_SCALE
) -> RunResult:
    """One closed-loop run of the batch model."""
    ri = prepare(cfg, zeta_axis_scale=zeta_axis_scale)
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
    bounds = bounds_of(cfg, c)
    if record and metrics.diverged:
        rec = rec[~np.isnan(rec[:, TR_T])]
    return RunResult(cfg=cfg, metrics=metrics, trace=rec, bounds=bounds)


def simulate_batch(
    cfgs: Sequence[ExperimentConfig],
    zeta_axis_scales: Sequence[Sequence[float]] | None = None,
    truth: bool = True,
    lanes: bool = False,
) -> list[RunMetrics]:
    """Many runs in parallel (no traces), in the order given. Runs that share dt, duration
    and sampling go to the parallel kernel together (a kernel call takes one timing); each
    run draws from its own stream (seed, index) so results do not depend on threads.
    ``zeta_axis_scales``: one per config (see :func:`prepare`), default none. ``truth``
    False skips the true-state norms (NaN then; kernel.TM_TRUTH says what that saves).
    ``lanes`` steps the runs that allow it LANES at a time across SIMD lanes
    (experiments/lane_kernel.py: the plant's sine and cosine by a polynomial, metrics
    equal to the scalar kernel's within 1e-12 of their scale); the rest as without."""
    return [r.metrics for r in simulate_many(cfgs, zeta_axis_scales, truth=truth, lanes=lanes)]


def simulate_many(
    cfgs: Sequence[ExperimentConfig],
    zeta_axis_scales: Sequence[Sequence[float]] | None = None,
    traced: Sequence[bool] | None = None,
    truth: bool = True,
    lanes: bool = False,
) -> list[RunResult]:
    """:func:`simulate_batch` with results: the runs flagged in ``traced`` are recorded
    (at their metrics.record_period_s) in the same parallel call, the others get an empty
    trace. A traced run equals :func:`simulate` of its config, bit for bit. ``lanes``: see
    :func:`simulate_batch` (traced runs take the scalar kernel)."""
    if not cfgs:
        return []
    n = len(cfgs)
    scales = zeta_axis_scales if zeta_axis_scales is not None else [NO_SCALE] * n
    flags = list(traced) if traced is not None else [False] * n
    if len(scales) != n or len(flags) != n:
        raise ValueError("zeta_axis_scales and traced: one per config")
    designs: dict[Any, ControllerVectors] = {}
    ris = [prepare(c, designs, z) for c, z in zip(cfgs, scales, strict=True)]
    groups: dict[bytes, list[int]] = {}
    for j, r in enumerate(ris):
        key = r.tm.copy()
        if not flags[j]:
            key[TM_RECORD_EVERY] = 0  # an untraced run's record period does not matter
        groups.setdefault(key.tobytes() + bytes([flags[j]]), []).append(j)
    out: list[RunResult | None] = [None] * n
    # The bounds depend on the design, σ and ζmax only: computed once for the runs that
    # share them (a grid over seeds: three eigen-solves per axis per run were half of a
    # 1000-run batch's set-up). Each result gets its own dict (the Bounds are frozen).
    bounds: dict[tuple[int, float, float], dict[str, Any]] = {}
    for idx in groups.values():
        traced_group = flags[idx[0]]
        if lanes and not traced_group:
            group = _run_lane_groups([ris[j] for j in idx], truth)
        else:
            group = _run_group([ris[j] for j in idx], traced_group, truth)
        for j, (m, rec) in zip(idx, group, strict=True):
            c, cfg = ris[j].ctrl, cfgs[j]
            shared = (id(c), cfg.mrac.sigma, cfg.perturbation.zeta_max)
            if shared not in bounds:
                bounds[shared] = bounds_of(cfg, c)
            out[j] = RunResult(cfg=cfg, metrics=m, trace=rec, bounds=dict(bounds[shared]))
    return [r for r in out if r is not None]


def _stacked(ris: list[RunInputs]) -> tuple[np.ndarray, ...]:
    """The per-run inputs of the batch kernels, stacked along a leading run axis: plant,
    controller (axp, alt, theta0, theta_ideal), commands, noise model, initial state."""
    return (
        np.stack([r.pl for r in ris]),
        np.stack([r.ctrl.axp for r in ris]),
        np.stack([r.ctrl.alt for r in ris]),
        np.stack([r.ctrl.theta0 for r in ris]),
        np.stack([r.ctrl.theta_ideal for r in ris]),
        np.stack([r.cp for r in ris]),
        np.stack([r.nm for r in ris]),
        np.stack([r.x0 for r in ris]),
    )


def _run_group(
    ris: list[RunInputs], traced: bool, truth: bool
) -> list[tuple[RunMetrics, np.ndarray]]:
    """One parallel kernel call over runs of the same timing, all traced or none."""
    r0 = ris[0]
    n = len(ris)
    metrics = np.zeros((n, N_MT))
    tm = r0.tm.copy()
    tm[TM_TRUTH] = 1.0 if truth else 0.0
    every = r0.record_every
    n_rec = (r0.n_steps + every - 1) // every if traced else 0
    if not traced:
        tm[TM_RECORD_EVERY] = 0
    recs = np.full((n if traced else 1, n_rec, N_TRACE), np.nan)
    trace_of = np.arange(n) if traced else np.full(n, -1)
    rngs = np.stack([rng_mod.new_state(r.seed) for r in ris])
    args = (*_stacked(ris), tm, metrics, rngs, recs, trace_of)
    run_many(*args)
    out = []
    for j in range(n):
        m = metrics_from_vector(metrics[j], ris[j].ctrl.theta_ideal, r0.sample_period_s)
        rec = recs[j] if traced else empty_rows(0)
        if traced and m.diverged:
            rec = rec[~np.isnan(rec[:, TR_T])]
        out.append((m, rec))
    return out


def _run_lane_groups(ris: list[RunInputs], truth: bool) -> list[tuple[RunMetrics, np.ndarray]]:
    """Untraced runs of one timing through the lane kernel where they allow it (same law
    per axis within a lane group; the last group of a law padded with copies of its last
    run, whose results are dropped), the others through :func:`_run_group`."""
    out: list[tuple[RunMetrics, np.ndarray] | None] = [None] * len(ris)
    by_law: dict[tuple[float, ...], list[int]] = {}
    scalar: list[int] = []
    for j, r in enumerate(ris):
        if lane_eligible(r.pl, r.ctrl.axp):
            by_law.setdefault(tuple(r.ctrl.axp[:, P_LAW]), []).append(j)
        else:
            scalar.append(j)
    if scalar:
        for j, res in zip(scalar, _run_group([ris[j] for j in scalar], False, truth), strict=True):
            out[j] = res
    lane_runs: list[int] = []
    laws: list[tuple[float, ...]] = []
    for law, idx in by_law.items():
        pad = -len(idx) % LANES
        lane_runs += idx + [idx[-1]] * pad
        laws += [law] * ((len(idx) + pad) // LANES)
    if lane_runs:
        group = [ris[j] for j in lane_runs]
        args = lane_arguments(group, laws, truth)
        run_lanes(*args)
        metrics = args[11]
        period = group[0].sample_period_s
        for q, j in enumerate(lane_runs):
            if out[j] is None:
                m = metrics_from_vector(metrics[q], ris[j].ctrl.theta_ideal, period)
                out[j] = (m, empty_rows(0))
    return [r for r in out if r is not None]


def lane_arguments(
    group: list[RunInputs], laws: list[tuple[float, ...]], truth: bool
) -> tuple[Any, ...]:
    """The arguments of lane_kernel.run_lanes for runs of one timing (a multiple of LANES,
    group i with the update laws ``laws[i]``); its metrics array (all zeros) is the 12th."""
    n = len(group)
    tm = group[0].tm.copy()
    tm[TM_TRUTH] = 1.0 if truth else 0.0
    tm[TM_RECORD_EVERY] = 0
    per_run = _stacked(group)
    cps = per_run[5]
    same_cp = np.array([bool(np.all(cps[a : a + LANES] == cps[a])) for a in range(0, n, LANES)])
    return (
        *per_run,
        tm,
        np.array(laws, dtype=float),
        same_cp,
        np.zeros((n, N_MT)),
        np.stack([rng_mod.new_state(r.seed) for r in group]),
    )
