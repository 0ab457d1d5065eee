"""`quadmrac faults report` and `quadmrac demo --faults`: the matrix's cells, its outputs,
and the CLI paths end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from quadmrac_offboard.cli import main
from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.common.fault_profile import load_profile
from quadmrac_offboard.faults.report import (
    Cell,
    breaking_points,
    law_config,
    loss_profile,
    markdown,
    run_cell,
)
from quadmrac_offboard.faults.virtual_flight import fly_virtual

SUITE = str(bundled_config_path("fault_matrix.toml"))  # the paper's Γ


def test_virtual_flight_is_reproducible_and_sees_the_true_error() -> None:
    cfg = load_config(SUITE)
    prof = load_profile(bundled_config_path("faults") / "sensor_bias_walk.toml")
    a, b = fly_virtual(cfg, prof, 8.0), fly_virtual(cfg, prof, 8.0)
    assert np.array_equal(a.trace, b.trace, equal_nan=True) and a.link == b.link
    # The roll bias (0.03 rad from 5 s) is invisible to e once the loop has settled on the
    # biased angle, but not to the true error.
    from quadmrac_offboard.control.trace import TRACE_COLUMNS as C

    t = a.trace[:, 0]
    late = t > 6.5
    seen = a.trace[late, C.index("phi")] - a.trace[late, C.index("xm_roll")]
    true = a.truth[late, 0] - a.trace[late, C.index("xm_roll")]
    assert np.mean(np.abs(seen)) < 0.005
    assert abs(np.mean(true) + 0.03) < 0.005  # the vehicle flies 0.03 rad under the belief
    assert not a.crashed and a.summary["phase"] == "DONE"


def test_cells_metrics_and_breaking_points() -> None:
    clean = load_profile(bundled_config_path("faults") / "clean.toml")
    rows = [
        run_cell((Cell("clean", "profile", 0.0, law, clean), SUITE, 20.0))
        for law in ("emod", "mrac")
    ]
    emod, mrac = rows
    # e-mod flies; plain MRAC with the paper's Γ diverges at 250 Hz with no fault at all
    # (Θ̂ passes 10 after 12 s and runs away before 20 s).
    assert not emod["broken"] and emod["true_e_rms_mean"] < 0.01
    assert mrac["broken"] and mrac["theta_err_max"] > 10
    sweep = [
        run_cell((Cell(f"loss {p}", "loss", p, "emod", loss_profile(p, 7)), SUITE, 4.0))
        for p in (0.0, 0.3)
    ]
    assert breaking_points(sweep, "loss") == {"emod": None}
    doc = {
        "laws": ["emod", "mrac"],
        "results": rows + sweep,
        "duration_s": 6.0,
        "config": "fault_matrix.toml",
        "wall_s": 1.0,
        "breaks": {"loss": breaking_points(sweep, "loss"), "noise": {}},
    }
    md = markdown(doc)
    assert "| clean |" in md and "✗" in md and "plain MRAC" in md


def test_gamma_scaled_variant() -> None:
    base = load_config(SUITE)
    cfg = law_config(base, "mrac@0.2")
    assert cfg.mrac.law == "mrac"
    assert cfg.mrac.gamma == pytest.approx([g * 0.2 for g in base.mrac.gamma])


@pytest.mark.faults
def test_report_command_writes_tables_and_plots(tmp_path: Path) -> None:
    out = tmp_path / "rep"
    assert (
        main(
            [
                "faults",
                "report",
                "--out",
                str(out),
                "--laws",
                "emod,none",
                "--duration",
                "4",
                "--airframe-seeds",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    doc = json.loads((out / "faults.json").read_text())
    n_rows = 14 + 8 + 6  # profiles, loss levels, noise levels
    assert len(doc["results"]) == 2 * n_rows
    assert set(doc["breaks"]) == {"loss", "noise"}
    for f in ("faults.md", "faults_loss.png", "faults_noise.png", "faults_profiles.png"):
        assert (out / f).stat().st_size > 1000, f
    # the airframe rows (issue 21): every case by the extended law, the paper's, none and
    # the full controller (gyro-aided angle, actuator model)
    air = doc["airframes"]
    assert {(r["case"], r["law"]) for r in air} == {
        (c, law)
        for c in ("airframe_f450", "rotor1_70", "mass_inertia_up", "mass_inertia_down")
        for law in ("extended", "paper", "none", "extended_full")
    }
    by = {(r["case"], r["law"]): r["true_angle_rms_max_median"] for r in air}
    # one seed, but the rotor fault is not close: the extended law absorbs it, the others not
    assert by[("rotor1_70", "extended")] < 0.03 < by[("rotor1_70", "paper")]
    e = {(r["case"], r["law"]): r["true_e_rms_max_median"] for r in air}
    # the F450's (angle, rate) error: the full controller within 0.02, the extended law not
    assert e[("airframe_f450", "extended_full")] < 0.02 < e[("airframe_f450", "extended")]
    assert "Airframes and faults it was not designed for" in (out / "faults.md").read_text()
    assert (out / "faults_airframes.png").stat().st_size > 1000
    assert main(["faults", "report", "--out", str(out), "--laws", "bogus"]) == 2


@pytest.mark.faults
def test_demo_with_a_fault_profile(tmp_path: Path) -> None:
    """`quadmrac demo --faults`: link faults on the controller, sensor faults in the
    simulator, on the real-time clock; both show in the summary."""
    prof = tmp_path / "mixed.toml"
    prof.write_text(
        'seed = 3\n[link]\nloss = 0.05\n[[sensor.faults]]\nkind = "bias"\n'
        'channels = ["phi"]\noffset = 0.02\n'
    )
    out = tmp_path / "demo"
    assert (
        main(["demo", "--out", str(out), "--duration", "4", "--quiet", "--faults", str(prof)]) == 0
    )
    s = json.loads((out / "summary.json").read_text())
    assert s["clock"] == "realtime" and "agreement" not in s
    lf = s["link"]["faults"]
    assert lf["send"]["lost_random"] > 0 and lf["recv"]["lost_random"] > 0
    assert s["vehicle_report"]["vehicle_faults"]["sensor_samples_faulted"]["bias"] > 500
