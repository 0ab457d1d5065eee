"""The paper's claims on the closed loop: convergence without perturbation, no drift with
the robust laws under perturbation, drift of plain MRAC; determinism of the batch runs."""

from __future__ import annotations

import numpy as np
import pytest

from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.control.layout import AXES
from quadmrac_offboard.control.trace import TR_TRUE
from quadmrac_offboard.experiments.paper import RUNS, run_config
from quadmrac_offboard.experiments.paper import exciting as paper_exciting
from quadmrac_offboard.experiments.simulate import (
    RunResult,
    bounds_of,
    simulate,
    simulate_batch,
    simulate_many,
)


def exciting(cfg: ExperimentConfig) -> ExperimentConfig:
    return paper_exciting(run_config(cfg, RUNS[0]))


def test_unperturbed_emod_converges_to_ideal_theta(paper_cfg: ExperimentConfig) -> None:
    r = simulate(exciting(paper_cfg))
    t = r.col("t_s")
    late = t >= 40.0
    for axis in ("roll", "pitch", "yaw"):
        ideal = r.metrics.axes[axis].theta_ideal
        th = r.col(f"theta_hat_{axis}")
        # started 0.03-0.1 away; over the last 10 s its mean sits within 0.003 of Θ and it
        # never strays more than 0.0125 (a quarter of |Θ|): the e-mod leakage and the
        # ongoing excitation keep a small ripple
        assert abs(th[0] - ideal) > 0.02
        assert abs(np.mean(th[late]) - ideal) < 0.003, axis
        assert np.max(np.abs(th[late] - ideal)) < 0.0125, axis
        assert r.metrics.axes[axis].e_sup < 0.02


def _window_rms(r: RunResult, axis: str, n: int = 4) -> list[float]:
    err = r.col(f"theta_hat_{axis}") - r.metrics.axes[axis].theta_ideal
    k = len(err) // n
    return [float(np.sqrt(np.mean(err[i * k : (i + 1) * k] ** 2))) for i in range(n)]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_plain_mrac_drifts_and_robust_laws_do_not(paper_cfg: ExperimentConfig, seed: int) -> None:
    """200 s perturbed runs of the Table 1 scenario, RMS of Θ̃ per 50-s window.

    Bounds: |Θ| = 0.05, so a Θ̃ RMS of 0.25 (5 |Θ|) is a parameter estimate that has
    wandered far from anything physical; a last window more than 1.5x the largest earlier
    one would be growth (noise moves window RMS by about ±40 % here, across seeds).
    Over 200 s plain MRAC wanders (RMS 0.3-1.0) but does not grow monotonically; an
    unbounded growth is not shown by this test, nor seen in these runs."""
    base = paper_cfg.replace(run__duration_s=200.0, run__seed=seed)
    runs = {
        "mrac": simulate(base.replace(mrac__law="mrac", mrac__sigma=0.0)),
        "emod": simulate(base.replace(mrac__law="emod", mrac__sigma=0.01)),
        "sigma": simulate(base.replace(mrac__law="sigma", mrac__sigma=0.01)),
        "projection": simulate(base.replace(mrac__law="projection", mrac__theta_max=0.2)),
        # a dead-zone above the noise floor (‖e‖ of the noise alone is about 0.08-0.1)
        "smooth_deadzone_e0_0.3": simulate(
            base.replace(mrac__law="smooth_deadzone", mrac__deadzone_e0=0.3)
        ),
    }
    w = {
        law: {ax: _window_rms(r, ax) for ax in ("roll", "pitch", "yaw")} for law, r in runs.items()
    }
    # Plain MRAC drifts: on roll or pitch, the last 100 s sit far from Θ, far beyond e-mod.
    late = {law: max(np.mean(w[law][ax][2:]) for ax in ("roll", "pitch")) for law in w}
    assert late["mrac"] > 0.25, w["mrac"]
    assert late["mrac"] > 3 * late["emod"], (w["mrac"], w["emod"])
    for law in ("emod", "sigma", "projection", "smooth_deadzone_e0_0.3"):
        for ax, win in w[law].items():
            assert max(win) < 0.25, (law, ax, win)
            # no growth; the 0.01 floor (20 % of |Θ|) keeps a relative test from firing on
            # numbers near zero (the dead-zone's yaw Θ̃ creeps from 0.0006 to 0.0034 over
            # 200 s, reported in docs/reproduction.md)
            assert win[3] <= 1.5 * max(win[:3]) + 0.01, (law, ax, win)
    theta = np.stack([runs["projection"].col(f"theta_hat_{ax}") for ax in AXES])
    assert np.max(np.abs(theta)) <= 0.2 + 1e-12


def test_dead_zone_below_noise_floor_behaves_like_plain_mrac(paper_cfg: ExperimentConfig) -> None:
    """A finding, kept as a test: with e0 = 0.01 (the paper's) far below the noise-driven
    ‖e‖, μ = 1 almost always and the smooth dead-zone drifts like plain MRAC."""
    base = paper_cfg.replace(run__duration_s=100.0)
    a, b = simulate_batch(
        [
            base.replace(mrac__law="mrac"),
            base.replace(mrac__law="smooth_deadzone"),
        ]
    )
    for axis in ("roll", "pitch", "yaw"):
        ma = a.axes[axis].theta_hat_max_abs
        mb = b.axes[axis].theta_hat_max_abs
        assert mb == pytest.approx(ma, rel=0.25)


def test_batch_equals_single_runs_and_is_seeded(paper_cfg: ExperimentConfig) -> None:
    cfgs = [paper_cfg.replace(run__duration_s=5.0, run__seed=s) for s in (1, 2, 1)]
    batch = simulate_batch(cfgs)
    single = simulate(cfgs[0], record=False).metrics
    assert batch[0] == single  # same seed, same stream, same numbers bit for bit
    assert batch[2] == batch[0]
    assert batch[1].axes["roll"].e_norm_discrete != batch[0].axes["roll"].e_norm_discrete


def test_the_batch_bounds_are_each_runs_own(paper_cfg: ExperimentConfig) -> None:
    """simulate_many computes c1, c2 once for the runs that share design, σ and ζmax:
    every result still has its run's bounds, in a dict of its own."""
    base = paper_cfg.replace(run__duration_s=0.2)
    cfgs = [base.replace(run__seed=s) for s in (1, 2)]
    cfgs.append(base.replace(perturbation__zeta_max=2 * base.perturbation.zeta_max))
    cfgs.append(base.replace(mrac__sigma=3 * base.mrac.sigma))
    results = simulate_many(cfgs)
    for c, r in zip(cfgs, results, strict=True):
        assert r.bounds == bounds_of(c)
    assert results[0].bounds is not results[1].bounds
    assert results[2].bounds["roll"].c1 != results[0].bounds["roll"].c1
    assert results[3].bounds["roll"].c2 != results[0].bounds["roll"].c2


def test_decentralized_equals_full_model_without_gyro_and_limits(
    paper_cfg: ExperimentConfig,
) -> None:
    base = exciting(paper_cfg).replace(run__duration_s=5.0)
    full = base.replace(plant__model="full", plant__gyroscopic=False, plant__rotor_max_rad_s=1e5)
    dec = base.replace(plant__model="decentralized")
    a = simulate(full)
    b = simulate(dec)
    true = slice(TR_TRUE, TR_TRUE + 8)  # the plant state
    np.testing.assert_allclose(a.trace[:, true], b.trace[:, true], atol=1e-6)


def test_paper_runs_stay_finite(paper_cfg: ExperimentConfig) -> None:
    res = simulate_batch([run_config(paper_cfg, r) for r in RUNS])
    for run, m in zip(RUNS, res, strict=True):
        assert not m.diverged, run.name
        for a in m.axes.values():
            assert np.isfinite(a.e_norm_discrete) and np.isfinite(a.theta_err_norm_discrete)


def test_paper_clean_run_converges_without_the_gyroscopic_term(
    paper_cfg: ExperimentConfig,
) -> None:
    """The calibrated square waves (yaw included) excite Φ at every edge: without the
    unmodelled gyroscopic term Θ̂ reaches Θ; with it Θ̂ settles elsewhere (it absorbs it).

    "Elsewhere": ten times further from Θ than without the term, and over a third of |Θ|
    away. (The offset grows with the steps: 0.03 at the 0.05 rad steps of paper.toml, 0.08
    at the 0.1 rad steps of the earlier calibration.)"""
    clean = run_config(paper_cfg, RUNS[0])
    with_gyro, no_gyro = simulate_batch([clean, clean.replace(plant__gyroscopic=False)])
    for axis in ("roll", "pitch"):
        ideal = no_gyro.axes[axis].theta_ideal
        off_without = abs(no_gyro.axes[axis].theta_hat_final - ideal)
        off_with = abs(with_gyro.axes[axis].theta_hat_final - ideal)
        assert off_without < 0.003, axis
        assert off_with > 10 * off_without and off_with > abs(ideal) / 3, axis


def test_true_error_noise_floor_and_effort(paper_cfg: ExperimentConfig) -> None:
    """accumulate_truth: without noise the true error is the measured one; with sensor
    noise alone (no adaptation) e splits into the true error and the noise, whose norm
    is std·sqrt(N); Θ̂ ≡ 0 puts nothing in the adaptive part of u."""
    base = paper_cfg.replace(run__duration_s=10.0)
    clean = simulate(run_config(base, RUNS[0]), record=False).metrics
    noisy = simulate(base.replace(mrac__law="none"), record=False).metrics
    n = 10.0 / base.metrics.sample_period_s
    for i, ax in enumerate(AXES):
        c = clean.axes[ax]
        assert c.e_true_norm_discrete == pytest.approx(c.e_norm_discrete, rel=1e-9)
        assert c.noise_norm_discrete == 0.0
        a = noisy.axes[ax]
        std = base.sensor.angle_std_rad * base.sensor.angle_axis_scale[i]
        assert a.noise_norm_discrete == pytest.approx(std * np.sqrt(n), rel=0.03)
        # the noise sample of an instant is independent of the state it is added to
        assert a.e_norm_discrete**2 == pytest.approx(
            a.e_true_norm_discrete**2 + a.noise_norm_discrete**2, rel=0.02
        )
        assert a.u_ad_rms == 0.0 and a.u_nom_rms > 0.0
        assert a.mu_off_frac == 1.0  # the law 'none' never adapts


def test_e_hardly_depends_on_the_adaptation_under_sensor_noise(
    paper_cfg: ExperimentConfig,
) -> None:
    """The issue-20 finding, kept: with the paper's noise the measured ‖e‖ of e-mod is that
    of Θ̂ ≡ 0 within a fraction of a percent (same seed, same draws), and the adaptive
    part of u is about 1 % of the nominal part."""
    base = paper_cfg.replace(run__duration_s=20.0, mrac__sigma=0.01)
    emod, none, sigma = simulate_batch(
        [base, base.replace(mrac__law="none"), base.replace(mrac__law="sigma")]
    )
    for ax in AXES:
        e = emod.axes[ax].e_norm_discrete
        assert none.axes[ax].e_norm_discrete == pytest.approx(e, rel=0.003), ax
        assert sigma.axes[ax].e_norm_discrete == pytest.approx(e, rel=0.003), ax
        assert emod.axes[ax].u_ad_rms < 0.03 * emod.axes[ax].u_nom_rms, ax
    # σ-mod pulls Θ̂ψ to its ideal value Θψ = Jx - Jy = 0 (Table 5's yaw argument)
    assert sigma.axes["yaw"].theta_ideal == 0.0
    assert sigma.axes["yaw"].theta_err_l2 < 0.1 * emod.axes["yaw"].theta_err_l2


def test_smooth_dead_zone_engages_above_the_noise(paper_cfg: ExperimentConfig) -> None:
    """At the paper's e0 = 0.01 μ is 1 almost always; at e0 = 0.1 (the angle noise's std)
    the dead-zone is off most of the time on roll and pitch."""
    base = paper_cfg.replace(run__duration_s=10.0, mrac__law="smooth_deadzone")
    paper_e0, engaged = simulate_batch([base, base.replace(mrac__deadzone_e0=0.1)])
    for ax in ("roll", "pitch"):
        assert paper_e0.axes[ax].mu_full_frac > 0.95
        assert 0.4 < engaged.axes[ax].mu_off_frac < 0.8
        assert 0.2 < engaged.axes[ax].mu_full_frac < 0.5


def test_batch_takes_runs_of_different_sampling(paper_cfg: ExperimentConfig) -> None:
    a = paper_cfg.replace(run__duration_s=2.0)
    b = a.replace(metrics__sample_period_s=0.002, run__seed=2)
    batch = simulate_batch([a, b, a])
    assert batch[0] == simulate(a, record=False).metrics
    assert batch[1] == simulate(b, record=False).metrics
    assert batch[2] == batch[0]


def test_zeta_axis_scale(paper_cfg: ExperimentConfig) -> None:
    """ζ on the angle rows with yaw's level scaled to 0: yaw is not disturbed."""
    base = paper_cfg.replace(
        run__duration_s=5.0,
        sensor__angle_std_rad=0.0,
        perturbation__angle_std=0.1,
        perturbation__hold_s=0.1,
    )
    both, no_yaw = simulate_batch([base, base], [(1.0, 1.0, 1.0), (1.0, 1.0, 0.0)])
    clean = simulate(base.replace(perturbation__angle_std=0.0), record=False).metrics
    assert both.axes["yaw"].e_true_norm_discrete > 10 * clean.axes["yaw"].e_true_norm_discrete
    assert no_yaw.axes["yaw"].e_true_norm_discrete < 2 * clean.axes["yaw"].e_true_norm_discrete
    assert no_yaw.axes["roll"].e_true_norm_discrete > 10 * clean.axes["roll"].e_true_norm_discrete


def test_traced_batch_equals_single_traced_runs(paper_cfg: ExperimentConfig) -> None:
    from quadmrac_offboard.experiments.simulate import simulate_many

    cfgs = [paper_cfg.replace(run__duration_s=2.0, run__seed=s) for s in (1, 2, 3)]
    many = simulate_many(cfgs, traced=[True, False, True])
    for j in (0, 2):
        one = simulate(cfgs[j])
        assert many[j].metrics == one.metrics
        np.testing.assert_array_equal(many[j].trace, one.trace)
    assert many[1].trace.shape[0] == 0
    assert many[1].metrics == simulate(cfgs[1], record=False).metrics
