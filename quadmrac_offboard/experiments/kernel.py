"""Compiled closed loop: plant (sim_bridge) + the one control step, for batch runs.

``run_kernel`` simulates one run and accumulates the tables' norms on the fly (so a batch
of thousands of runs needs no traces); it can also record traces (control/trace.py's
schema) for figures. ``run_many`` runs a batch in parallel (numba prange), one
independent seeded stream each, tracing the runs asked for.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from quadmrac_offboard.common.jit import hot
from quadmrac_offboard.control.layout import (
    N_CMD,
    N_DIAG,
    N_MEAS,
    N_STATE,
    N_U,
    S_THETA,
)
from quadmrac_offboard.control.reference import N_R, R_Z, command_at
from quadmrac_offboard.control.scoring import (
    MT_DIVERGED,
    MT_T_END,
    MT_THETA_FINAL,
    MT_Z_FINAL,
    accumulate_sample,
    accumulate_truth,
    track_extended,
    track_theta_peak,
)
from quadmrac_offboard.control.step import control_step_into, reset_state
from quadmrac_offboard.control.trace import N_TRACE, TR_ROTOR, trace_row
from sim_bridge.disturbances import N_DR, measure
from sim_bridge.dynamics import N_X, X_W, X_Z, rk4_step
from sim_bridge.stepping import draws_at

# Timing vector of a run (whole numbers stored as floats: exact below 2**53).
TM_N_STEPS = 0  # physics steps in the run
TM_CTRL_EVERY = 1  # physics steps per control step
TM_DT = 2  # physics step (s)
TM_METRIC_EVERY = 3  # physics steps per metric sample
TM_SUP_START = 4  # first physics step of the sup norms
TM_RECORD_EVERY = 5  # physics steps per trace row (0: no trace)
# 1: also accumulate the norms that need the true state (scoring.accumulate_truth). About
# 25 ns per metric sample: 13 % of a 1 kHz step; a sweep that needs only the paper's norms
# can turn it off (simulate_batch(truth=False)).
TM_TRUTH = 6
N_TM = 7

# Per-run buffers of run_kernel: RK4 work and the loop's vectors (see scratch rows there).
WORK_SHAPE = (6, N_X)
SCRATCH_SHAPE = (9, max(N_X, N_STATE, N_DIAG, N_DR))


@hot
def run_kernel(
    pl: np.ndarray,
    axp: np.ndarray,
    alt: np.ndarray,
    theta0: np.ndarray,
    theta_ideal: np.ndarray,
    cp: np.ndarray,
    nm: np.ndarray,
    x0: np.ndarray,
    tm: np.ndarray,
    rec: np.ndarray,
    metrics: np.ndarray,
    rng: np.ndarray,
    work: np.ndarray,
    scratch: np.ndarray,
) -> None:
    """One closed-loop run: plant ``pl`` from ``x0``, controller (``axp``, ``alt``,
    ``theta0``), commands ``cp``, noise model ``nm`` (sim_bridge.disturbances NM_*), timing
    ``tm`` (TM_*); ``rec`` (trace rows, may have 0) and ``metrics`` are written.

    ``work`` (WORK_SHAPE) and ``scratch`` (SCRATCH_SHAPE) are the caller's zeroed buffers:
    with them given the loop allocates nothing and needs no reference counting (see
    :mod:`quadmrac_offboard.common.jit`)."""
    x = scratch[0, :N_X]
    state = scratch[1, :N_STATE]
    meas = scratch[2, :N_MEAS]
    cmd = scratch[3, :N_CMD]
    r4 = scratch[4, :N_R]
    u = scratch[5, :N_U]
    diag = scratch[6, :N_DIAG]
    dr = scratch[7, :N_DR]
    truth = scratch[8, :N_MEAS]
    n_steps = int(tm[TM_N_STEPS])
    ctrl_every = int(tm[TM_CTRL_EVERY])
    dt = tm[TM_DT]
    metric_every = int(tm[TM_METRIC_EVERY])
    sup_start = int(tm[TM_SUP_START])
    record_every = int(tm[TM_RECORD_EVERY])
    truth_on = tm[TM_TRUTH] != 0.0
    for q in range(N_X):
        x[q] = x0[q]
    metrics[:] = 0.0
    n_rec = rec.shape[0]
    ctrl_dt = dt * ctrl_every
    zeta = dr[:6]
    # The run starts from a known rest state: the reference models start there, not at a
    # noisy first sample. The first control step then sees the noisy measurement.
    measure(x, dr, meas)
    reset_state(state, meas, theta0)
    for k in range(n_steps):
        t = k * dt
        draws_at(k, rng, nm, dr)
        if k % ctrl_every == 0:
            measure(x, dr, meas)
            command_at(cp, t, r4)
            for c in range(N_R):
                cmd[c] = r4[c]
            control_step_into(axp, alt, state, meas, cmd, ctrl_dt, u, diag)
            track_theta_peak(metrics, diag)
            track_extended(metrics, state)
        if k % metric_every == 0:
            accumulate_sample(metrics, diag, theta_ideal, r4[R_Z] - x[X_Z], k >= sup_start)
            if truth_on:
                # the state before this step's RK4: the instant the measurement was taken at
                accumulate_truth(metrics, diag, x, meas, k >= sup_start)
        if record_every > 0 and k % record_every == 0:
            j = k // record_every
            if j < n_rec:
                row = rec[j]
                for q in range(N_MEAS):
                    truth[q] = x[q]
                trace_row(row, t, t, meas, truth, r4, u, diag, 0.0)
                for q in range(4):
                    row[TR_ROTOR + q] = x[X_W + q]
        rk4_step(pl, x, u, zeta, dt, work)
        finite = True
        for q in range(N_X):
            if not math.isfinite(x[q]):
                finite = False
        if not finite:
            metrics[MT_DIVERGED] = 1.0
            metrics[MT_T_END] = (k + 1) * dt
            return
    for i in range(3):
        metrics[MT_THETA_FINAL + i] = state[S_THETA + i]
    metrics[MT_Z_FINAL] = x[X_Z]
    metrics[MT_T_END] = n_steps * dt


@njit(cache=True, parallel=True)
def run_many(
    pl: np.ndarray,
    axp: np.ndarray,
    alt: np.ndarray,
    theta0: np.ndarray,
    theta_ideal: np.ndarray,
    cp: np.ndarray,
    nm: np.ndarray,
    x0: np.ndarray,
    tm: np.ndarray,
    metrics: np.ndarray,
    rngs: np.ndarray,
    recs: np.ndarray,
    trace_of: np.ndarray,
) -> None:
    """A batch: every per-run input carries a leading run axis (``tm`` is shared). Run j
    records its trace into ``recs[trace_of[j]]`` when trace_of[j] >= 0 (``recs``: traced
    runs x rows x N_TRACE; rows at tm's record period), else none."""
    n = metrics.shape[0]
    for j in prange(n):
        k = trace_of[j]
        rec = recs[k] if k >= 0 else np.zeros((0, N_TRACE))
        work = np.zeros(WORK_SHAPE)
        scratch = np.zeros(SCRATCH_SHAPE)
        run_kernel(
            pl[j],
            axp[j],
            alt[j],
            theta0[j],
            theta_ideal[j],
            cp[j],
            nm[j],
            x0[j],
            tm,
            rec,
            metrics[j],
            rngs[j],
            work,
            scratch,
        )
