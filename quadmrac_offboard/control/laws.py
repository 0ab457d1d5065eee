"""Adaptive update laws as compiled pure kernels (PAPER.md §3, table of laws).

Each law gives Θ̂̇ from (Θ̂, Φ, eᵀPB, ‖e‖) and its parameters. The kernels are numba
``njit`` functions so that the batch simulator, the online controller and replay call the
very same code; a law is chosen per axis by its code (``LAW_CODES``) in the parameter
vector.
"""

from __future__ import annotations

from numba import njit

# Law codes (stable: they are stored in parameter vectors).
LAW_MRAC = 0
LAW_SIGMA = 1
LAW_EMOD = 2
LAW_DEADZONE = 3
LAW_SMOOTH_DEADZONE = 4
LAW_PROJECTION = 5
LAW_NONE = 6  # non-adaptive baseline: Θ̂ stays at its initial value

LAW_CODES: dict[str, int] = {
    "mrac": LAW_MRAC,
    "sigma": LAW_SIGMA,
    "emod": LAW_EMOD,
    "deadzone": LAW_DEADZONE,
    "smooth_deadzone": LAW_SMOOTH_DEADZONE,
    "projection": LAW_PROJECTION,
    "none": LAW_NONE,
}
LAW_NAMES: dict[int, str] = {v: k for k, v in LAW_CODES.items()}


@njit(cache=True, inline="always")
def smooth_mu(e_norm: float, e0: float, delta: float) -> float:
    """Smooth dead-zone weight (52): 0 below δ·e0, 1 above e0, linear in between."""
    den = (1.0 - delta) * e0
    if den <= 0.0:
        return 1.0 if e_norm > e0 else 0.0
    m = (e_norm - delta * e0) / den
    if m < 0.0:
        return 0.0
    if m > 1.0:
        return 1.0
    return m


@njit(cache=True, inline="always")
def projection(theta: float, y: float, theta_max: float, eps: float) -> float:
    """Lavretsky-Wise projection Proj(Θ, y) for the ball |Θ| ≤ θmax (Γ factored out).

    f(Θ) = ((1+ε)Θ² - θmax²)/(ε θmax²); where f > 0 and y ∇f > 0 the outward part of y is
    scaled down by f, so that f ≤ 1, i.e. |Θ| ≤ θmax, is invariant in continuous time.
    Θ is a scalar per axis in this model (one regressor per axis), so the ball is an interval.
    """
    tm2 = theta_max * theta_max
    f = ((1.0 + eps) * theta * theta - tm2) / (eps * tm2)
    grad = 2.0 * (1.0 + eps) * theta / (eps * tm2)
    if f > 0.0 and y * grad > 0.0:
        # y - ∇f ∇fᵀ y f / (∇fᵀ∇f) reduces to y (1 - f) in one dimension.
        return y * (1.0 - f)
    return y


@njit(cache=True, inline="always")
def law_rate(
    law: int,
    theta: float,
    phi: float,
    epb: float,
    e_norm: float,
    gamma: float,
    sigma: float,
    e0: float,
    delta: float,
    theta_max: float,
    eps: float,
) -> tuple[float, float]:
    """(Θ̂̇, μ) of the law; μ is the dead-zone weight actually applied (1 if none)."""
    if law == LAW_MRAC:
        return gamma * phi * epb, 1.0
    if law == LAW_SIGMA:
        return gamma * (phi * epb - sigma * theta), 1.0
    if law == LAW_EMOD:
        return gamma * (phi * epb - sigma * abs(epb) * theta), 1.0
    if law == LAW_DEADZONE:
        mu = 1.0 if e_norm > e0 else 0.0
        return gamma * phi * epb * mu, mu
    if law == LAW_SMOOTH_DEADZONE:
        mu = smooth_mu(e_norm, e0, delta)
        return gamma * phi * mu * epb, mu
    if law == LAW_PROJECTION:
        return gamma * projection(theta, phi * epb, theta_max, eps), 1.0
    return 0.0, 0.0  # LAW_NONE


@njit(cache=True, inline="always")
def leak_coefficient(law: int, epb: float, gamma: float, sigma: float) -> float:
    """k of the leakage term -k Θ̂ in Θ̂̇ (σ-mod: Γσ; e-mod: Γσ|eᵀPB|; others 0)."""
    if law == LAW_SIGMA:
        return gamma * sigma
    if law == LAW_EMOD:
        return gamma * sigma * abs(epb)
    return 0.0


@njit(cache=True, inline="always")
def clip_to_ball(theta: float, theta_max: float) -> float:
    """|Θ| ≤ θmax: the discrete-time completion of the projection operator.

    The continuous operator keeps the ball invariant; an explicit Euler step can overshoot
    it by O(dt), so the discrete law ends with this clip.
    """
    if theta > theta_max:
        return theta_max
    if theta < -theta_max:
        return -theta_max
    return theta
