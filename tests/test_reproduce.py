"""`quadmrac reproduce` end to end: files, keys, figures."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


def test_reproduce_writes_tables_and_figures(tmp_path: Path) -> None:
    out = tmp_path / "rep"
    proc = subprocess.run(
        [sys.executable, "-m", "quadmrac_offboard.cli", "reproduce", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Table 1" in proc.stdout
    doc = json.loads((out / "tables.json").read_text())
    assert {"dt_s", "wall_s", "runs"} <= set(doc)
    names = {r["name"] for r in doc["runs"]}
    assert "emod_sigma0.01_perturbed" in names and "smooth_deadzone_perturbed" in names
    keys = {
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
    for r in doc["runs"]:
        assert {"name", "law", "sigma", "perturbed", "axes"} <= set(r)
        assert r["law"] in {"mrac", "sigma", "emod", "deadzone", "smooth_deadzone", "projection"}
        for ax in ("roll", "pitch", "yaw"):
            assert keys <= set(r["axes"][ax])
    t1 = next(r for r in doc["runs"] if r["name"] == "emod_sigma0.01_perturbed")
    assert abs(t1["axes"]["roll"]["c2"] - 14.0219) < 0.03
    figs = sorted(p.name for p in out.glob("fig*.png"))
    assert len(figs) == 19, figs
    assert [f[:5] for f in figs] == [f"fig{i:02d}" for i in range(1, 20)]
    assert (out / "supp01_theta_hat_nogyro.png").exists()
    # stderr is a pipe here, not a terminal: no progress bar, no carriage returns in a log
    assert "\r" not in proc.stderr and "100%" not in proc.stderr
    assert (out / "tables.md").read_text().startswith("# Reproduced tables")
