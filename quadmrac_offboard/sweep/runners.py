"""What a worker does with a chunk: each run on the batch kernel or as a virtual-clock flight,
scored into one row of plain values.

Batch runs use the batch simulator's own pieces (``experiments.simulate.prepare``, the
compiled ``run_kernel``, ``metrics_from_vector``), one run at a time on one core (a Dask
worker is one process, one thread): the numbers are those of ``simulate``/
``simulate_batch`` for the same config and seed, bit for bit (tests/test_sweep.py). Two
things are added: the true plant may differ from the nominal one the controller is
designed for (``uncertainty.*``), and the run is traced every ``metrics.record_period_s``
so the true tracking error (true angle - reference model, what sensor noise hides from e)
can be scored. Virtual runs are :func:`faults.virtual_flight.fly_virtual`: link, sensor
and plant faults through the real vehicle logic, session and codec.

Columns (``result_columns``): per axis (``roll_``, ``pitch_``, ``yaw_`` + name) every
metric of tables.json, the true tracking error rms and the peak |Θ̂|; per run the means
over axes (``e_rms``, ``true_e_rms``), the largest peak (``theta_hat_peak``), altitude,
divergence and the simulated time reached.
"""

from __future__ import annotations

import dataclasses
import math
import os
import socket
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.fault_profile import FaultProfile, PlantFaults
from quadmrac_offboard.control.layout import AXES
from quadmrac_offboard.sweep.chunks import ChunkResult, ChunkTask, RunTask

AXIS_METRICS = (
    "e_norm_discrete",
    "e_l2",
    "e_rms",
    "e_sup",
    "theta_err_norm_discrete",
    "theta_err_l2",
    "theta_err_sup",
    "c1",
    "c2",
    "c2_as_printed",
    "theta_hat_final",
    "theta_ideal",
    "true_e_rms",
    "theta_hat_peak",
)
RUN_METRICS = {
    "diverged": "bool",
    "t_end_s": "float64",
    "altitude_e_rms": "float64",
    "z_final_m": "float64",
    "e_rms": "float64",
    "true_e_rms": "float64",
    "theta_hat_peak": "float64",
}
VIRTUAL_AXIS_EXTRA = ("theta_err_max",)
VIRTUAL_RUN_EXTRA = {
    "theta_err_max": "float64",
    "crashed": "bool",
    "failed": "bool",
    "phase": "string",
    "error": "string",
    "failsafes": "int64",
    "link_losses": "int64",
    "recoveries": "int64",
    "samples": "int64",
}
ID_COLUMNS = {"run": "int64", "point": "int64", "seed": "int64"}


def result_columns(runner: str) -> dict[str, str]:
    """The result columns a runner fills, with their types."""
    cols: dict[str, str] = {}
    extra_axis = VIRTUAL_AXIS_EXTRA if runner == "virtual" else ()
    for ax in AXES:
        for m in AXIS_METRICS + extra_axis:
            cols[f"{ax}_{m}"] = "float64"
    cols.update(RUN_METRICS)
    if runner == "virtual":
        cols.update(VIRTUAL_RUN_EXTRA)
    return cols


def seeded(cfg: ExperimentConfig, seed: int) -> ExperimentConfig:
    """The config with ``run.seed`` = seed (validated by the spec: an integer >= 0)."""
    if cfg.run.seed == seed:
        return cfg
    return dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, seed=seed))


def _rms(d: np.ndarray, wrap: bool) -> float:
    """rms of an angle error (``wrap``: taken into (-π, π] first, for yaw)."""
    if wrap:
        d = (d + np.pi) % (2 * np.pi) - np.pi
    return math.sqrt(float(d @ d) / d.size) if d.size else float("nan")


def _summaries(row: dict[str, Any]) -> None:
    row["e_rms"] = sum(row[f"{ax}_e_rms"] for ax in AXES) / len(AXES)
    row["true_e_rms"] = sum(row[f"{ax}_true_e_rms"] for ax in AXES) / len(AXES)
    row["theta_hat_peak"] = float(max(row[f"{ax}_theta_hat_peak"] for ax in AXES))


@dataclass
class _PointInputs:
    """What every run of one point shares: the kernel's inputs but the seed, the true
    plant, the bounds, the trace buffer."""

    ri: Any
    pl: np.ndarray
    x0: np.ndarray
    tm: np.ndarray
    rec: np.ndarray
    every: int
    bounds: dict[str, Any]


class BatchRunner:
    """Batch runs, one after another; a point's inputs are built once for its seeds."""

    def __init__(self) -> None:
        self.designs: dict[Any, Any] = {}
        self.buffers: dict[int, np.ndarray] = {}
        self._last: tuple[ExperimentConfig, Any, float, _PointInputs] | None = None

    def _point(self, t: RunTask, period_s: float) -> _PointInputs:
        # The seeds of a point come one after another, sharing one config object (the
        # cache holds it, so no other object can take its id).
        last = self._last
        if last is not None and last[0] is t.cfg and last[1:3] == (t.uncertainty, period_s):
            return last[3]
        from quadmrac_offboard.control.build import axis_bounds
        from quadmrac_offboard.experiments.kernel import TM_RECORD_EVERY
        from quadmrac_offboard.experiments.simulate import prepare
        from quadmrac_offboard.sweep.plan import true_error_steps
        from sim_bridge.plant_backend import initial_state

        cfg = t.cfg
        ri = prepare(cfg, self.designs)  # run.seed plays no part in these inputs
        pl, x0 = ri.pl, ri.x0
        if not t.uncertainty.nominal:
            pl = t.uncertainty.apply_to_vector(ri.pl, cfg.plant, "<sweep>")
            x0 = initial_state(cfg.initial, pl)
        every = true_error_steps(period_s, cfg.run.dt_s) if period_s > 0 else 0
        tm = ri.tm.copy()
        tm[TM_RECORD_EVERY] = every
        n_rec = (ri.n_steps + every - 1) // every if every else 0
        rec = self.buffers.get(n_rec)
        if rec is None:
            from quadmrac_offboard.control.trace import empty_rows

            rec = self.buffers[n_rec] = empty_rows(n_rec)
        sigma = cfg.mrac.sigma
        bounds = axis_bounds(ri.ctrl, sigma, cfg.perturbation.zeta_max) if sigma > 0 else {}
        p = _PointInputs(ri, pl, x0, tm, rec, every, bounds)
        self._last = (t.cfg, t.uncertainty, period_s, p)
        return p

    def run(self, t: RunTask, true_error_period_s: float = 0.02) -> dict[str, Any]:
        from quadmrac_offboard.control.scoring import N_MT, metrics_from_vector
        from quadmrac_offboard.control.trace import TR_TRUE, TR_XM
        from quadmrac_offboard.experiments.kernel import SCRATCH_SHAPE, WORK_SHAPE, run_kernel
        from sim_bridge import rng as rng_mod

        p = self._point(t, true_error_period_s)
        ri, c, rec = p.ri, p.ri.ctrl, p.rec
        m = np.zeros(N_MT)
        run_kernel(
            p.pl,
            c.axp,
            c.alt,
            c.theta0,
            c.theta_ideal,
            ri.cp,
            ri.nm,
            p.x0,
            p.tm,
            rec,
            m,
            rng_mod.new_state(t.seed),
            np.zeros(WORK_SHAPE),
            np.zeros(SCRATCH_SHAPE),
        )
        met = metrics_from_vector(m, c.theta_ideal, ri.sample_period_s)
        n = 0
        if p.every:
            k_end = round(met.t_end_s / float(t.cfg.run.dt_s))
            n = min(rec.shape[0], (k_end + p.every - 1) // p.every)  # rows the run wrote
        row: dict[str, Any] = {"run": t.run, "point": t.point, "seed": t.seed}
        for i, ax in enumerate(AXES):
            a = met.axes[ax]
            b = p.bounds.get(ax)
            true_e = float("nan")
            if n:
                true_e = _rms(rec[:n, TR_TRUE + 2 * i] - rec[:n, TR_XM + 2 * i], ax == "yaw")
            row.update(
                {
                    f"{ax}_e_norm_discrete": a.e_norm_discrete,
                    f"{ax}_e_l2": a.e_l2,
                    f"{ax}_e_rms": a.e_rms,
                    f"{ax}_e_sup": a.e_sup,
                    f"{ax}_theta_err_norm_discrete": a.theta_err_norm_discrete,
                    f"{ax}_theta_err_l2": a.theta_err_l2,
                    f"{ax}_theta_err_sup": a.theta_err_sup,
                    f"{ax}_c1": None if b is None else b.c1,
                    f"{ax}_c2": None if b is None else b.c2,
                    f"{ax}_c2_as_printed": None if b is None else b.c2_as_printed,
                    f"{ax}_theta_hat_final": a.theta_hat_final,
                    f"{ax}_theta_ideal": a.theta_ideal,
                    f"{ax}_true_e_rms": true_e,
                    f"{ax}_theta_hat_peak": a.theta_hat_max_abs,
                }
            )
        row.update(
            {
                "diverged": met.diverged,
                "t_end_s": met.t_end_s,
                "altitude_e_rms": met.altitude_e_rms,
                "z_final_m": met.z_final_m,
            }
        )
        _summaries(row)
        return row


def _finite_or_nan(v: Any) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return float("nan")
    return f


def virtual_run(t: RunTask) -> dict[str, Any]:
    """One flight on the virtual clock, scored like a batch run (plus the flight's own
    outcome: phase, error, failsafes, link losses, recoveries)."""
    from quadmrac_offboard.control.build import axis_bounds, controller_for
    from quadmrac_offboard.control.trace import TR_T
    from quadmrac_offboard.faults.virtual_flight import THETA_COLS, fly_virtual

    cfg = seeded(t.cfg, t.seed)
    prof = t.profile if t.profile is not None else FaultProfile(name="none")
    events = t.uncertainty.plant_events(cfg.plant)
    prof = dataclasses.replace(
        prof,
        seed=prof.seed + t.seed_index,
        plant=PlantFaults(events=events + prof.plant.events) if events else prof.plant,
    )
    r = fly_virtual(cfg, prof, cfg.run.duration_s)
    s = r.summary
    rate = float(s["control_rate_hz"] or 0.0)
    ts = 1.0 / rate if rate > 0 else cfg.run.control_period_s
    try:
        printed = {
            ax: b.c2_as_printed
            for ax, b in axis_bounds(
                controller_for(cfg, s["output"]), cfg.mrac.sigma, cfg.perturbation.zeta_max
            ).items()
        }
    except (ValueError, ZeroDivisionError, TypeError):
        printed = {ax: float("nan") for ax in AXES}
    row: dict[str, Any] = {"run": t.run, "point": t.point, "seed": t.seed}
    late = r.trace[:, TR_T] >= cfg.metrics.sup_after_s if len(r.trace) else np.zeros(0, bool)
    for i, ax in enumerate(AXES):
        a = s["axes"][ax]
        col = THETA_COLS[i]
        th = r.trace[:, col] if r.trace.shape[1] > col else np.zeros(0)
        err = np.abs(th - a["theta_ideal"])
        late_err = err[late[: err.size]] if err.size else err
        row.update(
            {
                f"{ax}_e_norm_discrete": a["e_norm_discrete"],
                f"{ax}_e_l2": a["e_norm_discrete"] * math.sqrt(ts),
                f"{ax}_e_rms": a["e_rms"],
                f"{ax}_e_sup": a["e_sup"],
                f"{ax}_theta_err_norm_discrete": a["theta_err_norm_discrete"],
                f"{ax}_theta_err_l2": a["theta_err_norm_discrete"] * math.sqrt(ts),
                f"{ax}_theta_err_sup": float(late_err.max()) if late_err.size else 0.0,
                f"{ax}_c1": a["c1"],
                f"{ax}_c2": a["c2"],
                f"{ax}_c2_as_printed": printed[ax],
                f"{ax}_theta_hat_final": a["theta_hat_final"],
                f"{ax}_theta_ideal": a["theta_ideal"],
                f"{ax}_true_e_rms": r.true_e_rms[ax],
                f"{ax}_theta_hat_peak": a["theta_hat_max_abs"],
                f"{ax}_theta_err_max": float(err.max()) if err.size else 0.0,
            }
        )
    _summaries(row)
    e_mean = row["e_rms"]
    failed = s["phase"] != "DONE" or r.crashed or not math.isfinite(e_mean)
    row.update(
        {
            "diverged": bool(r.crashed or not math.isfinite(e_mean)),
            "t_end_s": float(s["duration_s"]),
            "altitude_e_rms": _finite_or_nan(s["altitude"]["e_rms"]),
            "z_final_m": _finite_or_nan(s["altitude"]["final_m"]),
            "theta_err_max": max(row[f"{ax}_theta_err_max"] for ax in AXES),
            "crashed": bool(r.crashed),
            "failed": bool(failed),
            "phase": str(s["phase"]),
            "error": str(s["error"] or ""),
            "failsafes": len(r.failsafes),
            "link_losses": int(s["link"]["losses"]),
            "recoveries": int(s["recoveries"]),
            "samples": int(s["samples"]),
        }
    )
    return row


_BATCH: BatchRunner | None = None  # one per worker process: designs and buffers kept


def run_chunk(task: ChunkTask) -> ChunkResult:
    """A chunk's runs, in order (the function Dask runs on a worker)."""
    global _BATCH
    t0 = time.perf_counter()
    c0 = time.process_time()
    rows: list[dict[str, Any]] = []
    if task.runner == "batch":
        if _BATCH is None:
            _BATCH = BatchRunner()
        rows = [_BATCH.run(t, task.true_error_period_s) for t in task.runs]
    elif task.runner == "virtual":
        rows = [virtual_run(t) for t in task.runs]
    else:
        raise ValueError(f"unknown runner {task.runner!r}")
    return ChunkResult(
        chunk=task.chunk,
        rows=rows,
        compute_s=time.perf_counter() - t0,
        cpu_s=time.process_time() - c0,
        simulated_s=float(sum(r["t_end_s"] for r in rows)),
        worker=f"{socket.gethostname()}:{os.getpid()}",
    )


def warm_up() -> float:
    """Load (or compile) the batch kernel in this process: a 0.1 s run; its wall time."""
    from quadmrac_offboard.common.config import ExperimentConfig as Cfg
    from quadmrac_offboard.sweep.uncertainty import Uncertainty

    t0 = time.perf_counter()
    cfg = Cfg().replace(run__duration_s=0.1, run__dt_s=0.001, run__control_period_s=0.001)
    BatchRunner().run(RunTask(0, 0, 1, 0, cfg, Uncertainty(), None))
    return time.perf_counter() - t0
