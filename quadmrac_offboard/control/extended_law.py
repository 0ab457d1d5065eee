"""The extended law: full direct MRAC of one axis, with a bias term (docs/extended_mrac.md).

The paper adapts one parameter per axis, Θ in front of the coupling regressor Φ, with Kx
and Kr fixed by the matching conditions of the nominal Λ. Here, for a plant

    ẋ = A x + B Λ (u + Θ Φ + d),   Λ unknown with known sign, d an unknown constant,

the controller is u = (Kx + ΔK̂x)ᵀ x + (Kr + ΔK̂r) r - Θ̂ Φ - d̂ (Kx, Kr the nominal design),
i.e. u = u_nom + ŵᵀω with ŵ = (ΔK̂x0, ΔK̂x1, ΔK̂r, Θ̂, d̂) and ω = (x0, x1, r, -Φ, -1), and

    ŵ̇ = Proj(ŵ, -Γ ω eᵀPB sgn Λ - leakage),

componentwise (Γ diagonal), with the axis's configured modification: e-mod (leakage
Γσ|eᵀPB| ŵ), σ-mod (Γσ ŵ), the dead-zones (the gradient weighted by μ), plain, or none.
The leakage pulls toward the nominal design (ŵ = 0), not toward zero gains. Projection is
always on: each estimate stays in a box from physical limits (control/build.py), which is
what keeps a gain from changing sign however the noise drives it. With ŵ's ideal inside
the boxes, V = eᵀPe + |Λ| Σ w̃ⱼ²/Γⱼ has V̇ = -eᵀQe - (leakage and projection terms ≤ 0
outside a compact set): the paper's Theorem 1 with ‖Θ‖ replaced by ‖w* - w0‖.

One compiled function, called from the one step (control/step.py: axis_step), so batch,
flight and replay run the same code.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from quadmrac_offboard.control.axis_out import advance_reference, write_diag
from quadmrac_offboard.control.laws import (
    LAW_DEADZONE,
    LAW_EMOD,
    LAW_NONE,
    LAW_SIGMA,
    LAW_SMOOTH_DEADZONE,
    projection,
    smooth_mu,
)
from quadmrac_offboard.control.layout import (
    EX_BIAS,
    EX_DKR,
    EX_DKX0,
    EX_DKX1,
    N_EXT,
    N_EXT_STATE,
    P_ADAPT_DT_MAX,
    P_DELTA,
    P_E0,
    P_EPS,
    P_G_BIAS,
    P_G_KR,
    P_G_KX0,
    P_G_KX1,
    P_GAMMA,
    P_KR,
    P_KX0,
    P_KX1,
    P_LAW,
    P_LEAK_IMPLICIT,
    P_PB0,
    P_PB1,
    P_SGN_LAM,
    P_SIGMA,
    P_U_MAX,
    P_U_MIN,
    P_X_HI,
    P_X_LO,
    S_EXT,
    S_THETA,
    S_XM,
)

# Index of each estimate of ŵ in the state vector, relative to the axis's S_EXT block;
# Θ̂ (index 3 of ŵ) lives at S_THETA, where the paper's law keeps it.
_W_SLOT = (EX_DKX0, EX_DKX1, EX_DKR, -1, EX_BIAS)


@njit(cache=True, inline="always")
def box_projection(w: float, y: float, lo: float, hi: float, eps: float) -> float:
    """Lavretsky-Wise projection of the rate y for the interval [lo, hi]: the ball of
    laws.projection centred on the interval. Inside the inner interval (half-width
    R/sqrt(1+ε)) y passes unchanged; toward an edge its outward part fades to 0 there."""
    c = 0.5 * (lo + hi)
    r = 0.5 * (hi - lo)
    if r <= 0.0:
        return 0.0
    return projection(w - c, y, r, eps)


@njit(cache=True, inline="always")
def _slot(state_base: int, it: int, j: int) -> int:
    """State index of estimate j of one axis (Θ̂ at S_THETA, the others in S_EXT)."""
    if j == 3:
        return it
    return state_base + _W_SLOT[j]


@njit(cache=True, inline="always")
def extended_axis_step(
    axp: np.ndarray,
    state: np.ndarray,
    axis: int,
    x0: float,
    x1: float,
    r: float,
    phi: float,
    dt: float,
    adapt: bool,
    diag: np.ndarray,
) -> float:
    """One axis of the extended law: returns u and updates ŵ and xm of ``axis``.

    The same contract as step.axis_step (the paper's structure), whose reference-model,
    error and diagnostics conventions it keeps: e = x - xm with xm before this step,
    explicit Euler on the estimates (implicit on the leakage if configured), the
    adaptation interval capped at P_ADAPT_DT_MAX."""
    ix = S_XM + 2 * axis
    it = S_THETA + axis
    ie = S_EXT + N_EXT_STATE * axis
    xm0 = state[ix]
    xm1 = state[ix + 1]
    e0 = x0 - xm0
    e1 = x1 - xm1
    epb = e0 * axp[axis, P_PB0] + e1 * axp[axis, P_PB1]
    e_norm = math.sqrt(e0 * e0 + e1 * e1)
    theta = state[it]
    u_nom = axp[axis, P_KX0] * x0 + axp[axis, P_KX1] * x1 + axp[axis, P_KR] * r
    u_ad = (
        state[ie + EX_DKX0] * x0
        + state[ie + EX_DKX1] * x1
        + state[ie + EX_DKR] * r
        - theta * phi
        - state[ie + EX_BIAS]
    )
    u = u_nom + u_ad
    if u < axp[axis, P_U_MIN]:
        u = axp[axis, P_U_MIN]
    elif u > axp[axis, P_U_MAX]:
        u = axp[axis, P_U_MAX]
    mu = 0.0
    theta_rate = 0.0
    if adapt:
        law = int(axp[axis, P_LAW])
        mu = 1.0
        if law == LAW_DEADZONE:
            mu = 1.0 if e_norm > axp[axis, P_E0] else 0.0
        elif law == LAW_SMOOTH_DEADZONE:
            mu = smooth_mu(e_norm, axp[axis, P_E0], axp[axis, P_DELTA])
        elif law == LAW_NONE:
            mu = 0.0
        h = dt
        if axp[axis, P_ADAPT_DT_MAX] > 0.0 and h > axp[axis, P_ADAPT_DT_MAX]:
            h = axp[axis, P_ADAPT_DT_MAX]
        sigma = axp[axis, P_SIGMA]
        implicit = axp[axis, P_LEAK_IMPLICIT] != 0.0
        eps = axp[axis, P_EPS]
        # -sgnΛ eᵀPB μ: the common factor of every gradient -Γ ω eᵀPB sgnΛ
        c = -axp[axis, P_SGN_LAM] * epb * mu
        for j in range(N_EXT):
            if law == LAW_NONE:
                break
            if j == 0:
                g, om = axp[axis, P_G_KX0], x0
            elif j == 1:
                g, om = axp[axis, P_G_KX1], x1
            elif j == 2:
                g, om = axp[axis, P_G_KR], r
            elif j == 3:
                g, om = axp[axis, P_GAMMA], -phi
            else:
                g, om = axp[axis, P_G_BIAS], -1.0
            k = 0.0  # leakage coefficient: ŵⱼ̇ = grad - k ŵⱼ
            if law == LAW_SIGMA:
                k = g * sigma
            elif law == LAW_EMOD:
                k = g * sigma * abs(epb)
            q = _slot(ie, it, j)
            w = state[q]
            grad = g * om * c
            y = grad - k * w
            lo = axp[axis, P_X_LO + j]
            hi = axp[axis, P_X_HI + j]
            yp = box_projection(w, y, lo, hi, eps)
            if implicit and k > 0.0 and yp == y:
                # the leakage at the new value: stable for any kh (as step.axis_step)
                w_new = (w + h * grad) / (1.0 + h * k)
            else:
                w_new = w + h * yp
            # the discrete completion of the projection (an Euler step can overshoot)
            if w_new < lo:
                w_new = lo
            elif w_new > hi:
                w_new = hi
            if j == 3:
                theta_rate = (w_new - w) / h if h > 0.0 else 0.0
                theta = w_new
            state[q] = w_new
        advance_reference(state, axis, ix, xm0, xm1, r)
    write_diag(diag, axis, phi, theta_rate, e0, e1, e_norm, epb, mu, u_nom, u_ad, theta, xm0, xm1)
    return u


def lyapunov(
    e: np.ndarray, p: np.ndarray, w_err: np.ndarray, gamma: np.ndarray, lam: float
) -> float:
    """V = eᵀPe + |Λ| Σ w̃ⱼ²/Γⱼ of the derivation (estimates with Γⱼ = 0 do not adapt
    and are left out), for tests and documentation."""
    v = float(e @ p @ e)
    for wj, gj in zip(w_err, gamma, strict=True):
        if gj > 0:
            v += abs(lam) * float(wj) ** 2 / float(gj)
    return v


def estimates(state: np.ndarray) -> np.ndarray:
    """(3, N_EXT): per axis ΔK̂x0, ΔK̂x1, ΔK̂r, Θ̂, d̂ (layout.EXT_ESTIMATES) from a state."""
    out = np.zeros((3, N_EXT))
    for i in range(3):
        ie = S_EXT + N_EXT_STATE * i
        out[i] = (
            state[ie + EX_DKX0],
            state[ie + EX_DKX1],
            state[ie + EX_DKR],
            state[S_THETA + i],
            state[ie + EX_BIAS],
        )
    return out
