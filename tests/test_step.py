"""The one step function: functional and in-place forms agree; bad input changes nothing."""

from __future__ import annotations

import math

import numpy as np

from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.control.build import ControllerVectors, build_controller
from quadmrac_offboard.control.controller import MracController
from quadmrac_offboard.control.layout import D_MEAS_BAD, N_DIAG, N_STATE, N_U, S_THETA
from quadmrac_offboard.control.step import control_step, control_step_into, reset_state


def vectors(cfg: ExperimentConfig) -> ControllerVectors:
    return build_controller(cfg.plant, cfg.reference, cfg.mrac, cfg.altitude)


def test_functional_and_in_place_agree(paper_cfg: ExperimentConfig) -> None:
    v = vectors(paper_cfg)
    rng = np.random.default_rng(3)
    state = np.zeros(N_STATE)
    meas0 = np.zeros(8)
    reset_state(state, meas0, v.theta0)
    s_in = state.copy()
    u_in = np.zeros(N_U)
    d_in = np.zeros(N_DIAG)
    for _ in range(200):
        meas = rng.normal(0, 0.1, 8)
        cmd = np.array([0.1, -0.1, 0.0, 1.0, 0.0])
        u, state_new, diag = control_step(v.axp, v.alt, state, meas, cmd, 0.004)
        control_step_into(v.axp, v.alt, s_in, meas, cmd, 0.004, u_in, d_in)
        np.testing.assert_array_equal(u, u_in)
        np.testing.assert_array_equal(state_new, s_in)
        np.testing.assert_array_equal(diag, d_in)
        assert not np.array_equal(state_new, state)  # the functional form copies
        state = state_new


def test_nan_measurement_and_bad_dt_change_nothing(paper_cfg: ExperimentConfig) -> None:
    c = MracController(vectors(paper_cfg))
    cmd = np.array([0.1, 0.0, 0.0, 1.0])
    good = np.array([0.01, 0.1, 0.02, -0.1, 0.0, 0.05, 0.5, 0.0])
    u_good = c.step(good, cmd, 0.004).copy()
    before = c.state.copy()
    for meas, dt in (
        (np.where(np.arange(8) == 3, math.nan, good), 0.004),
        (np.where(np.arange(8) == 6, math.inf, good), 0.004),
        (good, 0.0),
        (good, -1.0),
        (good, math.nan),
    ):
        u = c.step(meas, cmd, dt)
        assert c.diag[D_MEAS_BAD] == 1.0
        np.testing.assert_array_equal(u, u_good)
        np.testing.assert_array_equal(c.state, before)
    c.step(good, cmd, 0.004)
    assert c.diag[D_MEAS_BAD] == 0.0


def test_freeze_holds_adaptation_and_reference(paper_cfg: ExperimentConfig) -> None:
    c = MracController(vectors(paper_cfg))
    meas = np.array([0.1, 0.5, -0.1, 0.4, 0.0, 0.3, 0.5, 0.0])
    c.step(meas, np.array([0.2, 0.2, 0.0, 1.0]), 0.004)
    held = c.state.copy()
    c.step(meas, np.array([0.2, 0.2, 0.0, 1.0]), 0.004, freeze=True)
    np.testing.assert_array_equal(c.state[: S_THETA + 3], held[: S_THETA + 3])
    c.step(meas, np.array([0.2, 0.2, 0.0, 1.0]), 0.004)
    assert not np.array_equal(c.state[: S_THETA + 3], held[: S_THETA + 3])


def test_yaw_wrap_is_not_an_error_step(paper_cfg: ExperimentConfig) -> None:
    c = MracController(vectors(paper_cfg))
    meas = np.array([0, 0, 0, 0, math.pi - 0.001, 0, 1, 0.0])
    c.step(meas, np.array([0, 0, math.pi - 0.001, 1.0]), 0.004)
    meas2 = meas.copy()
    meas2[4] = -math.pi + 0.001  # crossed ±π: 0.002 rad of motion, not -2π
    c.step(meas2, np.array([0, 0, math.pi - 0.001, 1.0]), 0.004)
    assert c.e_norm()[2] < 0.01


def test_set_law_checks(paper_cfg: ExperimentConfig) -> None:
    import pytest

    c = MracController(vectors(paper_cfg))
    c.set_law("sigma", sigma=0.01)
    with pytest.raises(ValueError, match="unknown update law"):
        c.set_law("fast")
    with pytest.raises(ValueError, match="sigma"):
        c.set_law("emod", sigma=-1.0)


def _emod_under_large_error(paper_cfg: ExperimentConfig, leakage: str, h: float) -> np.ndarray:
    """Θ̂ of roll over 2 s with the roll rate held 2 rad/s off the reference model (a failed
    rotor's transient does this) and the regressor θ̇ψ̇ = 1: eᵀPB ≈ 0.63 · 2, so e-mod's
    leakage k = Γσ|eᵀPB| ≈ 1200 /s and kh ≈ 4.8 at 250 Hz (explicit Euler needs kh < 2)."""
    cfg = paper_cfg.replace(mrac__law="emod", mrac__leakage=leakage)
    ctrl = MracController(vectors(cfg))
    meas = np.array([0.6, 2.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0])
    ctrl.reset(np.zeros(8))
    out = []
    for _ in range(round(2.0 / h)):
        ctrl.step(meas, np.zeros(4), h)
        out.append(ctrl.theta_hat[0])
    return np.array(out)


def test_implicit_leakage_is_stable_where_explicit_euler_is_not(
    paper_cfg: ExperimentConfig,
) -> None:
    explicit = _emod_under_large_error(paper_cfg, "explicit", 0.004)
    implicit = _emod_under_large_error(paper_cfg, "implicit", 0.004)
    # Explicit Euler at 250 Hz: kh > 2, Θ̂ flips sign each step with growing size.
    assert not np.all(np.isfinite(explicit)) or np.abs(explicit).max() > 1e6
    # Implicit: bounded, settled at the law's equilibrium Θ̂ = Φ eᵀPB / (σ|eᵀPB|) = ±Φ/σ.
    assert np.all(np.isfinite(implicit)) and np.abs(implicit).max() <= 1.0 / 0.1 + 1e-6
    assert abs(abs(implicit[-1]) - 10.0) < 0.05
    # At the paper's 5 kHz (kh ≈ 0.24) both converge to the same equilibrium; they differ
    # in the first few steps of the transient only.
    a = _emod_under_large_error(paper_cfg, "explicit", 0.0002)
    b = _emod_under_large_error(paper_cfg, "implicit", 0.0002)
    assert np.all(np.isfinite(a)) and np.max(np.abs(a - b)[500:]) < 1e-6


def _rk4_stages(am: np.ndarray, bm: np.ndarray, x: np.ndarray, r: float, h: float) -> np.ndarray:
    def f(y: np.ndarray) -> np.ndarray:
        return am @ y + bm * r

    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_reference_model_transition_is_rk4_and_follows_dt(paper_cfg: ExperimentConfig) -> None:
    """The reference model steps by a cached transition (T, s); it must be RK4's step, and
    a new dt (online samples jitter) must replace the cache, not reuse it."""
    from quadmrac_offboard.control.layout import D_XM0, D_XM1, N_DA, S_RM_DT, S_XM

    v = vectors(paper_cfg)
    am, bm = v.designs[0].am, v.designs[0].bm
    c = MracController(v)
    c.step(np.zeros(8), np.zeros(4), 0.004)
    cmd = np.array([0.2, -0.1, 0.05, 0.0])
    for dt in (0.004, 0.004, 0.0035, 0.0121, 0.0002):
        xm = [c.state[S_XM + 2 * i : S_XM + 2 * i + 2].copy() for i in range(3)]
        c.step(np.zeros(8), cmd, dt)
        diag = c.diag
        assert c.state[S_RM_DT] == dt
        for i in range(3):
            assert diag[i * N_DA + D_XM0] == xm[i][0] and diag[i * N_DA + D_XM1] == xm[i][1]
            want = _rk4_stages(am, bm, xm[i], cmd[i], dt)
            got = c.state[S_XM + 2 * i : S_XM + 2 * i + 2]
            np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)
