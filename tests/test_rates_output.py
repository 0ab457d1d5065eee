"""The ``rates`` output (PX4 >= 1.14): each axis's MRAC treats the autopilot's closed rate
loop as its plant, ẋ2 = (u - x2)/τ + ΘΦ, and sends body rates in SET_ATTITUDE_TARGET."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from quadmrac_offboard.cli import main
from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.control.build import build_controller, rate_loop_plant
from quadmrac_offboard.offboard.signals import body_rate_command

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("tau", [0.02, 0.05, 0.1])
def test_matching_conditions_for_the_rate_loop(paper_cfg: ExperimentConfig, tau: float) -> None:
    c = paper_cfg
    v = build_controller(
        c.plant, c.reference, c.mrac, c.altitude, rate_loop_tau=(tau,) * 3, rate_limit=(4.0,) * 3
    )
    wn2, xi = c.reference.omega_n_sq, c.reference.xi
    wn = math.sqrt(wn2)
    for d in v.designs:
        a, lam = rate_loop_plant(tau)
        assert np.allclose(d.a, a) and d.lam == pytest.approx(1.0 / tau)
        # The derivation in docs/architecture.md: Kx = [-τωn², 1 - 2ξωnτ], Kr = τωn².
        assert np.allclose(d.kx, [-tau * wn2, 1.0 - 2.0 * xi * wn * tau])
        assert d.kr == pytest.approx(tau * wn2)
        b = np.array([[0.0], [1.0]])
        assert np.allclose(d.a + b * lam @ d.kx.reshape(1, 2), d.am)
        assert np.allclose((b * lam * d.kr).ravel(), d.bm)
    assert np.all(v.theta_ideal == 0.0)


def test_body_rate_command_converts_and_limits() -> None:
    u = np.array([10.0, 0.5, -0.2, 0.3])  # [F, φ̇c, θ̇c, ψ̇c]
    p, q, r = body_rate_command(u, 0.0, 0.0, (4.0, 4.0, 4.0))
    assert (p, q, r) == pytest.approx((0.5, -0.2, 0.3))  # level: Euler rates = body rates
    p, q, r = body_rate_command(u, 0.3, 0.2, (4.0, 4.0, 4.0))
    assert p == pytest.approx(0.5 - math.sin(0.2) * 0.3)
    assert body_rate_command(np.array([0, 9.0, math.nan, -9.0]), 0, 0, (1, 2, 3)) == (1, 0, -3)


def test_rates_output_flies_the_simulated_px4_rate_loop(tmp_path: Path) -> None:
    """Closed loop over UDP against the vehicle's PX4-like rate loop (P gains 20/20/10, so
    τ = 0.05/0.05/0.1 s as configured). Without noise the tracking error measures the MRAC,
    not the sensors. Measured over 50 s: e_rms 0.003 rad, e_sup 0.05 rad (after the ±0.1 rad
    square wave's 0.2 rad steps); the bounds leave about 1.5x room for run-to-run noise."""
    cfg = tmp_path / "rates.toml"
    cfg.write_text(
        f'extends = "{REPO / "configs" / "demo.toml"}"\n'
        '[offboard]\noutput = "rates"\n'
        "[sensor]\nangle_std_rad = 0.0\nrate_std_rad_s = 0.0\n"
        "[perturbation]\nangle_std = 0.0\nrate_std = 0.0\n"
    )
    out = tmp_path / "out"
    assert (
        main(["demo", "--config", str(cfg), "--out", str(out), "--duration", "12", "--quiet"]) == 0
    )
    s = json.loads((out / "summary.json").read_text())
    assert s["output"] == "rates"
    for ax in ("roll", "pitch", "yaw"):
        a = s["axes"][ax]
        assert a["e_rms"] < 0.01 and a["e_sup"] < 0.08, (ax, a)
    handled = s["vehicle_report"]["rejected"]
    assert not handled, handled
