"""The calibration's search (on a synthetic objective: fast) and its recorded result."""

from __future__ import annotations

import dataclasses

import pytest

from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.control.scoring import AxisMetrics, RunMetrics
from quadmrac_offboard.experiments import calibrate as cal


def _metrics(scale_e: float, scale_th: float, seed: int) -> RunMetrics:
    # a small seed-dependent wobble, so the jackknife has something to measure
    w = 1.0 + 0.002 * ((seed * 7919) % 11 - 5)
    axes = {
        ax: AxisMetrics(
            e_norm_discrete=cal.TABLE1[ax]["e"] * scale_e * w,
            e_l2=0.0,
            e_rms=0.0,
            e_sup=0.0,
            theta_err_norm_discrete=cal.TABLE1[ax]["theta"] * scale_th * w,
            theta_err_l2=0.0,
            theta_err_sup=0.0,
            theta_hat_final=0.0,
            theta_hat_max_abs=0.0,
            theta_ideal=0.0,
        )
        for ax in cal.TABLE1
    }
    return RunMetrics(
        axes=axes,
        altitude_e_rms=0.0,
        z_final_m=0.0,
        diverged=False,
        t_end_s=50.0,
        sample_period_s=0.001,
    )


def _evaluator(best_noise: float, calls: list[int]) -> cal.Evaluate:
    """‖e‖ fits when noise_eq = best_noise, ‖Θ̃‖ when amplitude = 0.05; nothing else matters."""

    def ev(cands: list[cal.Candidate], seeds: tuple[int, ...]) -> list[list[RunMetrics]]:
        calls.append(len(cands))
        return [
            [_metrics(c.noise_eq / best_noise, c.amplitude_rad / 0.05, s) for s in seeds]
            for c in cands
        ]

    return ev


def test_search_widens_until_the_best_is_inside() -> None:
    calls: list[int] = []
    fit = cal.fit_reading("sensor", _evaluator(0.135, calls))
    # the first window (0.09-0.11) is widened past 0.135 to 0.17, so 0.14 (the ladder's
    # value nearest 0.135) is an interior point of the grid
    assert fit.best.noise_eq == 0.14
    w = fit.windows["noise_eq"]
    assert min(w) < fit.best.noise_eq < max(w)
    assert fit.at_limit == []
    assert fit.best.amplitude_rad == 0.05
    # dimensions the objective does not see stay at the start (the prior)
    assert fit.best.jr_kgm2 == cal.START["sensor"].jr_kgm2
    assert fit.best.kappa == cal.START["sensor"].kappa
    assert fit.best.sample_ms == cal.START["sensor"].sample_ms
    assert len(fit.metrics) == len(cal.SEEDS) + len(cal.CONFIRM_SEEDS)


def test_search_reports_a_best_at_the_ladder_end() -> None:
    fit = cal.fit_reading("sensor", _evaluator(0.5, []))
    assert fit.best.noise_eq == cal.ladder("sensor", "noise_eq")[-1]
    assert "noise_eq" in fit.at_limit


def test_better_needs_a_significant_difference() -> None:
    seeds = range(1, 9)
    good = [_metrics(1.0, 1.0, s) for s in seeds]
    near = [_metrics(1.0, 1.0, s + 1) for s in seeds]  # the same, other draws
    bad = [_metrics(1.2, 1.0, s) for s in seeds]
    assert cal.better(good, bad)
    assert not cal.better(bad, good)
    assert not cal.better(good, near)  # within the seed wobble


def test_upper_limit_takes_the_largest_value_not_rejected() -> None:
    """'both' is shown at the most ζ that does not worsen the fit significantly."""

    def ev(cands: list[cal.Candidate], seeds: tuple[int, ...]) -> list[list[RunMetrics]]:
        # ζ up to 0.01 changes nothing, beyond it ‖Θ̃‖ grows
        return [
            [
                _metrics(c.noise_eq / 0.1, (1.0 + max(0.0, c.zeta_eq - 0.01) * 30) * 1.0, s)
                for s in seeds
            ]
            for c in cands
        ]

    fit = cal.fit_reading("both", ev)
    assert fit.fit_point is not None and fit.fit_point.zeta_eq == 0.0
    assert fit.best.zeta_eq == 0.01


def test_apply_keeps_the_noise_share_of_e_across_sample_periods(
    paper_cfg: ExperimentConfig,
) -> None:
    c = cal.START["sensor"]
    a, _ = cal.apply(paper_cfg, c)
    b, _ = cal.apply(paper_cfg, dataclasses.replace(c, sample_ms=4.0))
    assert b.sensor.angle_std_rad == pytest.approx(2 * a.sensor.angle_std_rad)
    assert b.metrics.sample_period_s == pytest.approx(4 * a.metrics.sample_period_s)
    z, scale = cal.apply(paper_cfg, cal.START["zeta_angle"])
    assert z.sensor.angle_std_rad == 0.0 and z.perturbation.angle_std > 0
    assert scale == (1.0, 1.0, cal.START["zeta_angle"].yaw_scale)


def test_paper_toml_is_the_chosen_reading(paper_cfg: ExperimentConfig) -> None:
    """configs/paper.toml holds the point the calibration chose (READINGS[CHOSEN])."""
    cfg, scale = cal.apply(paper_cfg, cal.READINGS[cal.CHOSEN])
    assert scale == (1.0, 1.0, 1.0)  # a reading paper.toml can express
    assert cfg.replace(mrac__law=paper_cfg.mrac.law, mrac__sigma=paper_cfg.mrac.sigma) == (
        paper_cfg
    )


def test_every_reading_point_is_on_its_ladders() -> None:
    for reading, c in cal.READINGS.items():
        for dims in cal.BLOCKS[reading] + cal.SHARED_BLOCKS:
            for d in dims:
                assert getattr(c, d) in cal.ladder(reading, d), (reading, d)


def test_calibrate_lists_each_readings_point_first_and_fills_its_bar(
    paper_cfg: ExperimentConfig,
) -> None:
    ticks: list[int] = []

    def ev(cands: list[cal.Candidate], seeds: tuple[int, ...]) -> list[list[RunMetrics]]:
        # every reading fits when its noise parameter is 0.1 (ζ readings: 0.14)
        best = {"zeta_angle": 0.14, "zeta_rate": 1.0}
        return [
            [_metrics(c.noise_eq / best.get(c.reading, 0.1), 1.0 + c.zeta_eq, s) for s in seeds]
            for c in cands
        ]

    scored = cal.calibrate(paper_cfg, progress=ticks.append, evaluate=ev)
    head = scored[: len(cal.READING_KINDS)]
    assert {c.reading for _, c, _ in head} == set(cal.READING_KINDS)
    assert [s for s, _, _ in head] == sorted(s for s, _, _ in head)
    assert sum(ticks) == cal.n_candidates()  # the bar ends full, not past its total
