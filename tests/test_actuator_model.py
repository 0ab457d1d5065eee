"""The actuator model of the one step (control/actuator_model.py): identified in flight
from the controller's own data, compensated only when it fits, off by default."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadmrac_offboard.common.config import ExperimentConfig, bundled_config_path, load_config
from quadmrac_offboard.common.errors import ConfigError
from quadmrac_offboard.control.actuator_model import actuator_command, actuator_models
from quadmrac_offboard.control.build import controller_for
from quadmrac_offboard.control.controller import MracController
from quadmrac_offboard.control.layout import (
    AC_ACTIVE,
    AC_BETA,
    AC_CAND,
    AC_J,
    AC_S1,
    AK_T,
    D_XM0,
    M_PHI,
    M_PHI_D,
    M_PSI,
    M_PSI_D,
    M_THETA,
    M_THETA_D,
    M_Z,
    N_AC_CAND,
    N_DA,
    N_MEAS,
    P_ACT_ON,
    S_ACT,
    U_TX,
    U_TY,
    U_TZ,
)
from quadmrac_offboard.experiments.lane_kernel import lane_eligible
from quadmrac_offboard.experiments.simulate import prepare

H = 0.004
DEMO = load_config(bundled_config_path("demo.toml"))
ON = DEMO.replace(
    mrac__actuator__identify=[True] * 3,
    mrac__angle_filter_k=[1.0] * 3,
    mrac__structure=["extended"] * 3,
)


def test_off_by_default_everywhere_and_refused_where_it_cannot_work() -> None:
    for cfg in (ExperimentConfig(), load_config(), DEMO):
        assert cfg.mrac.actuator.identify == (False, False, False)
        assert not controller_for(cfg, "actuator").axp[:, P_ACT_ON].any()
    with pytest.raises(ConfigError, match=r"mrac\.actuator\.identify: needs a torque"):
        controller_for(ON, "rates")
    paper_yaw = ON.replace(mrac__structure=["extended", "extended", "paper"])
    with pytest.raises(ConfigError, match=r"yaw: needs mrac\.structure 'extended'"):
        controller_for(paper_yaw, "actuator")
    on = prepare(
        load_config().replace(
            mrac__actuator__identify=[True, False, False],
            mrac__structure=["extended", "paper", "paper"],
        )
    )
    assert on.ctrl.axp[0, P_ACT_ON] == 1.0
    assert not lane_eligible(on.pl, on.ctrl.axp)


def test_the_inverse_delivers_the_filtered_torque_through_the_lag() -> None:
    """A chosen lag (τ = 50 ms, β = 0): the first-order lag of the sent command, sampled
    exactly, equals the law's torque through the lead filter (τf = 10 ms), to rounding."""
    c = MracController(controller_for(ON, "actuator"))
    axp, st = c.axp, c.state
    st[S_ACT + AC_ACTIVE], st[S_ACT + AC_J], st[S_ACT + AC_BETA] = 1.0, 5.0, 0.0
    a, af = math.exp(-H / 0.05), math.exp(-H / 0.01)
    rng = np.random.default_rng(2)
    t_plant = tf = 0.0
    for _ in range(400):
        u_law = float(rng.normal(0.0, 0.3))
        u = actuator_command(axp, st, 0, u_law, H)
        t_plant = a * t_plant + (1.0 - a) * u
        tf = af * tf + (1.0 - af) * u_law
        assert t_plant == pytest.approx(tf, abs=1e-12)
        assert st[S_ACT + AC_CAND + N_AC_CAND * 5 + AK_T] == pytest.approx(t_plant, abs=1e-12)


def _fly(
    tau: float, beta: float, identify: bool = True, seconds: float = 40.0
) -> tuple[MracController, float]:
    """The controller (demo's design, 250 Hz) on three decoupled axes whose torque is
    Λ (β u + (1 − β) T_τ), T_τ the command's first-order lag, Λ the nominal; 1 kHz
    Euler physics; 0.1 rad square waves of 4 s on every axis. Returns the controller and the
    worst axis's rms angle error to the reference model over the last 20 s."""
    cfg = ON.replace(mrac__actuator__identify=[identify] * 3)
    c = MracController(controller_for(cfg, "actuator"))
    lam = [d.lam for d in c.vectors.designs]
    x = np.zeros(6)  # angle, rate per axis
    t_lag = np.zeros(3)
    n = round(seconds / H)
    err = np.zeros((n, 3))
    for k in range(n):
        r = 0.1 if (k * H) % 4.0 < 2.0 else -0.1
        meas = np.zeros(N_MEAS)
        meas[[M_PHI, M_THETA, M_PSI]] = x[0::2]
        meas[[M_PHI_D, M_THETA_D, M_PSI_D]] = x[1::2]
        meas[M_Z] = 1.0
        u = c.step(meas, np.array([r, r, r, 1.0]), H)[[U_TX, U_TY, U_TZ]].copy()
        err[k] = x[0::2] - c.diag[[D_XM0 + N_DA * i for i in range(3)]]
        for _ in range(4):
            if tau > 0:
                t_lag += 0.001 / tau * (u - t_lag)
                torque = beta * u + (1.0 - beta) * t_lag
            else:
                torque = u
            for i in range(3):
                x[2 * i] += 0.001 * x[2 * i + 1]
                x[2 * i + 1] += 0.001 * lam[i] * torque[i]
    tail = err[-round(20.0 / H) :]
    return c, float(np.max(np.sqrt(np.mean(tail**2, axis=0))))


def test_a_lag_is_found_and_compensated() -> None:
    c, e_on = _fly(0.05, 0.0)
    for m in actuator_models(c.state, c.axp):
        assert m["active"] and m["beta"] == 0.0
        assert 0.04 <= m["tau_s"] <= 0.06
    _, e_off = _fly(0.05, 0.0, identify=False)
    assert e_on < 0.6 * e_off, (e_on, e_off)


def test_a_lead_is_found() -> None:
    c, _ = _fly(0.08, 4.0)
    for m in actuator_models(c.state, c.axp):
        assert m["active"] and m["beta"] >= 2.0
        assert m["tau_s"] >= 0.03


def test_no_dynamics_nothing_is_compensated() -> None:
    c, _ = _fly(0.0, 1.0)
    assert not any(m["active"] for m in actuator_models(c.state, c.axp))


def test_over_mavlink_a_vehicle_with_lagged_motors_is_identified_and_flies() -> None:
    """fly_virtual (the controller and the simulated vehicle over MAVLink frames): the
    paper's plant with 50 ms motors, 8 s square waves; the summary names the lags found."""
    from quadmrac_offboard.api import fly_virtual

    cfg = ON.replace(
        plant__motor_tau_s=0.05,
        command__roll__period_s=8.0,
        command__pitch__period_s=8.0,
        command__yaw__period_s=8.0,
    )
    r = fly_virtual(cfg, None, 30.0)
    assert not r.crashed and r.summary["error"] is None
    models = r.summary["actuators"]
    for ax in ("roll", "pitch", "yaw"):
        assert models[ax]["active"] and models[ax]["beta"] == 0.0, models
        assert 0.04 <= models[ax]["tau_s"] <= 0.08, models
    assert max(r.true_e_rms.values()) < 0.01
    off = fly_virtual(cfg.replace(mrac__actuator__identify=[False] * 3), None, 30.0)
    assert off.summary["actuators"] is None


def test_the_fit_pauses_while_adaptation_is_frozen() -> None:
    c = MracController(controller_for(ON, "actuator"))
    m = np.zeros(N_MEAS)
    m[M_Z] = 1.0
    cmd = np.array([0.1, 0.1, 0.1, 1.0])
    for k in range(50):
        m[M_PHI_D] = 0.01 * k
        c.step(m, cmd, H)
    weight = c.state[S_ACT + AC_S1]
    for k in range(50):
        m[M_PHI_D] = -0.01 * k
        c.step(m, cmd, H, freeze=True)
    assert c.state[S_ACT + AC_S1] == weight  # nothing added while frozen
    c.step(m, cmd, H)
    assert c.state[S_ACT + AC_S1] > weight
