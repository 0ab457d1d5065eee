"""Property tests of the update laws (hypothesis)."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from quadmrac_offboard.control import laws


def rate(
    law: str,
    theta: float,
    phi: float,
    epb: float,
    e_norm: float,
    gamma: float,
    sigma: float = 0.0,
    e0: float = 0.01,
    delta: float = 0.9,
    theta_max: float = 1.0,
    eps: float = 0.1,
) -> float:
    """Θ̂̇ of the compiled law ``law`` (the step function's own code)."""
    r, _ = laws.law_rate(
        laws.LAW_CODES[law], theta, phi, epb, e_norm, gamma, sigma, e0, delta, theta_max, eps
    )
    return float(r)


finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False)
positive = st.floats(min_value=1e-3, max_value=1e4)


@given(theta=finite, phi=finite, sigma=st.floats(0, 10), gamma=positive)
def test_emod_damping_vanishes_at_zero_error(
    theta: float, phi: float, sigma: float, gamma: float
) -> None:
    # e = 0 gives eᵀPB = 0 and ‖e‖ = 0: the e-mod leakage σ|eᵀPB|Θ̂ is gone with the error.
    assert rate("emod", theta, phi, 0.0, 0.0, gamma, sigma) == 0.0


@given(theta=finite, phi=finite, epb=finite, sigma=st.floats(0, 10), gamma=positive)
def test_emod_is_mrac_plus_error_scaled_leakage(
    theta: float, phi: float, epb: float, sigma: float, gamma: float
) -> None:
    plain = rate("mrac", theta, phi, epb, abs(epb), gamma)
    emod = rate("emod", theta, phi, epb, abs(epb), gamma, sigma)
    assert math.isclose(plain - emod, gamma * sigma * abs(epb) * theta, rel_tol=1e-9, abs_tol=1e-6)


@given(theta=finite, sigma=st.floats(0.001, 10), gamma=positive)
def test_sigma_mod_leaks_even_at_zero_error(theta: float, sigma: float, gamma: float) -> None:
    r = rate("sigma", theta, 1.0, 0.0, 0.0, gamma, sigma)
    assert math.isclose(r, -gamma * sigma * theta, rel_tol=1e-12, abs_tol=1e-12)


@given(e0=st.floats(1e-4, 10), delta=st.floats(0.0, 0.99), a=st.floats(0, 20), b=st.floats(0, 20))
def test_smooth_deadzone_mu_is_lipschitz_continuous(
    e0: float, delta: float, a: float, b: float
) -> None:
    lip = 1.0 / ((1.0 - delta) * e0)
    mu_a = laws.smooth_mu(a, e0, delta)
    mu_b = laws.smooth_mu(b, e0, delta)
    assert abs(mu_a - mu_b) <= lip * abs(a - b) * (1 + 1e-9) + 1e-12


@given(e0=st.floats(1e-4, 10), delta=st.floats(0.0, 0.99), frac=st.floats(0, 1))
def test_smooth_deadzone_mu_limits(e0: float, delta: float, frac: float) -> None:
    assert laws.smooth_mu(delta * e0 * frac, e0, delta) == 0.0  # below δ e0
    assert laws.smooth_mu(e0 * (1 + frac) + 1e-12, e0, delta) == 1.0  # above e0
    assert 0.0 <= laws.smooth_mu(e0 * (delta + frac * (1 - delta)), e0, delta) <= 1.0


@given(theta=finite, phi=finite, epb=finite, e_norm=st.floats(0, 0.0099))
def test_deadzone_stops_inside(theta: float, phi: float, epb: float, e_norm: float) -> None:
    assert rate("deadzone", theta, phi, epb, e_norm, 100.0, e0=0.01) == 0.0
    assert rate("smooth_deadzone", theta, phi, epb, min(e_norm, 0.009), 100.0) == 0.0


@settings(max_examples=200)
@given(
    theta_max=st.floats(0.01, 10),
    start=st.floats(-1, 1),
    ys=st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=1, max_size=200),
    dt=st.floats(1e-5, 1e-2),
    gamma=positive,
)
def test_projection_keeps_theta_in_ball(
    theta_max: float, start: float, ys: list[float], dt: float, gamma: float
) -> None:
    theta = start * theta_max
    for y in ys:
        # Φ eᵀPB = y; the discrete law: Euler step of Γ Proj(Θ̂, y), then the ball clip
        step = rate("projection", theta, 1.0, y, abs(y), gamma, theta_max=theta_max)
        theta = laws.clip_to_ball(theta + dt * step, theta_max)
        assert abs(theta) <= theta_max


@given(theta=st.floats(-0.5, 0.5), y=finite)
def test_projection_is_identity_well_inside(theta: float, y: float) -> None:
    # f(Θ) <= 0 (|Θ| <= θmax/sqrt(1+ε)): the operator must not touch y
    assert laws.projection(theta * 0.9, y, 1.0, 0.1) == y
