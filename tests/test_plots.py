"""The demo's figures: drawn by two forked workers or one after the other, the same files."""

from __future__ import annotations

import multiprocessing
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from quadmrac_offboard.offboard import plots


def _trace(n: int = 400) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(3)
    t = np.arange(n) * 0.004
    tr = {"t_s": t, "z": 1.0 - np.exp(-t), "r_z": np.ones(n)}
    for a, (col, _) in plots.ANGLES.items():
        tr[col] = 0.1 * np.sin(t) + 0.01 * rng.standard_normal(n)
        tr[f"true_{col}"] = 0.1 * np.sin(t)
        tr[f"xm_{a}"] = 0.1 * np.sin(t - 0.05)
        tr[f"r_{a}"] = 0.1 * np.sign(np.sin(t))
        tr[f"e_norm_{a}"] = np.abs(rng.standard_normal(n)) * 0.01
        tr[f"theta_hat_{a}"] = 0.05 * (1 - np.exp(-t))
    for c in ("u_f", "u_tx", "u_ty", "u_tz"):
        tr[c] = rng.standard_normal(n)
    return tr


def _jobs(out: Path) -> list[plots.Job]:
    tr = _trace()
    summary = {"axes": {a: {"c1": 0.2, "c2": 0.1, "theta_ideal": 0.05} for a in plots.AXES}}
    figures = (
        plots._tracking_figure,
        plots._errors_figure,
        plots._theta_hat_of_flight,
        plots._outputs_figure,
    )
    return [(f, tr, out / f"{f.__name__}.png", summary, 60.0) for f in figures]


_FORKED = """
import concurrent.futures, sys
from pathlib import Path
from tests import test_plots as t
from quadmrac_offboard.offboard import plots
pools = []

class Pool(concurrent.futures.ProcessPoolExecutor):
    def map(self, *a, **k):
        pools.append(1)
        return super().map(*a, **k)

concurrent.futures.ProcessPoolExecutor = Pool
files = plots._render(t._jobs(Path(sys.argv[1])))
assert pools == [1] and len(files) == 4, (pools, files)
"""


def test_forked_and_sequential_figures_are_the_same_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Forked in a fresh interpreter (single-threaded, as the CLI is: pytest's own process
    may have threads, and then nothing forks), one after the other here."""
    import matplotlib

    matplotlib.use("Agg")
    forked, here = tmp_path / "forked", tmp_path / "here"
    forked.mkdir()
    here.mkdir()
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run(
        [sys.executable, "-c", _FORKED, str(forked)],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    monkeypatch.setattr(multiprocessing, "get_all_start_methods", lambda: ["spawn"])
    b = plots._render(_jobs(here))
    assert len(b) == 4
    for q in b:
        p = forked / q.name
        assert q.parent == here and p.read_bytes() == q.read_bytes() and p.stat().st_size > 1000
