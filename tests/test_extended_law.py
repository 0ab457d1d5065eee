"""The extended law (control/extended_law.py, docs/extended_mrac.md) against its derivation,
and its place in the step, the config, the batch kernel and the ground-station link.

The property tests drive the one compiled step (through MracController, as a flight does)
on the matched plant of the derivation, ẋ = Ax + BΛ(u + ΘΦ + d) with Λ, Θ, d unknown to
the controller, noise-free, and check that V = eᵀPe + |Λ| Σ w̃ⱼ²/Γⱼ does not grow.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common.config import ExperimentConfig, load_config
from quadmrac_offboard.common.errors import ConfigError
from quadmrac_offboard.common.params import REAL32
from quadmrac_offboard.control.build import axis_bounds, controller_for, extended_bounds
from quadmrac_offboard.control.controller import MracController
from quadmrac_offboard.control.extended_law import box_projection, lyapunov
from quadmrac_offboard.control.layout import (
    EX_BIAS,
    EX_DKR,
    EX_DKX0,
    EX_DKX1,
    M_PHI,
    M_PHI_D,
    M_PSI_D,
    M_THETA_D,
    N_EXT,
    N_EXT_STATE,
    N_MEAS,
    P_ANGLE_K,
    P_STRUCT,
    P_X_HI,
    P_X_LO,
    S_ANGLE_EST,
    S_EXT,
    S_THETA,
    S_XM,
)
from quadmrac_offboard.experiments.simulate import simulate
from quadmrac_offboard.offboard.gcs import GcsLink

EXT3 = ["extended"] * 3


def ext_cfg(paper_cfg: ExperimentConfig, **kw: object) -> ExperimentConfig:
    return paper_cfg.replace(mrac__structure=EXT3, **kw)


def test_paper_structure_is_the_default_and_leaves_the_extension_unused(
    paper_cfg: ExperimentConfig,
) -> None:
    assert ExperimentConfig().mrac.structure == ("paper", "paper", "paper")
    assert paper_cfg.mrac.structure == ("paper", "paper", "paper")
    v = controller_for(paper_cfg, "actuator")
    assert not v.axp[:, P_STRUCT:P_ANGLE_K].any()  # the extended block of every axis stays 0
    c = MracController(v)
    rng = np.random.default_rng(5)
    for _ in range(500):
        c.step(rng.normal(0, 0.1, N_MEAS), np.array([0.1, -0.1, 0.05, 1.0]), 0.004)
    assert not c.state[S_EXT:S_ANGLE_EST].any()


def test_an_axis_on_the_paper_law_does_not_see_its_neighbours_structure(
    paper_cfg: ExperimentConfig,
) -> None:
    """Axes are decentralized: roll extended changes nothing of pitch and yaw."""
    a = MracController(controller_for(paper_cfg, "actuator"))
    mixed = paper_cfg.replace(mrac__structure=["extended", "paper", "paper"])
    b = MracController(controller_for(mixed, "actuator"))
    rng = np.random.default_rng(6)
    for _ in range(2000):
        m = rng.normal(0, 0.1, N_MEAS)
        ua = a.step(m, np.array([0.1, -0.1, 0.05, 1.0]), 0.004).copy()
        ub = b.step(m, np.array([0.1, -0.1, 0.05, 1.0]), 0.004).copy()
        np.testing.assert_array_equal(ua[2:], ub[2:])  # τy, τz
    assert not np.array_equal(a.theta_hat[0], b.theta_hat[0])
    assert b.theta_hat[1] == a.theta_hat[1] and b.theta_hat[2] == a.theta_hat[2]


def test_config_checks_name_the_field(paper_cfg: ExperimentConfig) -> None:
    with pytest.raises(ConfigError, match=r"mrac\.extended\.lambda_range"):
        paper_cfg.replace(mrac__extended__lambda_range=[1.2, 3.0])
    with pytest.raises(ConfigError, match=r"mrac.structure\[1\]"):
        paper_cfg.replace(mrac__structure=["paper", "full", "paper"])
    with pytest.raises(ConfigError, match="gamma_bias"):
        paper_cfg.replace(mrac__extended__gamma_bias=[1.0, -1.0, 1.0])


@pytest.mark.parametrize("f", [0.33, 0.5, 1.0, 1.84, 3.0])
def test_boxes_hold_the_ideal_of_every_admissible_airframe(
    paper_cfg: ExperimentConfig, f: float
) -> None:
    """Inside the inner box (where projection leaves the law alone) for Λ = fΛnom with f in
    lambda_range, any Θ with |Jy - Jz| <= Jx, and |d| <= bias_max."""
    cfg = ext_cfg(paper_cfg)
    v = controller_for(cfg, "actuator")
    eps = cfg.mrac.projection_eps
    for i, d in enumerate(v.designs):
        lo, hi = extended_bounds(
            d, cfg.mrac.extended.lambda_range, cfg.mrac.extended.bias_max[i], eps
        )
        assert np.allclose(v.axp[i, P_X_LO : P_X_LO + N_EXT], lo)
        assert np.allclose(v.axp[i, P_X_HI : P_X_HI + N_EXT], hi)
        ideal = np.array(
            [
                d.kx[0] * (1 / f - 1),
                d.kx[1] * (1 / f - 1),
                d.kr * (1 / f - 1),
                1.0 / (f * d.lam),  # the largest coupling of a rigid body: |c| = 1
                cfg.mrac.extended.bias_max[i],
            ]
        )
        c, r = (np.array(hi) + np.array(lo)) / 2, (np.array(hi) - np.array(lo)) / 2
        assert np.all(np.abs(ideal - c) <= r / math.sqrt(1 + eps) + 1e-12)
        # and the gains never change sign: K̂x stays negative, K̂r positive
        assert d.kx[0] + hi[0] < 0 and d.kx[1] + hi[1] < 0 and d.kr + lo[2] > 0


@given(
    w=st.floats(-2.0, 2.0),
    y=st.floats(-10.0, 10.0),
    lo=st.floats(-5.0, 0.0),
    width=st.floats(0.1, 5.0),
)
def test_box_projection_never_pushes_outward_at_the_edge(
    w: float, y: float, lo: float, width: float
) -> None:
    hi = lo + width
    w = min(max(w, lo), hi)
    yp = box_projection(w, y, lo, hi, 0.1)
    assert abs(yp) <= abs(y) + 1e-12 and yp * y >= -1e-12 * y * y  # scaled, not reversed
    if w >= hi - 1e-12:
        assert yp <= 1e-9 * abs(y)
    if w <= lo + 1e-12:
        assert yp >= -1e-9 * abs(y)
    c, r = (lo + hi) / 2, width / 2
    if abs(w - c) <= r / math.sqrt(1.1):
        assert yp == y  # inside the inner box the law is untouched


def _matched_flight(
    cfg: ExperimentConfig,
    f: float,
    theta: float,
    bias: float,
    w0: np.ndarray,
    e_init: tuple[float, float],
    seconds: float = 1.0,
    h: float = 2e-4,
) -> tuple[np.ndarray, np.ndarray]:
    """V(t) and ‖w̃(t)‖ of the roll axis on the matched plant (decentralized, noise-free):
    φ̈ = Λ(u + ΘΦ + d), Λ = fΛnom, Φ = θ̇ψ̇ an exogenous signal set in the measurement."""
    v = controller_for(cfg, "actuator")
    d = v.designs[0]
    lam = f * d.lam
    ctrl = MracController(v)
    gam = np.array(
        [
            cfg.mrac.extended.gamma_kx_angle[0],
            cfg.mrac.extended.gamma_kx_rate[0],
            cfg.mrac.extended.gamma_kr[0],
            cfg.mrac.gamma[0],
            cfg.mrac.extended.gamma_bias[0],
        ]
    )
    w_star = np.array(
        [d.kx[0] * (1 / f - 1), d.kx[1] * (1 / f - 1), d.kr * (1 / f - 1), theta, bias]
    )
    x = np.array([e_init[0], e_init[1]])
    meas = np.zeros(N_MEAS)
    meas[M_PHI], meas[M_PHI_D] = x
    ctrl.reset(meas)
    ctrl.state[S_XM : S_XM + 2] = 0.0  # e(0) = x(0): the reference at rest
    ie = S_EXT  # roll's block
    ctrl.state[ie + EX_DKX0], ctrl.state[ie + EX_DKX1] = w0[0], w0[1]
    ctrl.state[ie + EX_DKR], ctrl.state[S_THETA], ctrl.state[ie + EX_BIAS] = w0[2], w0[3], w0[4]
    n = round(seconds / h)
    vs = np.zeros(n + 1)
    errs = np.zeros(n + 1)
    cmd = np.zeros(4)
    cmd[3] = 0.0
    for k in range(n + 1):
        t = k * h
        meas[M_PHI], meas[M_PHI_D] = x
        meas[M_THETA_D] = 0.8 * math.sin(3.1 * t)
        meas[M_PSI_D] = 0.9 * math.cos(2.3 * t)
        phi_reg = meas[M_THETA_D] * meas[M_PSI_D]
        cmd[0] = 0.1 * math.sin(1.7 * t) + 0.05 * math.sin(5.3 * t)
        w = np.array(
            [
                ctrl.state[ie + EX_DKX0],
                ctrl.state[ie + EX_DKX1],
                ctrl.state[ie + EX_DKR],
                ctrl.state[S_THETA],
                ctrl.state[ie + EX_BIAS],
            ]
        )
        e = x - ctrl.state[S_XM : S_XM + 2]
        vs[k] = lyapunov(e, d.p, w - w_star, gam, lam)
        errs[k] = float(np.linalg.norm((w - w_star)[gam > 0]))
        if k == n:
            break
        u = ctrl.step(meas, cmd, h)[1]
        acc = lam * (u + theta * phi_reg + bias)  # u, Φ held over the step: exact
        x = np.array([x[0] + h * x[1] + 0.5 * h * h * acc, x[1] + h * acc])
    return vs, errs


@settings(max_examples=12)
@given(
    f=st.floats(0.4, 2.5),
    c=st.floats(-0.9, 0.9),
    bias=st.floats(-3.0, 3.0),
    frac=st.lists(st.floats(-0.6, 0.6), min_size=5, max_size=5),
    e0=st.floats(-0.1, 0.1),
    e1=st.floats(-0.3, 0.3),
    modification=st.sampled_from(["mrac", "projection"]),
)
def test_lyapunov_function_does_not_grow_on_the_matched_plant(
    paper_cfg: ExperimentConfig,
    f: float,
    c: float,
    bias: float,
    frac: list[float],
    e0: float,
    e1: float,
    modification: str,
) -> None:
    """The full law (every Γ > 0) without leakage: V̇ = -eᵀQe (+ projection's term, <= 0)
    in continuous time. The step is explicit Euler on ŵ with u held, which adds O(h²) a
    step: V sampled every 20 ms never rises, and the step-to-step rises add up to at
    most 1e-4 of V(0) (2e-5 measured at the worst of a few hand-picked cases)."""
    cfg = ext_cfg(
        paper_cfg,
        mrac__law=modification,
        mrac__extended__gamma_kx_angle=[400.0, 400.0, 100.0],
    )
    v = controller_for(cfg, "actuator")
    d = v.designs[0]
    lo, hi = v.axp[0, P_X_LO : P_X_LO + N_EXT], v.axp[0, P_X_HI : P_X_HI + N_EXT]
    w0 = (lo + hi) / 2 + np.array(frac) * (hi - lo)  # up to 10 % from the box's edges
    vs, _ = _matched_flight(cfg, f, c / (f * d.lam), bias, w0, (e0, e1))
    steps = np.diff(vs)
    assert steps[steps > 0].sum() <= 1e-4 * vs[0] + 1e-12
    assert np.all(np.diff(vs[::100]) <= 0.0)  # every 100 steps of 0.2 ms
    assert vs[-1] < vs[0]


def test_projection_holds_under_hostile_gains(paper_cfg: ExperimentConfig) -> None:
    """Gains 100x the defaults, and noise: every estimate stays in its box."""
    x = paper_cfg.mrac.extended
    cfg = ext_cfg(
        paper_cfg,
        mrac__law="mrac",
        mrac__extended__gamma_kx_angle=[4e4] * 3,
        mrac__extended__gamma_kx_rate=[g * 100 for g in x.gamma_kx_rate],
        mrac__extended__gamma_kr=[g * 100 for g in x.gamma_kr],
        mrac__extended__gamma_bias=[g * 100 for g in x.gamma_bias],
        run__duration_s=5.0,
    )
    m = simulate(cfg, record=False).metrics
    v = controller_for(cfg, "actuator")
    assert m.estimates_min is not None and m.estimates_max is not None
    lo, hi = np.array(m.estimates_min), np.array(m.estimates_max)
    assert np.all(lo >= v.axp[:, P_X_LO : P_X_LO + N_EXT] - 1e-12)
    assert np.all(hi <= v.axp[:, P_X_HI : P_X_HI + N_EXT] + 1e-12)
    assert np.any(hi - lo > 0.1)  # they did move


def test_batch_and_flight_run_the_same_extended_step() -> None:
    """The batch kernel and the online controller on the vehicle's plant (the demo's
    loop, in process) give the same true error: the demo's check, for the extended law."""
    from quadmrac_offboard.common.config import bundled_config_path
    from quadmrac_offboard.faults.airframe_cases import AirframeCase, run_case

    base = load_config(bundled_config_path("demo.toml")).replace(
        run__duration_s=6.0, sensor__angle_std_rad=0.0
    )
    cfg = base.replace(mrac__structure=EXT3, mrac__law="emod")
    batch = simulate(cfg, record=False).metrics
    nominal = AirframeCase("nominal", "the config's own plant", "paper", (), 0.0, 1.0)
    flight = run_case(nominal, "extended", 1, base, duration_s=6.0)
    for ax in ("roll", "pitch", "yaw"):
        b = batch.axes[ax].e_true_angle_rms
        assert b > 1e-5
        assert flight["true_angle_rms"][ax] == pytest.approx(b, rel=1e-6)


def _gcs(cfg: ExperimentConfig) -> GcsLink:
    v = controller_for(cfg, "actuator")
    ctrl = MracController(v)
    mav = mavlink.MAVLink(None, 1, 191)
    m = cfg.mrac
    bounds = axis_bounds(v, m.sigma, cfg.perturbation.zeta_max)
    return GcsLink(ctrl, mav, m.law, m.sigma, m.gamma, bounds, 0.004, 10.0)


def test_gcs_serves_the_extended_gains_with_range_and_stability_checks(
    paper_cfg: ExperimentConfig,
) -> None:
    paper = _gcs(paper_cfg)
    assert len(paper.table) == 5  # a paper-law flight serves what it served before
    g = _gcs(paper_cfg.replace(mrac__structure=["paper", "extended", "paper"]))
    names = [p.name for p in g.table.all()]
    assert names[5:] == ["MRAC_XKA_P", "MRAC_XKV_P", "MRAC_XKF_P", "MRAC_XBD_P"]
    assert g.table.set("MRAC_XBD_P", REAL32, 25.0) is None
    assert g.ctrl.axp[1, P_X_LO - 1] == 25.0  # P_G_BIAS precedes the boxes
    assert "outside" in (g.table.set("MRAC_XKV_P", REAL32, 2e6) or "")
    # σ-mod with explicit leakage: Γσh <= 1 covers the extended gains too
    s = _gcs(paper_cfg.replace(mrac__structure=EXT3, mrac__law="sigma", mrac__sigma=0.01))
    assert s.table.set("MRAC_XKF_R", REAL32, 1e4) is None  # 1e4 * 0.01 * 0.004 = 0.4
    why = s.table.set("MRAC_XKF_R", REAL32, 5e4)  # 2.0
    assert why is not None and "unstable" in why


def test_diagnostics_carry_the_extended_estimates(paper_cfg: ExperimentConfig) -> None:
    g = _gcs(paper_cfg.replace(mrac__structure=["extended", "paper", "paper"]))
    g.ctrl.reset(np.zeros(N_MEAS))
    g.ctrl.state[S_EXT + EX_BIAS] = 0.75
    g.ctrl.state[S_EXT + EX_DKX1] = -0.2
    msgs = g.diagnostics(1000)
    named = {m.name: m.value for m in msgs if m.get_type() == "NAMED_VALUE_FLOAT"}
    assert named["d_roll"] == pytest.approx(0.75)
    kx1 = g.ctrl.vectors.designs[0].kx[1] - 0.2
    assert named["kv_roll"] == pytest.approx(kx1, rel=1e-6)
    assert "d_pitch" not in named  # pitch flies the paper's law
    arrays = [m for m in msgs if m.get_type() == "DEBUG_FLOAT_ARRAY"]
    ext = next(m for m in arrays if m.array_id == 2)
    assert ext.data[4] == pytest.approx(0.75) and ext.data[1] == pytest.approx(kx1, rel=1e-6)
    assert len(_gcs(paper_cfg).diagnostics(1000)) == len(msgs) - 5  # 4 names + 1 array


def test_state_layout_of_the_estimates() -> None:
    assert (EX_DKX0, EX_DKX1, EX_DKR, EX_BIAS) == (0, 1, 2, 3) and N_EXT_STATE == 4
    assert S_EXT > S_THETA
