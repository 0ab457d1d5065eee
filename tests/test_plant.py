"""The plant: mixing (8) inverts, hover is an equilibrium, the RNG is seeded."""

from __future__ import annotations

from typing import Any

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from quadmrac_offboard.common.config import PlantConfig
from quadmrac_offboard.experiments.simulate import plant_of
from sim_bridge import rng
from sim_bridge.dynamics import (
    N_X,
    PL_B,
    PL_KAPPA,
    X_W,
    hover_rotor_speed,
    rk4_step,
    rotor_speed_command,
)


def plant(**kw: Any) -> np.ndarray:
    from quadmrac_offboard.common.config import ExperimentConfig

    return plant_of(ExperimentConfig(plant=PlantConfig(**kw)))


@given(f=st.floats(5, 30), tx=st.floats(-1, 1), ty=st.floats(-1, 1), tz=st.floats(-0.05, 0.05))
def test_mixing_round_trip(f: float, tx: float, ty: float, tz: float) -> None:
    p = plant()
    w = np.zeros(4)
    rotor_speed_command(p, np.array([f, tx, ty, tz]), w)
    q = w**2
    b, k = p[PL_B], p[PL_KAPPA]
    got = [b * q.sum(), b * (q[3] - q[1]), b * (q[2] - q[0]), k * (q[0] - q[1] + q[2] - q[3])]
    np.testing.assert_allclose(got, [f, tx, ty, tz], rtol=1e-9, atol=1e-9)


def test_rotor_limits_clip() -> None:
    p = plant(rotor_max_rad_s=700.0)
    w = np.zeros(4)
    rotor_speed_command(p, np.array([100.0, 0, 0, 0]), w)
    assert np.all(w == 700.0)
    rotor_speed_command(p, np.array([-5.0, 0, 0, 0]), w)
    assert np.all(w == 0.0)


def test_hover_is_equilibrium() -> None:
    for tau in (0.0, 0.02):
        p = plant(motor_tau_s=tau)
        x = np.zeros(N_X)
        x[6] = 1.0
        x[X_W:] = hover_rotor_speed(p)
        u = np.array([1.79 * 9.81, 0, 0, 0])
        work = np.zeros((6, N_X))
        for _ in range(1000):
            rk4_step(p, x, u, np.zeros(6), 0.001, work)
        np.testing.assert_allclose(x[:8], [0, 0, 0, 0, 0, 0, 1.0, 0], atol=1e-9)


def test_motor_lag_is_first_order() -> None:
    p = plant(motor_tau_s=0.05)
    x = np.zeros(N_X)
    x[X_W:] = 500.0
    u = np.array([1.79 * 9.81, 0, 0, 0])  # command: hover speed
    w_hover = hover_rotor_speed(p)
    work = np.zeros((6, N_X))
    for _ in range(50):  # one time constant
        rk4_step(p, x, u, np.zeros(6), 0.001, work)
    frac = (x[X_W] - 500.0) / (w_hover - 500.0)
    assert abs(frac - (1 - np.exp(-1))) < 1e-3


def test_ground_keeps_z_non_negative() -> None:
    p = plant()
    x = np.zeros(N_X)
    work = np.zeros((6, N_X))
    for _ in range(100):
        rk4_step(p, x, np.zeros(4), np.zeros(6), 0.001, work)
    assert x[6] == 0.0 and x[7] == 0.0


def test_rng_seeded_and_streams_differ() -> None:
    a = rng.new_state(7)
    b = rng.new_state(7)
    c = rng.new_state(7, stream=1)
    xa = [rng.normal(a) for _ in range(1000)]
    xb = [rng.normal(b) for _ in range(1000)]
    xc = [rng.normal(c) for _ in range(1000)]
    assert xa == xb
    assert xa != xc
    assert abs(np.mean(xa)) < 0.1 and abs(np.std(xa) - 1) < 0.1


def test_normal_distribution_of_the_ziggurat() -> None:
    """The compiled normal (ziggurat) has the standard normal's moments, tails and CDF."""
    from scipy import stats

    s = rng.new_state(11)
    x = np.array([rng.normal(s) for _ in range(200_000)])
    n = x.size
    assert abs(x.mean()) < 4 / np.sqrt(n)
    assert abs(x.std() - 1.0) < 4 * np.sqrt(0.5 / n)
    assert abs(stats.skew(x)) < 4 * np.sqrt(6 / n)
    assert abs(stats.kurtosis(x)) < 4 * np.sqrt(24 / n)
    assert stats.kstest(x, "norm").pvalue > 1e-3
    # The base layer's tail (|x| > R = 3.44) is drawn by a separate branch: its share and
    # its shape beyond 4 must match the normal's too.
    for k in (1.0, 2.0, 3.0, 3.44, 4.0):
        p = 2 * stats.norm.sf(k)
        assert abs((np.abs(x) > k).mean() - p) < 4 * np.sqrt(p * (1 - p) / n) + 1 / n, k


HeldForceCase = tuple[list[float], float, list[float], list[float]]


def _held_force_cases() -> st.SearchStrategy[HeldForceCase]:
    return st.tuples(
        st.lists(st.floats(-0.8, 0.8), min_size=8, max_size=8),
        st.floats(8.0, 30.0),
        st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3),
        st.lists(st.floats(-0.05, 0.05), min_size=6, max_size=6),
    )


@given(case=_held_force_cases(), model=st.sampled_from(["full", "decentralized"]))
def test_fast_rk4_equals_the_general_rk4(case: HeldForceCase, model: str) -> None:
    """Without motor lag rk4_step takes the held-force path; it must integrate the same
    equations as the general path through ``derivatives`` (to rounding)."""
    from sim_bridge.dynamics import PL_ETA2, rk4_general

    x8, f, torques, zeta = case
    p = plant(model=model, ground=False)
    p[PL_ETA2] = 0.8  # a weak rotor, which the mixing does not know
    u = np.array([f, torques[0], torques[1], 0.1 * torques[2]])
    x = np.zeros(N_X)
    x[:8] = x8
    a = x.copy()
    b = x.copy()
    work = np.zeros((6, N_X))
    z = np.array(zeta)
    for _ in range(20):
        rk4_step(p, a, u, z, 0.001, work)
        rk4_general(p, b, u, z, 0.001, work)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


@given(a=st.floats(-4.0, 4.0), d=st.floats(-0.2, 0.2))
def test_cos_shifted_is_the_cosine(a: float, d: float) -> None:
    import math

    from sim_bridge.dynamics import _cos_shifted

    got = _cos_shifted(math.cos(a), math.sin(a), a, d)
    assert abs(got - math.cos(a + d)) < 4e-16


def test_seeds_are_not_shifted_copies_of_one_stream() -> None:
    """Neighbouring seeds (and streams) must not be the same sequence a few draws apart."""

    def draws(seed: int, stream: int = 0, n: int = 400) -> list[int]:
        s = rng.new_state(seed, stream)
        return [int(rng.next_u64(s)) for _ in range(n)]

    base = draws(1)
    for other in (draws(2), draws(3), draws(4), draws(1, stream=1)):
        assert not set(base) & set(other)
