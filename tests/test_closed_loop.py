"""The paper's claims on the closed loop: convergence without perturbation, no drift with
the robust laws under perturbation, drift of plain MRAC; determinism of the batch runs."""

from __future__ import annotations

import numpy as np
import pytest

from quadmrac_offboard.config import ExperimentConfig
from quadmrac_offboard.experiments.paper import RUNS, run_config
from quadmrac_offboard.experiments.simulate import simulate, simulate_batch


def exciting(cfg: ExperimentConfig) -> ExperimentConfig:
    """Fig. 1's run with commands that excite every regressor Φi (products of two rates):
    sines of incommensurate periods on all three axes; Θ̂0 off the ideal on every axis.
    The plant is the matched decentralized model (18)-(20), for which Θ is the true value."""
    return run_config(cfg, RUNS[0]).replace(
        command__roll__kind="sine",
        command__roll__amplitude=0.3,
        command__roll__period_s=3.0,
        command__pitch__kind="sine",
        command__pitch__amplitude=0.3,
        command__pitch__period_s=4.1,
        command__yaw__kind="sine",
        command__yaw__amplitude=0.5,
        command__yaw__period_s=5.3,
        mrac__theta0=[0.05, -0.05, 0.03],
        plant__model="decentralized",
    )


def test_unperturbed_emod_converges_to_ideal_theta(paper_cfg: ExperimentConfig) -> None:
    r = simulate(exciting(paper_cfg))
    t = r.col("t")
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


def _window_max(th: np.ndarray, n: int) -> list[float]:
    k = len(th) // n
    return [float(np.max(np.abs(th[i * k : (i + 1) * k]))) for i in range(n)]


def test_plain_mrac_drifts_and_robust_laws_do_not(paper_cfg: ExperimentConfig) -> None:
    """200 s perturbed runs (the Table 1 scenario)."""
    base = paper_cfg.replace(run__duration_s=200.0, metrics__record_period_s=0.01)
    runs = {
        "mrac": simulate(base.replace(mrac__law="mrac", mrac__sigma=0.0)),
        "emod": simulate(base.replace(mrac__law="emod", mrac__sigma=0.01)),
        "sigma": simulate(base.replace(mrac__law="sigma", mrac__sigma=0.01)),
        "projection": simulate(base.replace(mrac__law="projection", mrac__theta_max=0.2)),
        # a dead-zone above the noise floor (‖e‖ of the noise alone is about 0.06-0.1)
        "smooth_deadzone_e0_0.3": simulate(
            base.replace(mrac__law="smooth_deadzone", mrac__deadzone_e0=0.3)
        ),
    }
    pitch = {k: _window_max(r.col("theta_hat_pitch"), 4) for k, r in runs.items()}
    # Plain MRAC: |Θ̂| keeps growing window after window and ends 30x away from |Θ| = 0.05.
    m = pitch["mrac"]
    assert m[0] < m[1] < m[2] < m[3], m
    assert m[3] > 1.0
    for law in ("emod", "sigma", "projection", "smooth_deadzone_e0_0.3"):
        w = pitch[law]
        for axis in ("roll", "pitch", "yaw"):
            wa = _window_max(runs[law].col(f"theta_hat_{axis}"), 4)
            # bounded: no growth in the last 50 s over the first 150 s
            assert wa[3] <= max(wa[:3]) * 1.05 + 1e-9, (law, axis, wa)
        assert w[3] < 1.0, (law, w)
    assert np.max(np.abs(runs["projection"].trace[:, 19:22])) <= 0.2 + 1e-12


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


def test_decentralized_equals_full_model_without_gyro_and_limits(
    paper_cfg: ExperimentConfig,
) -> None:
    base = exciting(paper_cfg).replace(run__duration_s=5.0)
    full = base.replace(plant__model="full", plant__gyroscopic=False, plant__rotor_max_rad_s=1e5)
    dec = base.replace(plant__model="decentralized")
    a = simulate(full)
    b = simulate(dec)
    np.testing.assert_allclose(a.trace[:, 1:9], b.trace[:, 1:9], atol=1e-6)


def test_paper_runs_stay_finite(paper_cfg: ExperimentConfig) -> None:
    res = simulate_batch([run_config(paper_cfg, r) for r in RUNS])
    for run, m in zip(RUNS, res, strict=True):
        assert not m.diverged, run.name
        for a in m.axes.values():
            assert np.isfinite(a.e_norm_discrete) and np.isfinite(a.theta_err_norm_discrete)
