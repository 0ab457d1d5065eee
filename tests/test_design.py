"""Golden values of PAPER.md §3-§4: P, Kx, Kr, c1, c2 in both readings."""

from __future__ import annotations

import numpy as np
import pytest

from quadmrac_offboard.common.config import MracConfig, PlantConfig, ReferenceConfig
from quadmrac_offboard.common.errors import DesignError
from quadmrac_offboard.control.build import nominal_lambda, nominal_theta
from quadmrac_offboard.control.design import (
    AxisDesign,
    design_axis,
    matching_gains,
    ultimate_bounds,
)

PLANT = PlantConfig()
REF = ReferenceConfig()
Q = MracConfig().q_diag


def designs() -> list[AxisDesign]:
    lam = nominal_lambda(PLANT)
    return [design_axis(float(lam[i]), REF.xi, REF.omega_n_sq, (Q[0], Q[1])) for i in range(3)]


def test_p_matches_paper() -> None:
    p = designs()[0].p
    np.testing.assert_allclose(p, [[20.5931, 0.0153], [0.0153, 0.6269]], atol=6e-5)
    # and it solves the Lyapunov equation (35)
    d = designs()[0]
    np.testing.assert_allclose(d.p @ d.am + d.am.T @ d.p, -d.q, atol=1e-9)


def test_roll_gains_match_paper() -> None:
    d = designs()[0]
    np.testing.assert_allclose(d.kx, [-4.89795, -1.2], atol=1e-4)
    assert d.kr == pytest.approx(4.89795, abs=1e-4)


def test_matching_conditions_hold_on_every_axis() -> None:
    for d in designs():
        np.testing.assert_allclose(d.a + np.outer(d.b * d.lam, d.kx), d.am, atol=1e-12)
        np.testing.assert_allclose(d.b * d.lam * d.kr, d.bm, atol=1e-12)


def test_yaw_gains() -> None:
    d = designs()[2]  # Λ = 1/Jz = 25
    np.testing.assert_allclose(d.kx, [-32.653 / 25, -8.0 / 25], rtol=1e-4)


def test_ideal_theta() -> None:
    np.testing.assert_allclose(nominal_theta(PLANT), [-0.05, 0.05, 0.0], atol=1e-12)


# PAPER.md §4: the bound values printed for ζmax = 0.25.
PRINTED = {
    0.01: ((10.2967, 10.2967, 10.2965), (14.0219, 14.0219, 7.2366)),
    0.001: ((10.2966, 10.2966, 10.2965), (44.3231, 44.3231, 22.8841)),
    0.0001: ((10.2966, 10.2966, 10.2965), (140.1441, 140.1441, 72.3658)),
}


@pytest.mark.parametrize("sigma", sorted(PRINTED))
def test_bounds_reproduce_printed_tables(sigma: float) -> None:
    theta = nominal_theta(PLANT)
    c1s, c2s = PRINTED[sigma]
    for i, d in enumerate(designs()):
        b = ultimate_bounds(d, theta[i], sigma, 0.25)
        assert b.c1 == pytest.approx(c1s[i], abs=2e-4)
        # the squared-‖PB‖ reading matches the printed c2 to about 0.1 %
        assert b.c2 == pytest.approx(c2s[i], rel=2e-3)
        # the literal reading does not
        assert abs(b.c2_as_printed - c2s[i]) / c2s[i] > 0.1


def test_c2_literal_reading_value() -> None:
    d = designs()[0]
    b = ultimate_bounds(d, -0.05, 0.01, 0.25)
    assert b.c2_as_printed == pytest.approx(11.12, abs=0.01)


def test_unreachable_reference_model_is_rejected() -> None:
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([1.0, 0.0])  # actuation on the wrong row: Am - A is not in range(B)
    with pytest.raises(DesignError, match="matching conditions"):
        matching_gains(a, b, 1.0, np.array([[0, 1.0], [-4.0, -2.0]]), np.array([0, 4.0]))


def test_bad_design_inputs() -> None:
    with pytest.raises(DesignError, match="xi"):
        design_axis(6.67, 0.0, 32.653, (1.0, 10.0))
    with pytest.raises(DesignError, match="Λ"):
        design_axis(0.0, 0.7, 32.653, (1.0, 10.0))
