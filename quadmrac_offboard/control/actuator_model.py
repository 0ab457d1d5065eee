"""The actuators of one axis, identified in flight and compensated (docs/extended_mrac.md,
"The actuator model").

The law's design assumes the torque it computes acts at once. A real vehicle's rotors lag
(the F450's roll and pitch by about 50 ms) or, on yaw, lead (the reaction torque of rotors
changing speed comes before their drag). Per axis the model is

    acc = g (β u + (1 − β) T_τ) + c,    T_τ the command u through a first-order lag τ,

with acc the measured angular acceleration over a sample (the difference of the measured
rate), u the command sent. β = 0 is a pure lag, β > 1 a lead, τ = 0 no dynamics. For each τ
of a grid (1, ..., 10 steps of P_ACT_TAU_STEP) and β of BETAS a least-squares fit of (g, c)
runs on sums with exponential forgetting; every 25 samples the (τ, β) with the smallest
residual and its gain g inside the prior on Λ (the extended law's lambda_range about the
nominal) is chosen if it fits clearly better (by 20 %) than no dynamics.

The compensation then sends the u whose modelled torque over the next sample equals the
law's torque: through a first-order filter of P_ACT_TF_S for a lag (which bounds the
inverse's gain at about τ/τf), directly for a lead. Nothing of the vehicle is configured:
on a plant without actuator dynamics nothing is chosen and u passes unchanged.

The fit pauses while adaptation is frozen (a lost link); the compensation keeps running.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from quadmrac_offboard.control.layout import (
    AC_ACTIVE,
    AC_AF,
    AC_BETA,
    AC_CAND,
    AC_COUNT,
    AC_DT,
    AC_HAVE,
    AC_J,
    AC_LAM,
    AC_RATE_PREV,
    AC_S1,
    AC_SU,
    AC_SUU,
    AC_SUY,
    AC_SY,
    AC_SYY,
    AC_TF,
    AC_U_PREV,
    AK_A,
    AK_ST,
    AK_STT,
    AK_STY,
    AK_SUT,
    AK_T,
    N_AC_CAND,
    N_ACT_STATE,
    N_TAU,
    P_ACT_FORGET_S,
    P_ACT_G_HI,
    P_ACT_G_LO,
    P_ACT_ON,
    P_ACT_TAU_STEP,
    P_ACT_TF_S,
    P_U_MAX,
    P_U_MIN,
    S_ACT,
)

CHOOSE_EVERY = 25  # samples between choices of the model (0.1 s at 250 Hz)
BETTER = 0.8  # a lag must leave at most this share of the no-lag fit's residual
MIN_SECONDS = 5.0  # the fit's weight in seconds (forgetting sum of dt) before a choice
# The feedthroughs tried: a pure lag (0), partial (0.5), and leads (2-5: the F450's yaw,
# whose rotors' reaction torque comes first, is near 4). β = 1 is no dynamics (j = 0).
BETAS = (0.0, 0.5, 2.0, 3.0, 4.0, 5.0)


@njit(cache=True, inline="always")
def _base(axis: int) -> int:
    return S_ACT + N_ACT_STATE * axis


@njit(cache=True)
def fit(state: np.ndarray, axis: int, j: int, beta: float) -> tuple[float, float]:
    """(gain g, residual) of the least-squares fit acc = g z + c, z = β u + (1 − β) T_j
    (candidate j's lag; j = 0: z = u); residual inf where the fit is singular.

    z is linear in (u, T_j), so its sums follow from the sums of u and T_j: one set of
    sums serves every β. Two parameters per fit rather than three (u and T_j apart): u and
    its lag are too alike for a three-parameter fit, which answered with β of -6."""
    b = _base(axis)
    s1 = state[b + AC_S1]
    sy = state[b + AC_SY]
    syy = state[b + AC_SYY]
    if j == 0:
        szz = state[b + AC_SUU]
        sz = state[b + AC_SU]
        szy = state[b + AC_SUY]
    else:
        k = b + AC_CAND + N_AC_CAND * j
        w = 1.0 - beta
        szz = (
            beta * beta * state[b + AC_SUU]
            + 2.0 * beta * w * state[k + AK_SUT]
            + w * w * state[k + AK_STT]
        )
        sz = beta * state[b + AC_SU] + w * state[k + AK_ST]
        szy = beta * state[b + AC_SUY] + w * state[k + AK_STY]
    det = szz * s1 - sz * sz
    if not det > 1e-12 * szz * s1:
        return 0.0, math.inf
    g = (szy * s1 - sz * sy) / det
    c = (szz * sy - sz * szy) / det
    return g, syy - g * szy - c * sy


@njit(cache=True, inline="always")
def _plausible(axp: np.ndarray, axis: int, g: float) -> bool:
    """A gain outside the prior on Λ (mrac.extended.lambda_range about the nominal) is a fit
    fooled by what the axis model leaves out (another axis's torque leaking in after a
    rotor failure, an adaptive law's own jumps), not these actuators."""
    return axp[axis, P_ACT_G_LO] <= g <= axp[axis, P_ACT_G_HI]


@njit(cache=True)
def choose(axp: np.ndarray, state: np.ndarray, axis: int, dt: float) -> None:
    """The model compensated from now on: the best plausible fit over the grid of lags τ
    and feedthroughs β (BETAS) if it beats the no-dynamics fit clearly; the current one
    while it still does and nothing fits clearly better (hysteresis); else none. Every
    choice is checked again on the latest data: a model that stops fitting is dropped."""
    b = _base(axis)
    if state[b + AC_S1] * dt < MIN_SECONDS:
        return
    r0 = fit(state, axis, 0, 1.0)[1]
    best = 0
    beta_best = 1.0
    r_best = math.inf
    for j in range(1, N_TAU):
        for beta in BETAS:
            g, r = fit(state, axis, j, beta)
            if r < r_best and _plausible(axp, axis, g):
                best, beta_best, r_best = j, beta, r
    best_ok = best > 0 and r_best < BETTER * r0
    if state[b + AC_ACTIVE] != 0.0:
        g_cur, r_cur = fit(state, axis, int(state[b + AC_J]), state[b + AC_BETA])
        cur_ok = _plausible(axp, axis, g_cur) and r_cur < BETTER * r0
        if cur_ok and (not best_ok or r_best > 0.98 * r_cur):
            return
    state[b + AC_ACTIVE] = 1.0 if best_ok else 0.0
    if best_ok:
        state[b + AC_J] = best
        state[b + AC_BETA] = beta_best


@njit(cache=True, inline="always")
def _factors(axp: np.ndarray, state: np.ndarray, axis: int, dt: float) -> None:
    """The exponential factors of a sample of ``dt`` (forgetting, the lead filter, every
    candidate's lag), computed again only when dt changes: 12 exponentials per axis and
    sample were most of the model's cost in a batch run, where dt never changes. The other
    inputs (forget_s, the filter's and the grid's time constants) are the config's, fixed
    for a controller's life."""
    b = _base(axis)
    if state[b + AC_DT] == dt:
        return
    state[b + AC_DT] = dt
    state[b + AC_LAM] = math.exp(-dt / axp[axis, P_ACT_FORGET_S])
    state[b + AC_AF] = math.exp(-dt / axp[axis, P_ACT_TF_S])
    step = axp[axis, P_ACT_TAU_STEP]
    for j in range(1, N_TAU):
        state[b + AC_CAND + N_AC_CAND * j + AK_A] = math.exp(-dt / (j * step))


@njit(cache=True, inline="always")
def actuator_observe(
    axp: np.ndarray, state: np.ndarray, axis: int, rate: float, dt: float, adapt: bool
) -> None:
    """Add the sample that ended now (the rate's change since the last one, under the last
    command sent) to every candidate's fit; choose the model every CHOOSE_EVERY samples.
    Not while adaptation is frozen (a lost link): the vehicle may then be flying its
    failsafe, not the commands this fit pairs with its rates."""
    if axp[axis, P_ACT_ON] == 0.0:
        return
    b = _base(axis)
    if state[b + AC_HAVE] != 0.0 and adapt:
        acc = (rate - state[b + AC_RATE_PREV]) / dt
        _factors(axp, state, axis, dt)
        lam = state[b + AC_LAM]
        u = state[b + AC_U_PREV]
        state[b + AC_SUU] = lam * state[b + AC_SUU] + u * u
        state[b + AC_SU] = lam * state[b + AC_SU] + u
        state[b + AC_S1] = lam * state[b + AC_S1] + 1.0
        state[b + AC_SUY] = lam * state[b + AC_SUY] + u * acc
        state[b + AC_SY] = lam * state[b + AC_SY] + acc
        state[b + AC_SYY] = lam * state[b + AC_SYY] + acc * acc
        for j in range(1, N_TAU):
            k = b + AC_CAND + N_AC_CAND * j
            t = state[k + AK_T]  # T_j over the sample that ended (advanced when u was sent)
            state[k + AK_SUT] = lam * state[k + AK_SUT] + u * t
            state[k + AK_STT] = lam * state[k + AK_STT] + t * t
            state[k + AK_ST] = lam * state[k + AK_ST] + t
            state[k + AK_STY] = lam * state[k + AK_STY] + t * acc
        state[b + AC_COUNT] += 1.0
        if state[b + AC_COUNT] >= CHOOSE_EVERY:
            state[b + AC_COUNT] = 0.0
            choose(axp, state, axis, dt)
    state[b + AC_RATE_PREV] = rate
    state[b + AC_HAVE] = 1.0


@njit(cache=True, inline="always")
def actuator_command(
    axp: np.ndarray, state: np.ndarray, axis: int, u_law: float, dt: float
) -> float:
    """The command to send for the law's torque ``u_law``; advances every candidate's lag.

    With a model (β, τ) chosen: the u with β u + (1 − β) T_τ⁺ = target, T_τ⁺ = a T_τ +
    (1 − a) u the lag after this sample (a = e^(−dt/τ)), the target the law's torque through
    the lead filter for a lag (β < 1), the law's torque itself for a lead; clipped to the
    axis's limits. Without one: ``u_law``, with the filter held at it (switching on is
    bumpless)."""
    if axp[axis, P_ACT_ON] == 0.0:
        return u_law
    b = _base(axis)
    u = u_law
    _factors(axp, state, axis, dt)
    if state[b + AC_ACTIVE] != 0.0:
        j = int(state[b + AC_J])
        beta = state[b + AC_BETA]
        a = state[b + AC_CAND + N_AC_CAND * j + AK_A]
        target = u_law
        if beta < 1.0:
            af = state[b + AC_AF]
            target = af * state[b + AC_TF] + (1.0 - af) * u_law
        state[b + AC_TF] = target
        t = state[b + AC_CAND + N_AC_CAND * j + AK_T]
        u = (target - (1.0 - beta) * a * t) / (beta + (1.0 - beta) * (1.0 - a))
        if u < axp[axis, P_U_MIN]:
            u = axp[axis, P_U_MIN]
        elif u > axp[axis, P_U_MAX]:
            u = axp[axis, P_U_MAX]
    else:
        state[b + AC_TF] = u_law
    for j in range(1, N_TAU):
        k = b + AC_CAND + N_AC_CAND * j
        a = state[k + AK_A]
        state[k + AK_T] = a * state[k + AK_T] + (1.0 - a) * u
    state[b + AC_U_PREV] = u
    return u


@njit(cache=True, inline="always")
def actuator_resync(state: np.ndarray, axis: int) -> None:
    """After a telemetry gap: the last rate is stale, and the vehicle held the last command
    long enough for every lag to have reached it."""
    b = _base(axis)
    state[b + AC_HAVE] = 0.0
    for j in range(1, N_TAU):
        state[b + AC_CAND + N_AC_CAND * j + AK_T] = state[b + AC_U_PREV]


def actuator_models(state: np.ndarray, axp: np.ndarray) -> list[dict[str, float | bool]]:
    """Per axis: whether a model is compensated, its lag τ (s), its feedthrough β, and the
    fit's weight (the forgetting sum of samples); for diagnostics and reports."""
    out: list[dict[str, float | bool]] = []
    for axis in range(3):
        b = _base(axis)
        on = bool(axp[axis, P_ACT_ON]) and bool(state[b + AC_ACTIVE])
        j = int(state[b + AC_J])
        out.append(
            {
                "active": on,
                "tau_s": float(j * axp[axis, P_ACT_TAU_STEP]) if on else 0.0,
                "beta": float(state[b + AC_BETA]) if on else 1.0,
                "samples": float(state[b + AC_S1]),
            }
        )
    return out
