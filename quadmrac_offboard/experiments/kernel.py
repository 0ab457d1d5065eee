"""Compiled closed loop: plant (sim_bridge) + the one control step, for batch runs.

``run_kernel`` simulates one run and accumulates the tables' norms on the fly (so a batch
of thousands of runs needs no traces); it can also record traces for figures.
``run_many`` runs a batch in parallel (numba prange), one independent seeded stream each.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from quadmrac_offboard.common.jit import hot
from quadmrac_offboard.control.layout import (
    D_ENORM,
    D_MU,
    D_THETA,
    D_XM0,
    D_XM1,
    N_CMD,
    N_DA,
    N_DIAG,
    N_MEAS,
    N_STATE,
    N_U,
    S_THETA,
)
from quadmrac_offboard.control.step import control_step_into, reset_state
from sim_bridge.disturbances import measure
from sim_bridge.dynamics import N_X, X_Z, rk4_step
from sim_bridge.stepping import draws_at

# Command shape codes.
CMD_CONSTANT, CMD_SQUARE, CMD_SINE, CMD_STEP = range(4)
CMD_CODES = {"constant": CMD_CONSTANT, "square": CMD_SQUARE, "sine": CMD_SINE, "step": CMD_STEP}
# Command parameter columns (rows: roll, pitch, yaw, altitude).
K_KIND, K_AMP, K_PERIOD, K_OFFSET, K_DELAY = range(5)
N_K = 5

# Metrics vector.
MT_SUM_E2 = 0  # + axis: Σ‖e_k‖² over samples
MT_SUP_E = 3  # + axis: sup ‖e(t)‖, t >= sup_after
MT_SUM_TH2 = 6  # + axis: Σ Θ̃_k²
MT_SUP_TH = 9  # + axis: sup |Θ̃(t)|, t >= sup_after
MT_THETA_FINAL = 12  # + axis
MT_N = 15  # number of samples
MT_ALT_SUM_E2 = 16
MT_Z_FINAL = 17
MT_DIVERGED = 18  # 1 if the state became non-finite (run stopped there)
MT_T_END = 19  # simulated time reached
MT_MAX_THETA_ABS = 20  # + axis: max |Θ̂(t)| over the whole run
N_MT = 23

REC_COLUMNS = (
    ["t"]
    + ["phi", "phi_d", "theta", "theta_d", "psi", "psi_d", "z", "z_d"]
    + ["xm_roll", "xm_roll_d", "xm_pitch", "xm_pitch_d", "xm_yaw", "xm_yaw_d"]
    + ["r_roll", "r_pitch", "r_yaw", "r_z"]
    + ["theta_hat_roll", "theta_hat_pitch", "theta_hat_yaw"]
    + ["u_f", "u_tx", "u_ty", "u_tz"]
    + ["e_norm_roll", "e_norm_pitch", "e_norm_yaw"]
    + ["mu_roll", "mu_pitch", "mu_yaw"]
    + ["w1", "w2", "w3", "w4"]
)
N_REC = len(REC_COLUMNS)


@hot
def _square_high(tau: float, period: float) -> bool:
    """sin(2π τ/period) >= 0, computed without the sine away from the edges.

    The sine was a tenth of a 1 kHz run's time. More than 1e-9 of a cycle from an edge
    its sign is certain; at an edge the sine itself decides, so the wave is the same."""
    cycles = tau / period
    ph = cycles - np.floor(cycles)  # a float floor: math.floor would go through an int
    if 1e-9 < ph < 0.5 - 1e-9:
        return True
    if 0.5 + 1e-9 < ph < 1.0 - 1e-9:
        return False
    return math.sin(2.0 * math.pi * tau / period) >= 0.0


@hot
def command_at(cp: np.ndarray, t: float, out: np.ndarray) -> None:
    """r(t) for the four channels from the (4, N_K) command parameters."""
    for c in range(4):
        kind = int(cp[c, K_KIND])
        v = cp[c, K_OFFSET]
        tau = t - cp[c, K_DELAY]
        if tau >= 0.0 and kind != CMD_CONSTANT:
            a = cp[c, K_AMP]
            if kind == CMD_SQUARE:
                v += a if _square_high(tau, cp[c, K_PERIOD]) else -a
            elif kind == CMD_SINE:
                v += a * math.sin(2.0 * math.pi * tau / cp[c, K_PERIOD])
            else:  # CMD_STEP
                v += a
        out[c] = v


@hot
def accumulate_sample(
    metrics: np.ndarray, diag: np.ndarray, theta_ideal: np.ndarray, ez: float, past_sup: bool
) -> None:
    """One sample of the tables' norms into the metrics vector: Σ‖e‖², ΣΘ̃², the altitude
    error, and the sup norms once ``past_sup``. The online controller accumulates its
    flight with this same function, so a flight and a batch run are scored alike."""
    metrics[MT_N] += 1.0
    for i in range(3):
        en = diag[i * N_DA + D_ENORM]
        th = diag[i * N_DA + D_THETA] - theta_ideal[i]
        metrics[MT_SUM_E2 + i] += en * en
        metrics[MT_SUM_TH2 + i] += th * th
        if past_sup:
            if en > metrics[MT_SUP_E + i]:
                metrics[MT_SUP_E + i] = en
            if abs(th) > metrics[MT_SUP_TH + i]:
                metrics[MT_SUP_TH + i] = abs(th)
    metrics[MT_ALT_SUM_E2] += ez * ez


# Per-run buffers of run_kernel: RK4 work and the loop's vectors (see scratch rows there).
WORK_SHAPE = (6, N_X)
SCRATCH_SHAPE = (8, max(N_X, N_STATE, N_DIAG))


@hot
def run_kernel(
    pl: np.ndarray,
    axp: np.ndarray,
    alt: np.ndarray,
    theta0: np.ndarray,
    theta_ideal: np.ndarray,
    cp: np.ndarray,
    zeta_std: np.ndarray,
    zeta_max: float,
    zeta_hold: int,
    sens_std: np.ndarray,
    sens_hold: int,
    x0: np.ndarray,
    n_steps: int,
    ctrl_every: int,
    dt: float,
    metric_every: int,
    sup_start: int,
    record_every: int,
    rec: np.ndarray,
    metrics: np.ndarray,
    rng: np.ndarray,
    work: np.ndarray,
    scratch: np.ndarray,
) -> None:
    """One closed-loop run of ``n_steps`` physics steps; ``rec`` may have 0 rows.

    ``work`` (WORK_SHAPE) and ``scratch`` (SCRATCH_SHAPE) are the caller's zeroed buffers:
    with them given the loop allocates nothing and needs no reference counting (see
    :mod:`quadmrac_offboard.common.jit`)."""
    x = scratch[0, :N_X]
    state = scratch[1, :N_STATE]
    meas = scratch[2, :N_MEAS]
    cmd = scratch[3, :N_CMD]
    r4 = scratch[4, :4]
    u = scratch[5, :N_U]
    diag = scratch[6, :N_DIAG]
    zeta = scratch[7, :6]
    noise = scratch[7, 6:14]
    for q in range(N_X):
        x[q] = x0[q]
    metrics[:] = 0.0
    n_rec = rec.shape[0]
    ctrl_dt = dt * ctrl_every
    # The run starts from a known rest state: the reference models start there, not at a
    # noisy first sample. The first control step then sees the noisy measurement.
    measure(x, noise, meas)
    reset_state(state, meas, theta0)
    for k in range(n_steps):
        t = k * dt
        draws_at(k, rng, zeta_std, zeta_max, zeta_hold, sens_std, sens_hold, zeta, noise)
        if k % ctrl_every == 0:
            measure(x, noise, meas)
            command_at(cp, t, r4)
            for c in range(4):
                cmd[c] = r4[c]
            control_step_into(axp, alt, state, meas, cmd, ctrl_dt, u, diag)
            for i in range(3):
                th = diag[i * N_DA + D_THETA]
                if abs(th) > metrics[MT_MAX_THETA_ABS + i]:
                    metrics[MT_MAX_THETA_ABS + i] = abs(th)
        if k % metric_every == 0:
            accumulate_sample(metrics, diag, theta_ideal, r4[3] - x[X_Z], k >= sup_start)
        if record_every > 0 and k % record_every == 0:
            j = k // record_every
            if j < n_rec:
                row = rec[j]
                row[0] = t
                for q in range(8):
                    row[1 + q] = x[q]
                for i in range(3):
                    row[9 + 2 * i] = diag[i * N_DA + D_XM0]
                    row[10 + 2 * i] = diag[i * N_DA + D_XM1]
                for c in range(4):
                    row[15 + c] = r4[c]
                for i in range(3):
                    row[19 + i] = diag[i * N_DA + D_THETA]
                for c in range(4):
                    row[22 + c] = u[c]
                for i in range(3):
                    row[26 + i] = diag[i * N_DA + D_ENORM]
                    row[29 + i] = diag[i * N_DA + D_MU]
                for q in range(4):
                    row[32 + q] = x[8 + q]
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
    zeta_std: np.ndarray,
    zeta_max: np.ndarray,
    zeta_hold: int,
    sens_std: np.ndarray,
    sens_hold: int,
    x0: np.ndarray,
    n_steps: int,
    ctrl_every: int,
    dt: float,
    metric_every: int,
    sup_start: int,
    metrics: np.ndarray,
    rngs: np.ndarray,
) -> None:
    """A batch: every per-run input carries a leading run axis; no traces are recorded."""
    n = metrics.shape[0]
    for j in prange(n):
        rec = np.zeros((0, N_REC))
        work = np.zeros(WORK_SHAPE)
        scratch = np.zeros(SCRATCH_SHAPE)
        run_kernel(
            pl[j],
            axp[j],
            alt[j],
            theta0[j],
            theta_ideal[j],
            cp[j],
            zeta_std[j],
            zeta_max[j],
            zeta_hold,
            sens_std[j],
            sens_hold,
            x0[j],
            n_steps,
            ctrl_every,
            dt,
            metric_every,
            sup_start,
            0,
            rec,
            metrics[j],
            rngs[j],
            work,
            scratch,
        )
