"""`quadmrac reproduce`: every run of PAPER.md §5, its tables and its figures.

The run list is the paper's (plus three runs it does not have, marked ``extra``). All runs
share configs/paper.toml; a run only changes the update law, σ and whether it is perturbed.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.control.layout import AXES
from quadmrac_offboard.experiments.calibrate import TABLE1
from quadmrac_offboard.experiments.simulate import RunResult, simulate


@dataclass(frozen=True)
class PaperRun:
    name: str
    law: str
    sigma: float
    perturbed: bool
    figures: tuple[str, ...] = ()  # figure groups this run feeds
    extra: bool = False  # not in the paper
    table: str = ""


RUNS: tuple[PaperRun, ...] = (
    PaperRun("emod_sigma0.1_clean", "emod", 0.1, False, ("fig01-05",)),
    PaperRun("emod_sigma0.1_perturbed", "emod", 0.1, True, ("fig06-11",)),
    PaperRun("emod_sigma0.001_perturbed", "emod", 0.001, True, ("fig12",)),
    PaperRun("emod_sigma0.3_perturbed", "emod", 0.3, True, ("fig13",)),
    PaperRun("emod_sigma0.01_perturbed", "emod", 0.01, True, table="Table 1"),
    PaperRun("emod_sigma0.001_perturbed_t2", "emod", 0.001, True, table="Table 2"),
    PaperRun("emod_sigma0.0001_perturbed", "emod", 0.0001, True, table="Table 3"),
    PaperRun(
        "smooth_deadzone_perturbed", "smooth_deadzone", 0.0, True, ("fig14-19",), table="Table 4"
    ),
    PaperRun("sigma_sigma0.01_perturbed", "sigma", 0.01, True, table="Table 5"),
    PaperRun("sigma_sigma0.001_perturbed", "sigma", 0.001, True, table="Table 5"),
    PaperRun("sigma_sigma0.0001_perturbed", "sigma", 0.0001, True, table="Table 5"),
    PaperRun("mrac_perturbed", "mrac", 0.0, True, extra=True),
    PaperRun("projection_perturbed", "projection", 0.0, True, extra=True),
    PaperRun("deadzone_perturbed", "deadzone", 0.0, True, extra=True),
    PaperRun("emod_sigma0.1_clean_nogyro", "emod", 0.1, False, ("supp01",), extra=True),
)


def exciting(cfg: ExperimentConfig) -> ExperimentConfig:
    """Fig. 1's run with commands that excite every regressor Φi (products of two rates):
    sines of incommensurate periods on all three axes, Θ̂(0) off the ideal on every axis,
    on the matched decentralized plant (18)-(20), for which Θ is the true value."""
    return cfg.replace(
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


def run_config(base: ExperimentConfig, run: PaperRun) -> ExperimentConfig:
    """The base config with this run's law, σ and perturbation switch applied."""
    cfg = base.replace(mrac__law=run.law, mrac__sigma=run.sigma)
    if not run.perturbed:
        cfg = cfg.replace(
            perturbation__angle_std=0.0,
            perturbation__rate_std=0.0,
            sensor__angle_std_rad=0.0,
            sensor__rate_std_rad_s=0.0,
            sensor__z_std_m=0.0,
            sensor__vz_std_mps=0.0,
        )
    if run.name.endswith("_nogyro"):
        # Fig. 1's run without the gyroscopic term (which the MRAC does not model)
        cfg = cfg.replace(plant__gyroscopic=False)
    return cfg


@dataclass
class Reproduction:
    results: dict[str, RunResult] = field(default_factory=dict)
    wall_s: float = 0.0


def run_all(base: ExperimentConfig, progress: Callable[[str], None] | None = None) -> Reproduction:
    rep = Reproduction()
    t0 = time.perf_counter()
    for run in RUNS:
        if progress:
            progress(run.name)
        rep.results[run.name] = simulate(run_config(base, run), record=True)
    rep.wall_s = time.perf_counter() - t0
    return rep


def tables_json(base: ExperimentConfig, rep: Reproduction, wall_s: float) -> dict[str, Any]:
    """The tables.json document (keys fixed by DESIGN.md, plus context)."""
    runs = []
    zeta_max = base.perturbation.zeta_max
    for run in RUNS:
        r = rep.results[run.name]
        axes: dict[str, Any] = {}
        for name in AXES:
            a = r.metrics.axes[name]
            b = r.bounds.get(name)
            axes[name] = {
                "e_norm_discrete": a.e_norm_discrete,
                "e_l2": a.e_l2,
                "e_rms": a.e_rms,
                "e_sup": a.e_sup,
                "theta_err_norm_discrete": a.theta_err_norm_discrete,
                "theta_err_l2": a.theta_err_l2,
                "theta_err_sup": a.theta_err_sup,
                "c1": b.c1 if b else None,
                "c2": b.c2 if b else None,
                "c2_as_printed": b.c2_as_printed if b else None,
                "theta_hat_final": a.theta_hat_final,
                "theta_ideal": a.theta_ideal,
            }
        runs.append(
            {
                "name": run.name,
                "law": run.law,
                "sigma": run.sigma,
                "perturbed": run.perturbed,
                "paper_table": run.table or None,
                "extra": run.extra,
                "diverged": r.metrics.diverged,
                "axes": axes,
            }
        )
    return {
        "dt_s": base.run.dt_s,
        "sample_period_s": base.metrics.sample_period_s,
        "zeta_max": zeta_max,
        "wall_s": wall_s,
        "paper_table1": TABLE1,
        "runs": runs,
    }


def _f(v: float | None, nd: int = 4) -> str:
    return "n/a" if v is None else f"{v:.{nd}f}"


def tables_markdown(doc: dict[str, Any]) -> str:
    """Tables 1-5 in the paper's layout, then every run's full metrics."""
    by_name = {r["name"]: r for r in doc["runs"]}
    out = [
        "# Reproduced tables",
        "",
        f"Norms of the sampled signals, sample period {doc['sample_period_s']} s; "
        f"physics/control step {doc['dt_s']} s; ζmax = {doc['zeta_max']}. "
        "‖e‖ is the discrete 2-norm of the sampled error (norm(e(:))).",
        "",
    ]
    for tname, rname in (
        ("Table 1 (e-mod, σ = 0.01)", "emod_sigma0.01_perturbed"),
        ("Table 2 (e-mod, σ = 0.001)", "emod_sigma0.001_perturbed_t2"),
        ("Table 3 (e-mod, σ = 0.0001)", "emod_sigma0.0001_perturbed"),
    ):
        r = by_name[rname]
        out += [
            f"## {tname}",
            "",
            "| axis | ‖e‖ | c1 | ‖Θ̃‖ | c2 | c2 as printed |",
            "|---|---|---|---|---|---|",
        ]
        for ax in AXES:
            a = r["axes"][ax]
            out.append(
                f"| {ax} | {_f(a['e_norm_discrete'])} | {_f(a['c1'])} | "
                f"{_f(a['theta_err_norm_discrete'])} | {_f(a['c2'])} | {_f(a['c2_as_printed'])} |"
            )
        if rname == "emod_sigma0.01_perturbed":
            out += [
                "",
                "Paper (Table 1): "
                + ", ".join(
                    f"{ax} ‖e‖ {v['e']}, ‖Θ̃‖ {v['theta']}" for ax, v in doc["paper_table1"].items()
                ),
            ]
        out.append("")
    r = by_name["smooth_deadzone_perturbed"]
    out += ["## Table 4 (smooth dead-zone, δ = 0.9, e0 = 0.01)", "", "| axis | ‖e‖ |", "|---|---|"]
    out += [f"| {ax} | {_f(r['axes'][ax]['e_norm_discrete'])} |" for ax in AXES]
    out += [
        "",
        "## Table 5 (σ-modification)",
        "",
        "| σ | roll ‖e‖ | pitch ‖e‖ | yaw ‖e‖ |",
        "|---|---|---|---|",
    ]
    for rname in (
        "sigma_sigma0.01_perturbed",
        "sigma_sigma0.001_perturbed",
        "sigma_sigma0.0001_perturbed",
    ):
        r = by_name[rname]
        out.append(
            f"| {r['sigma']} | "
            + " | ".join(_f(r["axes"][ax]["e_norm_discrete"]) for ax in AXES)
            + " |"
        )
    out += [
        "",
        "## Every run",
        "",
        "| run | axis | ‖e‖ | e L2 | e RMS | e sup | ‖Θ̃‖ | Θ̃ L2 | Θ̃ sup | c1 | c2 | Θ̂ final | Θ |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in doc["runs"]:
        label = r["name"] + (" (extra)" if r["extra"] else "")
        for ax in AXES:
            a = r["axes"][ax]
            out.append(
                f"| {label} | {ax} | {_f(a['e_norm_discrete'], 3)} | {_f(a['e_l2'], 3)} | "
                f"{_f(a['e_rms'], 4)} | {_f(a['e_sup'], 3)} | "
                f"{_f(a['theta_err_norm_discrete'], 3)} | {_f(a['theta_err_l2'], 3)} | "
                f"{_f(a['theta_err_sup'], 3)} | {_f(a['c1'], 3)} | {_f(a['c2'], 3)} | "
                f"{_f(a['theta_hat_final'], 4)} | {_f(a['theta_ideal'], 4)} |"
            )
    return "\n".join(out) + "\n"


def write_outputs(
    base: ExperimentConfig, rep: Reproduction, out: Path, wall_s: float
) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    doc = tables_json(base, rep, wall_s)
    (out / "tables.json").write_text(json.dumps(doc, indent=2))
    (out / "tables.md").write_text(tables_markdown(doc))
    return doc
