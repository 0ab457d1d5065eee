"""Heat maps of a sweep: a metric over two of its axes, median and worst over the runs of
each cell (the seeds, and any axis not drawn), one panel per value of a third axis.

A diverged run (state non-finite; a virtual flight that crashed or never flew; with
``broken_above``, a true tracking error at least that) counts as infinitely bad: a cell's
worst is "diverged" when any of its runs diverged, its median when half or more did; such
cells are drawn black with a ✗ and the count. Axes with many distinct values (a Latin
hypercube's) are cut into quantile bins. Colours are on a log scale shared by every panel
of a figure.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from quadmrac_offboard.common.errors import QuadmracError
from quadmrac_offboard.sweep.storage import read_manifest, read_results

DEFAULT_METRICS = ("true_e_rms", "theta_hat_peak")
LABELS = {
    "true_e_rms": "true tracking error, rms, mean of axes (rad)",
    "e_rms": "tracking error e (measured), rms, mean of axes",
    "theta_hat_peak": r"peak $|\hat\Theta|$ over the run, largest axis",
    "theta_err_max": r"largest $|\hat\Theta - \Theta|$",
}
MAX_CATEGORIES = 12  # more distinct values than this: quantile bins
N_BINS = 8


def _label(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def _positions(values: list[Any]) -> tuple[np.ndarray, list[str]]:
    """Each run's index along an axis, and the axis's tick labels."""
    distinct = list(dict.fromkeys(values))
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in distinct)
    if numeric and len(distinct) > MAX_CATEGORIES:
        x = np.asarray(values, dtype=float)
        edges = np.unique(np.quantile(x, np.linspace(0, 1, N_BINS + 1)))
        idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
        labels = [f"{0.5 * (edges[i] + edges[i + 1]):.3g}" for i in range(len(edges) - 1)]
        return idx, labels
    if numeric:
        distinct = sorted(distinct)
    where = {v: i for i, v in enumerate(distinct)}
    return np.array([where[v] for v in values]), [_label(v) for v in distinct]


def _grid(
    metric: np.ndarray, bad: np.ndarray, xi: np.ndarray, yi: np.ndarray, nx: int, ny: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(median, worst, diverged count, runs) per cell; inf where diverged decides."""
    med = np.full((ny, nx), np.nan)
    worst = np.full((ny, nx), np.nan)
    nbad = np.zeros((ny, nx), int)
    n = np.zeros((ny, nx), int)
    v = np.where(bad, np.inf, metric)
    for j in range(ny):
        for i in range(nx):
            sel = (xi == i) & (yi == j)
            if not sel.any():
                continue
            cell = v[sel]
            cell = cell[~np.isnan(cell)]
            n[j, i] = int(sel.sum())
            nbad[j, i] = int(bad[sel].sum())
            if cell.size:
                med[j, i] = float(np.median(cell))
                worst[j, i] = float(np.max(cell))
    return med, worst, nbad, n


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_")


def varying_fields(out: str | Path) -> list[str]:
    """The sweep's fields that take more than one value, in the spec's order."""
    man = read_manifest(out)
    t = read_results(out)
    return [c for c in man["fields"] if len(set(t.column(c).to_pylist())) > 1]


def plot_sweep(
    out: str | Path,
    dest: str | Path,
    x: str | None = None,
    y: str | None = None,
    facet: str | None = None,
    metrics: list[str] | None = None,
    fmt: str = "png",
    dpi: float = 150,
    title: str | None = None,
    broken_above: float | None = None,
) -> list[Path]:
    """Heat maps of ``metrics`` over fields ``x`` and ``y`` (one panel per ``facet`` value);
    the images' paths. ``broken_above``: a run whose true tracking error (rad) is at least
    this counts as diverged too (no better than not moving, as the fault report has it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    man = read_manifest(out)
    t = read_results(out)
    if t.num_rows == 0:
        raise QuadmracError(f"{out}: no run finished yet")
    fields = list(man["fields"])
    vary = [c for c in fields if len(set(t.column(c).to_pylist())) > 1]
    for flag, f in (("--x", x), ("--y", y), ("--facet", facet)):
        if f is not None and f not in fields:
            raise QuadmracError(
                f"{flag} {f}: not a field of this sweep (fields: {', '.join(fields)})"
            )
    rest = [c for c in vary if c not in (x, y, facet)]
    x = x or (rest.pop(0) if rest else None)
    y = y or (rest.pop(0) if rest else None)
    if facet is None and rest:
        facet = rest.pop(0)
    if x is None or y is None:
        raise QuadmracError(f"{out}: a heat map needs two axes; this sweep varies {vary or 'none'}")
    metrics = list(metrics or DEFAULT_METRICS)
    for m in metrics:
        if m not in t.column_names:
            raise QuadmracError(f"--metric {m}: no such column (e.g. {', '.join(DEFAULT_METRICS)})")
    xi, xl = _positions(t.column(x).to_pylist())
    yi, yl = _positions(t.column(y).to_pylist())
    if facet is not None:
        fi, fl = _positions(t.column(facet).to_pylist())
    else:
        fi, fl = np.zeros(t.num_rows, int), [""]
    bad = np.asarray(t.column("diverged").to_pylist(), bool)
    if "failed" in t.column_names:
        bad |= np.asarray(t.column("failed").to_pylist(), bool)
    why = "diverged / failed runs"
    if broken_above is not None:
        true = np.asarray([np.nan if v is None else v for v in t.column("true_e_rms").to_pylist()])
        bad |= ~(true < broken_above)
        why = f"diverged runs, or true error ≥ {broken_above:g} rad"
    name = title or man.get("name", "sweep")
    files: list[Path] = []
    for m in metrics:
        vals = np.asarray([np.nan if v is None else v for v in t.column(m).to_pylist()], float)
        cells = []
        for k in range(len(fl)):
            s = fi == k
            cells.append(_grid(vals[s], bad[s], xi[s], yi[s], len(xl), len(yl)))
        finite = np.concatenate(
            [c[s][np.isfinite(c[s]) & (c[s] > 0)].ravel() for c in cells for s in (0, 1)]
        )
        lo = float(finite.min()) if finite.size else 1e-6
        hi = float(finite.max()) if finite.size else 1.0
        if not hi > lo:
            hi = lo * 10
        norm = LogNorm(vmin=lo, vmax=hi)
        nf = len(fl)
        fig, axes = plt.subplots(
            2,
            nf,
            figsize=(1.2 + (0.55 * len(xl) + 1.2) * nf, 2 * (0.42 * len(yl) + 1.4)),
            squeeze=False,
            layout="constrained",
        )
        im = None
        for k in range(nf):
            med, worst, nbad, n = cells[k]
            for row, (stat, grid) in enumerate((("median", med), ("worst", worst))):
                ax = axes[row][k]
                shown = np.where(np.isfinite(grid), np.clip(grid, lo, None), np.nan)
                im = ax.imshow(shown, cmap="viridis", norm=norm, origin="lower", aspect="auto")
                div = np.isinf(grid)
                if div.any():
                    ax.imshow(
                        np.where(div, 1.0, np.nan),
                        cmap="Greys",
                        vmin=0,
                        vmax=1,
                        origin="lower",
                        aspect="auto",
                    )
                small = len(xl) * len(yl) <= 80
                for j in range(len(yl)):
                    for i in range(len(xl)):
                        if n[j, i] == 0:
                            continue
                        if div[j, i]:
                            txt, col = f"✗{nbad[j, i]}/{n[j, i]}", "w"
                        elif small:
                            txt = f"{grid[j, i]:.2g}" + (f"\n✗{nbad[j, i]}" if nbad[j, i] else "")
                            col = "w" if shown[j, i] < math.sqrt(lo * hi) else "k"
                        else:
                            continue
                        ax.text(i, j, txt, ha="center", va="center", fontsize=6.5, color=col)
                ax.set_xticks(range(len(xl)), xl, rotation=45, fontsize=7)
                ax.set_yticks(range(len(yl)), yl, fontsize=7)
                head = f"{facet} = {fl[k]}\n" if facet is not None else ""
                ax.set_title(f"{head}{stat} over {int(np.median(n[n > 0]))} runs/cell", fontsize=8)
                if row == 1:
                    ax.set_xlabel(x, fontsize=8)
                if k == 0:
                    ax.set_ylabel(y, fontsize=8)
        assert im is not None
        fig.colorbar(im, ax=axes, shrink=0.8, label=LABELS.get(m, m))
        fig.suptitle(f"{name}: {m} (black ✗: {why})", fontsize=10)
        path = Path(dest) / f"{_safe(name)}_{_safe(m)}_{_safe(x)}_{_safe(y)}.{fmt}"
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        files.append(path)
    return files
