"""The wheel as a user installs it: built from the checkout, installed into a fresh venv,
run from a directory outside the checkout (the bundled configs must come with it)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.slow


def sh(*args: str | Path, cwd: Path, timeout: float = 900) -> subprocess.CompletedProcess[str]:
    p = subprocess.run(
        [str(a) for a in args], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )
    assert p.returncode == 0, (args, p.stdout[-2000:], p.stderr[-2000:])
    return p


def test_the_built_wheel_runs_outside_the_checkout(tmp_path: Path) -> None:
    dist = tmp_path / "dist"
    sh(sys.executable, "-m", "build", "--wheel", "--outdir", dist, REPO, cwd=tmp_path)
    wheel = next(dist.glob("quadmrac-*.whl"))
    venv = tmp_path / "venv"
    sh(sys.executable, "-m", "venv", venv, cwd=tmp_path)
    sh(venv / "bin" / "python", "-m", "pip", "install", "-q", wheel, cwd=tmp_path)
    work = tmp_path / "elsewhere"
    work.mkdir()
    q = venv / "bin" / "quadmrac"
    assert sh(q, "--version", cwd=work).stdout.startswith("quadmrac ")
    sh(q, "demo", "--duration", "5", "--out", "o", "-q", cwd=work)
    s = json.loads((work / "o" / "summary.json").read_text())
    assert s["error"] is None and s["samples"] > 1000
    sh(q, "reproduce", "--no-figures", "--out", "r", "-q", cwd=work)
    doc = json.loads((work / "r" / "tables.json").read_text())
    assert len(doc["runs"]) >= 15
    # The bundled configs are the package's copy, not a checkout's.
    where = sh(
        venv / "bin" / "python",
        "-c",
        "from quadmrac_offboard.common.config import bundled_dir; print(bundled_dir())",
        cwd=work,
    ).stdout.strip()
    assert "site-packages" in where and (Path(where) / "demo.toml").is_file()
