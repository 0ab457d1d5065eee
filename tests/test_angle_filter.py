"""The gyro-aided angle estimate of the one step (control/step.py: gyro_aided_angle).

Off by default (the paper's law sees the measured angle); with ``mrac.angle_filter_k`` it
is a complementary filter whose noise and tracking follow from its discrete form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadmrac_offboard.common.config import ExperimentConfig, bundled_config_path, load_config
from quadmrac_offboard.control.build import controller_for
from quadmrac_offboard.control.controller import MracController
from quadmrac_offboard.control.layout import (
    AXES,
    M_PHI,
    M_PHI_D,
    M_PSI,
    M_PSI_D,
    M_THETA,
    M_THETA_D,
    N_MEAS,
    P_ANGLE_K,
    S_ANGLE_EST,
)
from quadmrac_offboard.experiments.lane_kernel import lane_eligible
from quadmrac_offboard.experiments.simulate import prepare, simulate

H = 0.004
CMD = np.array([0.0, 0.0, 0.0, 1.0])


def _ctrl(k: float) -> MracController:
    cfg = ExperimentConfig().replace(mrac__angle_filter_k=[k] * 3)
    return MracController(controller_for(cfg, "actuator"))


def test_off_by_default_and_the_paper_configs_keep_it_off() -> None:
    for cfg in (ExperimentConfig(), load_config(), load_config(bundled_config_path("demo.toml"))):
        assert cfg.mrac.angle_filter_k == (0.0, 0.0, 0.0)
        assert not controller_for(cfg, "actuator").axp[:, P_ANGLE_K].any()


def test_off_the_law_sees_the_measured_angle() -> None:
    """k = 0: the same setpoints as a controller whose estimate slots hold garbage."""
    a, b = _ctrl(0.0), _ctrl(0.0)
    rng = np.random.default_rng(3)
    for i in range(300):
        m = rng.normal(0.0, 0.1, N_MEAS)
        ua = a.step(m, CMD, H).copy()
        if i > 0:
            b.state[S_ANGLE_EST : S_ANGLE_EST + 3] = 1e3
        ub = b.step(m, CMD, H)
        assert np.array_equal(ua, ub)


def test_noise_is_cut_as_the_discrete_filter_predicts_and_the_motion_kept() -> None:
    """A 0.3 rad, 1 rad/s roll swing with an exact gyro and 0.08 rad of white angle noise:
    the estimate's error is the filtered noise, σ² a/(2 - a) with a = 1 - e^(-kh)."""
    k, sigma = 1.0, 0.08
    c = _ctrl(k)
    rng = np.random.default_rng(11)
    n = 25_000  # 100 s
    err = np.empty(n)
    for i in range(n):
        t = i * H
        m = np.zeros(N_MEAS)
        m[M_PHI] = 0.3 * math.sin(t) + rng.normal(0.0, sigma)
        m[M_PHI_D] = 0.3 * math.cos(t)
        m[M_THETA] = rng.normal(0.0, sigma)
        c.step(m, CMD, H)
        err[i] = c.state[S_ANGLE_EST] - 0.3 * math.sin(t)
    a = 1.0 - math.exp(-k * H)
    predicted = sigma * math.sqrt(a / (2.0 - a))  # 0.0036 rad: 22x below the raw noise
    measured = float(np.sqrt(np.mean(err[2500:] ** 2)))  # after 10 time constants
    assert 0.8 * predicted < measured < 1.25 * predicted, (measured, predicted)
    assert abs(float(np.mean(err[2500:]))) < 1e-3  # the swing passes without lag or bias


def test_a_long_interval_blends_toward_the_measurement_and_resync_restarts() -> None:
    c = _ctrl(2.0)
    m = np.zeros(N_MEAS)
    c.step(m, CMD, H)
    m[M_PHI] = 0.2  # a step the gyro did not see
    c.step(m, CMD, 1.0)  # one second after a gap: blend 1 - e^-2
    est = c.state[S_ANGLE_EST]
    assert est == pytest.approx(0.2 * (1.0 - math.exp(-2.0)), rel=1e-12)
    c.resync(m)
    assert c.state[S_ANGLE_EST] == 0.2


def test_yaw_estimate_crosses_pi_without_a_jump() -> None:
    """Yaw turning at 1 rad/s through ±π: the estimate follows the unwrapped yaw (the first
    sample is integrated once more than measured: h of lead, decaying at the crossover)."""
    c = _ctrl(1.0)
    m = np.zeros(N_MEAS)
    psi = 3.0
    last = psi
    for _ in range(500):  # 2 s: through π at about 0.14 s
        m[M_PSI] = math.remainder(psi, 2.0 * math.pi)
        m[M_PSI_D] = 1.0
        c.step(m, CMD, H)
        est = c.state[S_ANGLE_EST + 2]
        assert abs(est - psi) <= H + 1e-12
        assert abs(est - last) < 2.0 * H  # no 2π step
        last = est
        psi += H
    assert m[M_PSI] < 0.0  # it did wrap


def test_each_axis_has_its_own_crossover() -> None:
    cfg = ExperimentConfig().replace(mrac__angle_filter_k=[0.0, 5.0, 0.0])
    c = MracController(controller_for(cfg, "actuator"))
    m = np.zeros(N_MEAS)
    c.step(m, CMD, H)
    m[M_PHI] = m[M_THETA] = 0.1
    m[M_THETA_D] = 0.0
    c.step(m, CMD, H)
    assert c.state[S_ANGLE_EST + 1] == pytest.approx(0.1 * (1.0 - math.exp(-5.0 * H)))
    assert c.state[S_ANGLE_EST] == 0.0  # roll unfiltered: its slot is not advanced


def test_lane_groups_take_only_the_paper_measurement_path() -> None:
    base = load_config()
    off, on = prepare(base), prepare(base.replace(mrac__angle_filter_k=[1.0, 1.0, 1.0]))
    assert lane_eligible(off.pl, off.ctrl.axp)
    assert not lane_eligible(on.pl, on.ctrl.axp)


def test_a_batch_run_gets_it_and_the_noise_costs_less() -> None:
    cfg = load_config().replace(
        mrac__angle_filter_k=[1.0, 1.0, 1.0], run__duration_s=2.0, run__seed=4
    )
    r1 = simulate(cfg)
    r2 = simulate(cfg.replace(mrac__angle_filter_k=[0.0, 0.0, 0.0]))
    on = [r1.metrics.axes[a].e_true_angle_rms for a in AXES]
    off = [r2.metrics.axes[a].e_true_angle_rms for a in AXES]
    # the paper's 0.1 rad noise: the filter shrinks the true error the noise causes
    assert max(on) < 0.5 * max(off), (on, off)
