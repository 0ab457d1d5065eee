"""`quadmrac reproduce` end to end: files, keys, seeds, figures."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.experiments import calibrate, figures, paper
from quadmrac_offboard.experiments.simulate import simulate

KEYS = {
    "e_norm_discrete",
    "e_l2",
    "e_rms",
    "e_sup",
    "theta_err_norm_discrete",
    "theta_err_l2",
    "theta_err_sup",
    "c1",
    "c2",
    "c2_as_printed",
    "theta_hat_final",
    "theta_ideal",
}
SEEDED = ("e_norm_discrete", "theta_err_norm_discrete", "e_true_norm_discrete", "theta_hat_final")


@pytest.mark.slow  # the whole reproduction: 50 s on an idle machine, 2 min under load
def test_reproduce_writes_tables_and_figures(tmp_path: Path) -> None:
    out = tmp_path / "rep"
    proc = subprocess.run(
        [sys.executable, "-m", "quadmrac_offboard.cli", "reproduce", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Table 1" in proc.stdout
    doc = json.loads((out / "tables.json").read_text())
    assert {"dt_s", "wall_s", "runs", "readings", "jr_kappa_sweep", "n_seeds"} <= set(doc)
    assert doc["n_seeds"] >= 16
    names = {r["name"] for r in doc["runs"]}
    assert "emod_sigma0.01_perturbed" in names and "smooth_deadzone_perturbed" in names
    assert paper.BASELINE in names
    for r in doc["runs"]:
        assert {"name", "law", "sigma", "perturbed", "axes"} <= set(r)
        assert r["law"] in {
            "mrac",
            "sigma",
            "emod",
            "deadzone",
            "smooth_deadzone",
            "projection",
            "none",
        }
        assert r["n_seeds"] == (doc["n_seeds"] if r["perturbed"] else 1)
        for ax in ("roll", "pitch", "yaw"):
            a = r["axes"][ax]
            assert set(a) >= KEYS
            for k in SEEDED:  # DESIGN.md: the seed mean with its sd, count and seed 1
                assert a[f"{k}_n"] == r["n_seeds"]
                assert f"{k}_sd" in a and f"{k}_seed1" in a
            if r["perturbed"]:
                assert a["e_norm_discrete_no_adaptation"] is not None
                assert a["noise_floor"] > 0
    t1 = next(r for r in doc["runs"] if r["name"] == "emod_sigma0.01_perturbed")
    assert abs(t1["axes"]["roll"]["c2"] - 14.0219) < 0.03
    # the no-adaptation baseline and the law differ in ‖e‖ by far less than the seed spread
    # of ‖Θ̃‖ would suggest: the finding the tables show
    roll = t1["axes"]["roll"]
    assert abs(roll["e_minus_no_adaptation"]) < 0.01 * roll["e_norm_discrete"]
    assert {rd["reading"] for rd in doc["readings"]} == set(calibrate.READING_KINDS) - {
        calibrate.CHOSEN
    }
    assert len(doc["jr_kappa_sweep"]) == (
        len(paper.SWEEP_JR) * len(paper.SWEEP_KAPPA) * len(paper.SWEEP_SIGMA)
    )
    figs = sorted(p.name for p in out.glob("fig*.png"))
    assert len(figs) == 19, figs
    assert [f[:5] for f in figs] == [f"fig{i:02d}" for i in range(1, 20)]
    supps = sorted(p.name for p in out.glob("supp*.png"))
    assert len(figs) + len(supps) == figures.N_FIGURES, supps
    assert (out / "supp01_theta_hat_nogyro.png").exists()
    # stderr is a pipe here, not a terminal: no progress bar, no carriage returns in a log
    assert "\r" not in proc.stderr and "100%" not in proc.stderr
    md = (out / "tables.md").read_text()
    assert md.startswith("# Reproduced tables") and "±" in md


@pytest.mark.parametrize("fmt", ["svg", "pdf"])
def test_figure_formats(paper_cfg: ExperimentConfig, tmp_path: Path, fmt: str) -> None:
    r = simulate(paper_cfg.replace(run__duration_s=1.0))
    style = figures.Style(fmt, dpi=72)
    p = figures.tracking(r, "roll", "t", tmp_path / "x", style)
    assert p.suffix == "." + fmt and p.stat().st_size > 0


def test_figure_style_is_checked() -> None:
    with pytest.raises(ValueError, match="png, pdf, svg"):
        figures.Style("jpg")
    with pytest.raises(ValueError):
        figures.Style("png", dpi=0)
