"""``quadmrac faults report --out DIR``: the fault matrix, profiles x update laws, as a sweep.

The matrix is the sweep spec ``configs/sweeps/faults_report.toml`` (rows: every bundled
profile, a sweep of independent loss in both directions and a sweep of angle-noise
level; columns: e-mod, σ-mod, smooth dead-zone, projection, plain MRAC and the
non-adaptive baseline, and the leak-free laws at Γ/5), with ``--laws`` and ``--duration``
put in. It runs on the sweep machinery (quadmrac_offboard/sweep/): every cell one flight
on the virtual clock (:mod:`quadmrac_offboard.faults.virtual_flight`: the real vehicle
logic, session, codec and fault pipelines, reproducible from the config, the profile and
its seed), in this process (``--jobs 1``), on a local Dask cluster of ``--jobs`` workers,
or on an existing one (``--scheduler tcp://HOST:PORT``); its rows are kept in DIR/sweep
(a Parquet dataset: an interrupted report resumes there). Written from the rows:
faults.json, faults.md and plots of how tracking and Θ̂ degrade and where each law breaks.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadmrac_offboard.common.config import ExperimentConfig, bundled_config_path, load_config
from quadmrac_offboard.common.errors import QuadmracError
from quadmrac_offboard.common.fault_profile import FaultProfile, profile_from_table
from quadmrac_offboard.control.layout import AXES

LOG = logging.getLogger(__name__)
SPEC = "faults_report.toml"  # configs/sweeps/
LAWS = ("emod", "sigma", "smooth_deadzone", "projection", "mrac", "none")
# The laws without leakage diverge at 250 Hz with the paper's Γ ≈ 9500 even without a
# fault (explicit Euler on a stiff adaptive loop; they are fine at the paper's 5 kHz), so
# they are also run at Γ/5, where they are stable, to show how faults degrade them.
VARIANTS = ("mrac@0.2", "smooth_deadzone@0.2")
LAW_LABELS = {
    "emod": "e-mod",
    "sigma": "σ-mod",
    "smooth_deadzone": "smooth dead-zone",
    "projection": "projection",
    "mrac": "plain MRAC",
    "none": "non-adaptive",
    "mrac@0.2": "plain MRAC Γ/5",
    "smooth_deadzone@0.2": "smooth dead-zone Γ/5",
}
# Tries per command (arm, mode) in the report's flights (the spec's fixed value; see there).
REPORT_COMMAND_RETRIES = 30
BREAK_E_RMS = 0.1  # rad: tracking no better than not moving (the commands are ±0.1 rad)
LAW_AXIS = "tag.law,mrac.law,mrac.gamma*"


@dataclass(frozen=True)
class Cell:
    row: str  # profile name or sweep point
    group: str  # "profile", "loss", "noise"
    level: float
    law: str
    profile: FaultProfile


def law_config(base: ExperimentConfig, law: str) -> ExperimentConfig:
    """The base config with the update law ``law`` ("name" or "name@gamma_scale")."""
    name, _, scale = law.partition("@")
    cfg = base.replace(mrac__law=name, offboard__command_retries=REPORT_COMMAND_RETRIES)
    if scale:
        cfg = cfg.replace(mrac__gamma=[g * float(scale) for g in cfg.mrac.gamma])
    return cfg


def loss_profile(p: float, seed: int = 101) -> FaultProfile:
    return profile_from_table(
        {"seed": seed, "link": {"loss": p}}, "<loss sweep>", f"loss {100 * p:g} %"
    )


def noise_profile(std: float, seed: int = 201) -> FaultProfile:
    faults = [{"kind": "noise", "channels": ["phi", "theta", "psi"], "std": std}] if std else []
    return profile_from_table(
        {"seed": seed, "sensor": {"faults": faults}}, "<noise sweep>", f"noise {std:g} rad"
    )


def row_name(group: str, level: float, profile: str) -> str:
    """A matrix row's name: the profile's, or the sweep level's."""
    if group == "loss":
        return f"loss {100 * level:g} %"
    if group == "noise":
        return f"noise {level:g} rad"
    return profile


def result_of(row: dict[str, Any], law: str, group: str, level: float, seed: int) -> dict[str, Any]:
    """One sweep row (quadmrac_offboard/sweep/runners.py: virtual_run) as a matrix cell."""
    axes = {
        ax: {
            "e_rms": row[f"{ax}_e_rms"],
            "true_e_rms": row[f"{ax}_true_e_rms"],
            "theta_err_max": row[f"{ax}_theta_err_max"],
            "theta_hat_final": row[f"{ax}_theta_hat_final"],
            "c2": row[f"{ax}_c2"],
        }
        for ax in AXES
    }
    true_mean = row["true_e_rms"]
    failed = bool(row["failed"])
    return {
        "row": row_name(group, level, str(row.get("faults.profile") or "")),
        "group": group,
        "level": level,
        "law": law,
        "seed": seed,
        "axes": axes,
        "e_rms_mean": row["e_rms"],
        "true_e_rms_mean": true_mean,
        "theta_err_max": row["theta_err_max"],
        "outside_c2": any(axes[ax]["theta_err_max"] > axes[ax]["c2"] for ax in AXES),
        "failed": failed,
        "broken": failed or not true_mean < BREAK_E_RMS,
        "error": row["error"] or None,
        "failsafes": row["failsafes"],
        "link_losses": row["link_losses"],
        "recoveries": row["recoveries"],
        "samples": row["samples"],
        "wall_s": row.get("wall_s", float("nan")),
    }


def run_cell(args: tuple[Cell, str, float]) -> dict[str, Any]:
    """One cell flown alone (what the sweep does for each of its runs)."""
    from quadmrac_offboard.sweep.chunks import RunTask
    from quadmrac_offboard.sweep.runners import virtual_run
    from quadmrac_offboard.sweep.uncertainty import Uncertainty

    cell, cfg_path, duration = args
    cfg = law_config(load_config(cfg_path), cell.law).replace(run__duration_s=duration)
    t0 = time.perf_counter()
    row = virtual_run(RunTask(0, 0, cfg.run.seed, 0, cfg, Uncertainty(), cell.profile))
    row["wall_s"] = time.perf_counter() - t0
    res = result_of(row, cell.law, cell.group, cell.level, cell.profile.seed)
    res["row"] = cell.row
    return res


def breaking_points(results: list[dict[str, Any]], group: str) -> dict[str, float | None]:
    """Per law, the smallest sweep level at which the flight breaks (None: never)."""
    out: dict[str, float | None] = {}
    for law in dict.fromkeys(r["law"] for r in results):  # in the laws' order: stable JSON
        lv = sorted(
            r["level"] for r in results if r["group"] == group and r["law"] == law and r["broken"]
        )
        out[law] = lv[0] if lv else None
    return out


def _table(doc: dict[str, Any], cell: Any) -> list[str]:
    laws = doc["laws"]
    by = {(r["row"], r["law"]): r for r in doc["results"]}
    rows: list[str] = []
    for r in doc["results"]:
        if r["row"] not in rows:
            rows.append(r["row"])
    lines = ["| row | " + " | ".join(LAW_LABELS[law] for law in laws) + " |"]
    lines.append("|---|" + "---|" * len(laws))
    for row in rows:
        vals = [by.get((row, law)) for law in laws]
        lines.append(f"| {row} | " + " | ".join("" if v is None else cell(v) for v in vals) + " |")
    return lines


def _tracking_cell(c: dict[str, Any]) -> str:
    if c["samples"] == 0:
        return "no flight ✗"
    mark = (" ✗" if c["broken"] else "") + (" †" if c["outside_c2"] else "")
    return f"{c['true_e_rms_mean']:.4f}{mark}"


def markdown(doc: dict[str, Any]) -> str:
    laws = doc["laws"]
    res = doc["results"]
    lines = [
        "# Fault matrix",
        "",
        f"`quadmrac faults report`: {doc['duration_s']:g} s flights of `{doc['config']}` on the "
        f"virtual clock, {len(res)} runs in {doc['wall_s']:.0f} s.",
        "",
        "## True tracking error",
        "",
        "Mean over roll, pitch, yaw of the rms of (true attitude − reference model), rad: the "
        "error a sensor fault hides from the controller's own e. ✗ broken (the flight failed "
        f"or diverged, or this error ≥ {BREAK_E_RMS:g} rad: no better than not moving); "
        "† ‖Θ̂ − Θ‖ left Theorem 1's c2 ball at some sample; 'no flight': the controller "
        "could not arm and enter OFFBOARD.",
        "",
        *_table(doc, _tracking_cell),
        "",
        "## Where each law breaks",
        "",
        "| law | loss rate (each way) | angle noise (rad) |",
        "|---|---|---|",
    ]
    for law in laws:
        lo, no = doc["breaks"]["loss"].get(law), doc["breaks"]["noise"].get(law)
        lines.append(
            f"| {LAW_LABELS[law]} | {'—' if lo is None else f'{100 * lo:g} %'} | "
            f"{'—' if no is None else f'{no:g}'} |"
        )
    lines += ["", "## The controller's own error e (measured − reference model), rms, rad", ""]
    lines += _table(doc, lambda c: "" if c["samples"] == 0 else f"{c['e_rms_mean']:.4f}")
    lines += ["", "## Largest |Θ̂ − Θ| over the flight (any axis)", ""]
    lines += _table(doc, lambda c: "" if c["samples"] == 0 else f"{c['theta_err_max']:.3g}")
    if doc.get("airframes"):
        from quadmrac_offboard.faults.airframe_report import markdown_lines

        lines += ["", *markdown_lines(doc["airframes"])]
    failed = [r for r in res if r["failed"]]
    if failed:
        lines += ["", "## Failed runs", ""]
        lines += [
            f"- {r['row']} / {LAW_LABELS[r['law']]}: {r['error'] or 'diverged'}" for r in failed
        ]
    return "\n".join(lines) + "\n"


def plots(doc: dict[str, Any], out: Path, fmt: str = "png", dpi: float = 150) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from quadmrac_offboard.offboard.plots import _save

    res, laws = doc["results"], doc["laws"]
    files: list[Path] = []
    for group, xlabel, scale in (
        ("loss", "datagram loss rate, each direction (%)", 100.0),
        ("noise", "angle noise std (rad)", 1.0),
    ):
        fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
        for law in laws:
            pts = sorted(
                (r["level"], r["true_e_rms_mean"], r["theta_err_max"], r["broken"])
                for r in res
                if r["group"] == group and r["law"] == law and r["samples"] > 0
            )
            x = np.array([p[0] for p in pts]) * scale
            (line,) = ax[0].plot(x, [p[1] for p in pts], marker="o", label=LAW_LABELS[law])
            ax[1].plot(x, [p[2] for p in pts], marker="o", color=line.get_color())
            bx = [x[i] for i, p in enumerate(pts) if p[3]]
            by_ = [p[1] for p in pts if p[3]]
            ax[0].scatter(bx, by_, marker="x", s=80, color="k", zorder=5)
        ax[0].axhline(BREAK_E_RMS, color="k", lw=0.8, ls=":", label="broken above")
        ax[0].set_yscale("log")
        ax[0].set_xlabel(xlabel)
        ax[0].set_ylabel("true tracking error, rms, mean of axes (rad)")
        ax[0].set_title(f"tracking against {group} (× broken)")
        ax[1].set_yscale("log")
        ax[1].set_xlabel(xlabel)
        ax[1].set_ylabel(r"largest $|\hat\Theta - \Theta|$ over the flight")
        ax[1].set_title(f"adaptation against {group}")
        handles, labels = ax[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncol=5, fontsize=8)
        fig.tight_layout(rect=(0, 0.12, 1, 1))
        path = out / f"faults_{group}.{fmt}"
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        files.append(path)
    # Profiles x laws: e_rms relative to the same law's clean flight.
    prof_rows = [r["row"] for r in res if r["group"] == "profile" and r["law"] == laws[0]]
    by = {(r["row"], r["law"]): r for r in res}
    mat = np.array(
        [
            [
                by[(row, law)]["true_e_rms_mean"] / max(by[("clean", law)]["true_e_rms_mean"], 1e-9)
                if ("clean", law) in by
                else np.nan
                for law in laws
            ]
            for row in prof_rows
        ]
    )
    fig, ax = plt.subplots(figsize=(9, 0.42 * len(prof_rows) + 1.8))
    im = ax.imshow(np.log10(np.clip(mat, 1e-3, None)), cmap="magma_r", aspect="auto", vmin=0)
    ax.set_xticks(range(len(laws)), [LAW_LABELS[law] for law in laws], rotation=20)
    ax.set_yticks(range(len(prof_rows)), prof_rows)
    for i in range(len(prof_rows)):
        for j in range(len(laws)):
            c = by[(prof_rows[i], laws[j])]
            txt = f"{mat[i, j]:.1f}" + ("✗" if c["broken"] else "")
            ax.text(
                j,
                i,
                txt,
                ha="center",
                va="center",
                fontsize=7,
                color="w" if mat[i, j] > 30 else "k",
            )
    fig.colorbar(im, ax=ax, label="log10(true error / the law's clean true error)")
    ax.set_title("tracking under each profile, relative to the same law without faults")
    files.append(_save(fig, out / f"faults_profiles.{fmt}", dpi))
    return files


def report_spec(cfg_path: str | Path, laws: tuple[str, ...], duration_s: float) -> Any:
    """configs/sweeps/faults_report.toml on ``cfg_path``, with these laws and flights."""
    from quadmrac_offboard.sweep.fields import parse_field
    from quadmrac_offboard.sweep.spec import GridAxis, load_spec

    spec = load_spec(bundled_config_path("sweeps") / SPEC)
    steps = []
    for law in laws:
        name, _, scale = law.partition("@")
        steps.append((law, name, float(scale) if scale else 1.0))
    duration = parse_field("run.duration_s", spec.path, "fixed")
    blocks = []
    for b in spec.blocks:
        grid = tuple(
            GridAxis(ax.fields, tuple(steps))
            if ",".join(f.text for f in ax.fields) == LAW_AXIS
            else ax
            for ax in b.grid
        )
        fixed = tuple((f, v) for f, v in b.fixed if f.text != duration.text) + (
            (duration, float(duration_s)),
        )
        blocks.append(dataclasses.replace(b, grid=grid, fixed=fixed))
    return dataclasses.replace(
        spec,
        blocks=tuple(blocks),
        config_path=Path(cfg_path),
        settings=dataclasses.replace(spec.settings, config=str(cfg_path)),
    )


def _engine(args: argparse.Namespace) -> str:
    """Where the flights run: --scheduler, else this process (--jobs 1) or a local cluster
    (this process when Dask is not installed)."""
    scheduler = getattr(args, "scheduler", None)
    if scheduler:
        return str(scheduler)
    if args.jobs <= 1:
        return "none"
    from quadmrac_offboard.sweep.engine import dask_installed

    if not dask_installed():
        LOG.warning("dask[distributed] is not installed: the flights run in this process")
        return "none"
    return "local"


def run_report(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from quadmrac_offboard.sweep.engine import run_plan
    from quadmrac_offboard.sweep.plan import make_plan

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = str(Path(args.config) if args.config else bundled_config_path("fault_matrix.toml"))
    show = getattr(args, "progress", False)
    base = load_config(cfg_path)  # a bad config fails here, naming its field
    laws = tuple(args.laws.split(",")) if args.laws else LAWS + VARIANTS
    for law in laws:
        if law not in LAW_LABELS:
            known = ", ".join(LAW_LABELS)
            raise QuadmracError(f"faults report --laws: unknown law {law!r} (known: {known})")
    plan = make_plan(report_spec(cfg_path, laws, args.duration))
    t0 = time.perf_counter()
    with tqdm(
        total=plan.n_runs, desc="faults report", unit="run", file=sys.stderr, disable=not show
    ) as bar:

        def progress(done: int, total: int) -> None:
            bar.n = done
            bar.refresh()

        def on_chunk(res: Any, _client: Any) -> None:
            p = plan.points[res.rows[0]["point"]]
            bar.set_postfix_str(
                f"{p.values.get('faults.profile') or p.block} / {p.values['tag.law']}"
            )

        run_plan(
            plan,
            out / "sweep",
            scheduler=_engine(args),
            workers=max(1, args.jobs),
            progress=progress,
            on_chunk=on_chunk,
            restart=True,  # another matrix (laws, duration, config) starts over there
        )
    done = _results(plan, out / "sweep")
    airframes: list[dict[str, Any]] = []
    n_air = getattr(args, "airframe_seeds", 0)
    if n_air:
        from quadmrac_offboard.faults.airframe_report import airframe_rows

        with tqdm(desc="airframes", unit="flight", file=sys.stderr, disable=not show) as bar:

            def tick(done_n: int, total: int) -> None:
                bar.total = total
                bar.n = done_n
                bar.refresh()

            airframes = airframe_rows(n_air, max(1, args.jobs), tick)
    doc: dict[str, Any] = {
        "config": Path(cfg_path).name,
        "duration_s": args.duration,
        "laws": list(laws),
        "sigma": base.mrac.sigma,
        "leakage": base.mrac.leakage,
        "break_e_rms": BREAK_E_RMS,
        "wall_s": time.perf_counter() - t0,
        "breaks": {"loss": breaking_points(done, "loss"), "noise": breaking_points(done, "noise")},
        "results": done,
        "airframes": airframes,
    }
    (out / "faults.json").write_text(json.dumps(doc, indent=2) + "\n")
    md = markdown(doc)
    (out / "faults.md").write_text(md)
    figs = plots(doc, out, getattr(args, "format", "png"), getattr(args, "dpi", 150))
    if airframes:
        from quadmrac_offboard.faults.airframe_report import plot as airframe_plot

        p = airframe_plot(airframes, out, getattr(args, "format", "png"), getattr(args, "dpi", 150))
        figs += [p] if p is not None else []
    print(md.split("## The controller's own")[0])
    if airframes:
        from quadmrac_offboard.faults.airframe_report import markdown_lines

        print("\n".join(markdown_lines(airframes)) + "\n")
    print(
        f"wrote {out / 'faults.json'}, {out / 'faults.md'} and {len(figs)} plots "
        f"({doc['wall_s']:.0f} s); the runs in {out / 'sweep'}"
    )
    return 0


def _results(plan: Any, sweep_dir: Path) -> list[dict[str, Any]]:
    """The matrix's cells from the sweep's rows, in the spec's order."""
    from quadmrac_offboard.sweep.storage import read_results, run_walls

    rows = read_results(sweep_dir, complete=True).to_pylist()
    walls = run_walls(sweep_dir)
    out = []
    for row in rows:
        p = plan.points[row["point"]]
        row["wall_s"] = walls.get(row["run"], float("nan"))
        level = float(p.values.get("tag.level", 0.0))
        assert p.profile is not None
        out.append(result_of(row, str(p.values["tag.law"]), p.block, level, p.profile.seed))
    return out
