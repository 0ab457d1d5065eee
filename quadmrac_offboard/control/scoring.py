"""How a run is scored, online and in batch: the norms of PAPER.md §5 accumulated one
sample at a time into a metrics vector (so a batch of thousands of runs needs no traces),
and turned into named norms at the end. The batch kernel, the flight and replay all
accumulate with :func:`accumulate_sample`, so a flight and a batch run are scored alike.

Where the plant's true state is known (the batch kernel), :func:`accumulate_truth` adds
what the measured error cannot show: the true tracking error x - xm (plant state against
the reference model), the sensor noise's own share of e, the split of the control effort
into its nominal and adaptive parts, and how often the dead-zone weight μ was off or full.
A flight does not call it; those norms are then NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadmrac_offboard.common.jit import hot
from quadmrac_offboard.control.layout import (
    AXES,
    D_ENORM,
    D_EPB,
    D_MU,
    D_PHI,
    D_THETA,
    D_UAD,
    D_UNOM,
    D_XM0,
    D_XM1,
    EX_BIAS,
    N_DA,
    N_EXT,
    N_EXT_STATE,
    S_EXT,
    S_THETA,
)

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
# accumulate_truth (batch only; the indices above are the flight's and stay as they are)
MT_SUM_ET2 = 23  # + axis: Σ‖x_k - xm_k‖², true (angle, rate) state against the reference
MT_SUP_ET = 26  # + axis: sup ‖x - xm‖², t >= sup_after (squared: no root per sample)
MT_SUM_ET_ANG2 = 29  # + axis: Σ (angle_k - xm angle_k)², the true angle error alone
MT_SUM_N2 = 32  # + axis: Σ‖meas_k - x_k‖², the sensor noise in the (angle, rate) pair
MT_SUM_UNOM2 = 35  # + axis: Σ u_nom², the fixed-gain part Kxᵀx + Kr r
MT_SUM_UAD2 = 38  # + axis: Σ u_ad², the adaptive part -Θ̂ᵀΦ
MT_SUM_MU = 41  # + axis: Σ μ (dead-zone weight; 1 for the laws without one)
MT_N_MU_OFF = 44  # + axis: samples with μ <= 0 (adaptation off)
MT_N_MU_FULL = 47  # + axis: samples with μ >= 1 (adaptation fully on)
MT_N_TRUTH = 50  # samples accumulate_truth has seen
MT_SUM_ABS_EPB = 51  # + axis: Σ|eᵀPB| (e-mod's leakage is Γσ|eᵀPB|, σ-mod's Γσ)
MT_SUM_PHI2 = 54  # + axis: Σ Φ² (the adaptive loop's gain on e scales with ΓΛΦ²)
# track_extended: the range each estimate of the extended law (ΔKx0, ΔKx1, ΔKr, Θ̂, d̂;
# layout.EXT_ESTIMATES) covered over the run, at N_EXT i + j for axis i, estimate j.
# They start at 0, where every estimate starts (the paper's axes: Θ̂ only, the rest 0).
MT_EXT_MIN = 57
MT_EXT_MAX = MT_EXT_MIN + 3 * N_EXT
N_MT = MT_EXT_MAX + 3 * N_EXT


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
def accumulate_truth(
    metrics: np.ndarray, diag: np.ndarray, truth: np.ndarray, meas: np.ndarray, past_sup: bool
) -> None:
    """One sample of the norms that need the plant's state ``truth`` (measurement order:
    φ, φ̇, θ, θ̇, ψ, ψ̇, ...), taken with the ``diag`` and ``meas`` of the control step of
    the same instant (so xm is the reference state e was formed with); and what says how
    strongly the adaptation can act: |eᵀPB| and the regressor Φ."""
    metrics[MT_N_TRUTH] += 1.0
    for i in range(3):
        b = i * N_DA
        xm0 = diag[b + D_XM0]
        xm1 = diag[b + D_XM1]
        t0 = truth[2 * i] - xm0
        t1 = truth[2 * i + 1] - xm1
        et2 = t0 * t0 + t1 * t1
        metrics[MT_SUM_ET2 + i] += et2
        metrics[MT_SUM_ET_ANG2 + i] += t0 * t0
        if past_sup and et2 > metrics[MT_SUP_ET + i]:
            metrics[MT_SUP_ET + i] = et2
        n0 = meas[2 * i] - truth[2 * i]
        n1 = meas[2 * i + 1] - truth[2 * i + 1]
        metrics[MT_SUM_N2 + i] += n0 * n0 + n1 * n1
        un = diag[b + D_UNOM]
        ua = diag[b + D_UAD]
        metrics[MT_SUM_UNOM2 + i] += un * un
        metrics[MT_SUM_UAD2 + i] += ua * ua
        metrics[MT_SUM_ABS_EPB + i] += abs(diag[b + D_EPB])
        ph = diag[b + D_PHI]
        metrics[MT_SUM_PHI2 + i] += ph * ph
        mu = diag[b + D_MU]
        metrics[MT_SUM_MU + i] += mu
        if mu <= 0.0:
            metrics[MT_N_MU_OFF + i] += 1.0
        elif mu >= 1.0:
            metrics[MT_N_MU_FULL + i] += 1.0


@hot
def track_theta_peak(metrics: np.ndarray, diag: np.ndarray) -> None:
    """max |Θ̂(t)| per axis, at every control step (drift shows here first)."""
    for i in range(3):
        th = diag[i * N_DA + D_THETA]
        if abs(th) > metrics[MT_MAX_THETA_ABS + i]:
            metrics[MT_MAX_THETA_ABS + i] = abs(th)


@hot
def track_extended(metrics: np.ndarray, state: np.ndarray) -> None:
    """Lowest and highest value of every estimate of the extended law so far (drift, and
    whether projection held them in their boxes)."""
    for i in range(3):
        ie = S_EXT + N_EXT_STATE * i
        for j in range(N_EXT):
            if j == 3:
                v = state[S_THETA + i]
            elif j == 4:
                v = state[ie + EX_BIAS]
            else:
                v = state[ie + j]  # EX_DKX0, EX_DKX1, EX_DKR are 0, 1, 2
            k = N_EXT * i + j
            if v < metrics[MT_EXT_MIN + k]:
                metrics[MT_EXT_MIN + k] = v
            if v > metrics[MT_EXT_MAX + k]:
                metrics[MT_EXT_MAX + k] = v


def estimate_ranges(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lowest, highest) of each estimate over the run, (3, N_EXT) each (zeros from a
    metrics vector without them)."""
    if m.shape[0] < N_MT:
        return np.zeros((3, N_EXT)), np.zeros((3, N_EXT))
    lo = m[MT_EXT_MIN : MT_EXT_MIN + 3 * N_EXT].reshape(3, N_EXT).copy()
    hi = m[MT_EXT_MAX : MT_EXT_MAX + 3 * N_EXT].reshape(3, N_EXT).copy()
    return lo, hi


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
    # From accumulate_truth (NaN where the true state is unknown, as in a flight).
    e_true_norm_discrete: float = math.nan  # ‖x - xm‖ of the sampled true state
    e_true_l2: float = math.nan
    e_true_rms: float = math.nan
    e_true_sup: float = math.nan
    e_true_angle_rms: float = math.nan  # rad: the attitude error alone
    noise_norm_discrete: float = math.nan  # ‖meas - x‖: what sensor noise alone puts in e
    u_nom_rms: float = math.nan  # N (roll, pitch) or N·m (yaw)
    u_ad_rms: float = math.nan
    mu_mean: float = math.nan
    mu_off_frac: float = math.nan  # share of samples with μ = 0
    mu_full_frac: float = math.nan  # share of samples with μ = 1
    epb_abs_mean: float = math.nan  # mean |eᵀPB|
    phi_rms: float = math.nan  # RMS of the regressor Φ (rad²/s²)


@dataclass(frozen=True)
class RunMetrics:
    axes: dict[str, AxisMetrics]
    altitude_e_rms: float
    z_final_m: float
    diverged: bool
    t_end_s: float
    sample_period_s: float
    # The extended law's estimates: lowest and highest over the run, per axis a tuple in
    # layout.EXT_ESTIMATES' order (tuples: RunMetrics compare with ==); None where the
    # source did not track them.
    estimates_min: tuple[tuple[float, ...], ...] | None = None
    estimates_max: tuple[tuple[float, ...], ...] | None = None


def metrics_from_vector(m: np.ndarray, theta_ideal: np.ndarray, sample_period: float) -> RunMetrics:
    """Accumulators -> norms. ‖x‖_discrete = sqrt(Σ|x_k|²) over the samples,
    L2 = sqrt(Σ|x_k|² Ts), RMS = sqrt(Σ|x_k|²/N)."""
    n = max(m[MT_N], 1.0)
    nt = m[MT_N_TRUTH] if m.shape[0] > MT_N_TRUTH else 0.0
    axes = {}
    for i, name in enumerate(AXES):
        se = m[MT_SUM_E2 + i]
        st = m[MT_SUM_TH2 + i]
        truth = _truth_norms(m, i, nt, sample_period) if nt > 0 else {}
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
            **truth,
        )
    lo, hi = (_nested(r) for r in estimate_ranges(m)) if m.shape[0] >= N_MT else (None, None)
    return RunMetrics(
        axes=axes,
        altitude_e_rms=math.sqrt(m[MT_ALT_SUM_E2] / n),
        z_final_m=float(m[MT_Z_FINAL]),
        diverged=bool(m[MT_DIVERGED]),
        t_end_s=float(m[MT_T_END]),
        sample_period_s=sample_period,
        estimates_min=lo,
        estimates_max=hi,
    )


def _nested(a: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in a)


def _truth_norms(m: np.ndarray, i: int, nt: float, sample_period: float) -> dict[str, float]:
    """The accumulate_truth norms of axis i (nt samples)."""
    set2 = m[MT_SUM_ET2 + i]
    return {
        "e_true_norm_discrete": math.sqrt(set2),
        "e_true_l2": math.sqrt(set2 * sample_period),
        "e_true_rms": math.sqrt(set2 / nt),
        "e_true_sup": math.sqrt(m[MT_SUP_ET + i]),
        "e_true_angle_rms": math.sqrt(m[MT_SUM_ET_ANG2 + i] / nt),
        "noise_norm_discrete": math.sqrt(m[MT_SUM_N2 + i]),
        "u_nom_rms": math.sqrt(m[MT_SUM_UNOM2 + i] / nt),
        "u_ad_rms": math.sqrt(m[MT_SUM_UAD2 + i] / nt),
        "mu_mean": float(m[MT_SUM_MU + i] / nt),
        "mu_off_frac": float(m[MT_N_MU_OFF + i] / nt),
        "mu_full_frac": float(m[MT_N_MU_FULL + i] / nt),
        "epb_abs_mean": float(m[MT_SUM_ABS_EPB + i] / nt),
        "phi_rms": math.sqrt(m[MT_SUM_PHI2 + i] / nt),
    }
