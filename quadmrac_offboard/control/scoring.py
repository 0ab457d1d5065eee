"""How a run is scored, online and in batch: the norms of PAPER.md §5 accumulated one
sample at a time into a metrics vector (so a batch of thousands of runs needs no traces),
and turned into named norms at the end. The batch kernel, the flight and replay all
accumulate with :func:`accumulate_sample`, so a flight and a batch run are scored alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadmrac_offboard.common.jit import hot
from quadmrac_offboard.control.layout import AXES, D_ENORM, D_THETA, N_DA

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


@hot
def accumulate_sample(
    metrics: np.ndarray, diag: np.ndarray, theta_ideal: np.ndarray, ez: float, past_sup: bool
) -> None:
    """One sample of the tables' norms into the metrics vector: Σ‖e‖², ΣΘ̃², the altitude
    error, and the sup norms once ``past_sup``."""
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


@hot
def track_theta_peak(metrics: np.ndarray, diag: np.ndarray) -> None:
    """max |Θ̂(t)| per axis, at every control step (drift shows here first)."""
    for i in range(3):
        th = diag[i * N_DA + D_THETA]
        if abs(th) > metrics[MT_MAX_THETA_ABS + i]:
            metrics[MT_MAX_THETA_ABS + i] = abs(th)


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
    """Accumulators -> norms. ‖x‖_discrete = sqrt(Σ|x_k|²) over the samples,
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
