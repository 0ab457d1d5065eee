"""`quadmrac reproduce`: every run of PAPER.md §5, its tables and its figures.

The run list is the paper's, plus runs it does not have (marked ``extra``): the
no-adaptation baseline (Θ̂ ≡ 0), plain MRAC, projection, the dead-zone laws, the smooth
dead-zone at an e0 where it engages, Fig. 1's run without the gyroscopic term and a sweep
of Jr and κ for it. Every perturbed cell runs :data:`N_SEEDS` independent seeds (the tables
give the seed mean, its sd and the seed-1 value the paper's single run is set against);
the figures show seed 1. All runs share configs/paper.toml (the reading the calibration
chose); the other readings of :mod:`quadmrac_offboard.experiments.calibrate` run the cells
of Tables 1-5 too, as their predictions.
"""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.control.build import controller_for
from quadmrac_offboard.control.layout import AXES
from quadmrac_offboard.control.scoring import AxisMetrics, RunMetrics
from quadmrac_offboard.experiments import calibrate
from quadmrac_offboard.experiments.calibrate import TABLE1
from quadmrac_offboard.experiments.simulate import (
    BATCH_OUTPUT,
    NO_SCALE,
    RunResult,
    simulate_many,
)

N_SEEDS = 16
SEEDS = tuple(range(1, N_SEEDS + 1))
# The smooth dead-zone's e0 where it engages: the roll/pitch angle-noise std of
# configs/paper.toml, so that ‖e‖ (noise-dominated) falls below δ·e0 about 60 % of the
# time on roll and pitch. The paper's e0 = 0.01 lies far below the noise (μ = 1 almost
# always: plain MRAC).
E0_ENGAGED = 0.1
SWEEP = "jr_kappa_sweep"
SWEEP_JR = (0.0, 1e-5, 2e-5, 4e-5, 6e-5, 1e-4, 1.5e-4, 2e-4)
SWEEP_KAPPA = (1.1e-7, 1.65e-7, 2.5e-7, 3.3e-7, 4.4e-7)
SWEEP_SIGMA = (0.1, 0.01)
SWEEP_RECORD_S = 0.05
LATE_S = 5.0  # "settled": Θ̂ over the last 5 s of a run (the last edge is at 40 s)


@dataclass(frozen=True)
class PaperRun:
    name: str
    law: str
    sigma: float
    perturbed: bool
    figures: tuple[str, ...] = ()  # figure groups this run feeds (its seed 1 is traced)
    extra: bool = False  # not in the paper
    table: str = ""
    e0: float | None = None  # dead-zone e0 other than the config's
    reading: str = ""  # a reading other than the config's (calibrate.READINGS)
    traced: bool = False  # seed 1 traced although no figure group is named

    @property
    def cell(self) -> str:
        """The run's name without its reading prefix."""
        return self.name.split("/", 1)[-1]


MAIN_RUNS: tuple[PaperRun, ...] = (
    PaperRun("emod_sigma0.1_clean", "emod", 0.1, False, ("fig01-05",)),
    PaperRun("emod_sigma0.1_perturbed", "emod", 0.1, True, ("fig06-11",)),
    PaperRun("emod_sigma0.001_perturbed", "emod", 0.001, True, ("fig12",)),
    PaperRun("emod_sigma0.3_perturbed", "emod", 0.3, True, ("fig13",)),
    PaperRun("emod_sigma0.01_perturbed", "emod", 0.01, True, ("laws",), table="Table 1"),
    PaperRun("emod_sigma0.001_perturbed_t2", "emod", 0.001, True, table="Table 2"),
    PaperRun("emod_sigma0.0001_perturbed", "emod", 0.0001, True, table="Table 3"),
    PaperRun(
        "smooth_deadzone_perturbed",
        "smooth_deadzone",
        0.0,
        True,
        ("fig14-19", "laws"),
        table="Table 4",
    ),
    PaperRun("sigma_sigma0.01_perturbed", "sigma", 0.01, True, ("laws",), table="Table 5"),
    PaperRun("sigma_sigma0.001_perturbed", "sigma", 0.001, True, table="Table 5"),
    PaperRun("sigma_sigma0.0001_perturbed", "sigma", 0.0001, True, table="Table 5"),
    PaperRun("none_perturbed", "none", 0.0, True, ("laws",), extra=True),
    PaperRun("mrac_perturbed", "mrac", 0.0, True, ("laws",), extra=True),
    PaperRun("projection_perturbed", "projection", 0.0, True, ("laws",), extra=True),
    PaperRun("deadzone_perturbed", "deadzone", 0.0, True, extra=True),
    PaperRun(
        f"smooth_deadzone_e0_{E0_ENGAGED:g}_perturbed",
        "smooth_deadzone",
        0.0,
        True,
        ("fig14-19", "laws"),
        extra=True,
        e0=E0_ENGAGED,
    ),
    PaperRun("emod_sigma0.1_clean_nogyro", "emod", 0.1, False, ("supp01",), extra=True),
    PaperRun(SWEEP, "emod", 0.1, False, ("supp02",), extra=True),
)
BASELINE = "none_perturbed"
TABLE_CELLS = tuple(r for r in MAIN_RUNS if r.table) + (
    next(r for r in MAIN_RUNS if r.name == BASELINE),
)
READING_RUNS: tuple[PaperRun, ...] = tuple(
    dataclasses.replace(r, name=f"{reading}/{r.name}", reading=reading, figures=())
    for reading in calibrate.READING_KINDS
    if reading != calibrate.CHOSEN
    for r in TABLE_CELLS
)
RUNS: tuple[PaperRun, ...] = MAIN_RUNS + READING_RUNS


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


def reading_base(
    base: ExperimentConfig, reading: str
) -> tuple[ExperimentConfig, tuple[float, ...]]:
    """The base config of a reading ("" or the chosen one: ``base`` itself) and its ζ
    axis scale."""
    if not reading or reading == calibrate.CHOSEN:
        return base, NO_SCALE
    return calibrate.apply(base, calibrate.READINGS[reading])


def run_config(base: ExperimentConfig, run: PaperRun) -> ExperimentConfig:
    """The base config with this run's law, σ, e0 and perturbation switch applied."""
    cfg = base.replace(mrac__law=run.law, mrac__sigma=run.sigma)
    if run.e0 is not None:
        cfg = cfg.replace(mrac__deadzone_e0=run.e0)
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


def sweep_configs(base: ExperimentConfig) -> list[tuple[str, ExperimentConfig]]:
    """Fig. 1's run (clean e-mod) over Jr x κ x σ: where Θ̂ converges to Θ, where not."""
    clean = run_config(base, MAIN_RUNS[0]).replace(metrics__record_period_s=SWEEP_RECORD_S)
    return [
        (
            f"{SWEEP}/{jr:g}/{kappa:g}/{sigma:g}",
            clean.replace(plant__rotor_inertia_kgm2=jr, plant__drag_coeff=kappa, mrac__sigma=sigma),
        )
        for sigma in SWEEP_SIGMA
        for jr in SWEEP_JR
        for kappa in SWEEP_KAPPA
    ]


class Results(dict[str, RunResult]):
    """Seed 1 of every run by name (what the figures draw), with every seed's norms
    beside it as ``seeds`` (so figures.paper_figures, which takes this mapping, can show
    the spread)."""

    def __init__(self) -> None:
        super().__init__()
        self.seeds: dict[str, list[RunMetrics]] = {}


@dataclass
class Reproduction:
    results: Results = field(default_factory=Results)  # seed 1 of every run
    seed_list: dict[str, tuple[int, ...]] = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def seeds(self) -> dict[str, list[RunMetrics]]:
        """Every seed's norms of every run."""
        return self.results.seeds


def seeds_of(run: PaperRun) -> tuple[int, ...]:
    # a clean run draws nothing: one seed is every seed
    return SEEDS if run.perturbed else (1,)


def run_all(
    base: ExperimentConfig,
    progress: Callable[[str], None] | None = None,
    runs: Sequence[PaperRun] = RUNS,
) -> Reproduction:
    """Every run over its seeds (in parallel), seed 1 traced where a figure needs it;
    ``progress`` is called once per run."""
    rep = Reproduction()
    t0 = time.perf_counter()
    for run in runs:
        if progress:
            progress(run.name)
        if run.name == SWEEP:
            sweep = sweep_configs(base)
            done = simulate_many([c for _, c in sweep], traced=[True] * len(sweep))
            for (name, _), r in zip(sweep, done, strict=True):
                rep.results[name] = r
            continue
        rbase, zscale = reading_base(base, run.reading)
        cfg = run_config(rbase, run)
        seeds = seeds_of(run)
        # seed 1 traced where a figure draws it, in the same parallel call as the others
        trace = bool(run.figures or run.traced)
        rs = simulate_many(
            [cfg.replace(run__seed=s) for s in seeds],
            [zscale] * len(seeds),
            [trace and s == 1 for s in seeds],
        )
        rep.results[run.name] = rs[seeds.index(1)]
        rep.results.seeds[run.name] = [r.metrics for r in rs]
        rep.seed_list[run.name] = seeds
    rep.wall_s = time.perf_counter() - t0
    return rep


# Per-axis norms that vary with the seed (mean, sd, n, seed 1 in tables.json).
SEED_KEYS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(AxisMetrics) if f.name != "theta_ideal"
)


def _stats(values: list[float]) -> tuple[float, float]:
    v = [x for x in values if math.isfinite(x)]
    if not v:
        return math.nan, math.nan
    return statistics.fmean(v), (statistics.stdev(v) if len(v) > 1 else 0.0)


def _num(x: float) -> float | None:
    return x if math.isfinite(x) else None


def noise_floor(cfg: ExperimentConfig, n_samples: float) -> dict[str, float]:
    """Per axis, what sensor noise alone puts in ‖e‖: its std (angle and rate) times
    sqrt(N) samples. (ζ is not sensor noise: it is in e_true, and in the baseline's ‖e‖.)"""
    s = cfg.sensor
    out = {}
    for i, ax in enumerate(AXES):
        std = math.hypot(s.angle_std_rad * s.angle_axis_scale[i], s.rate_std_rad_s)
        out[ax] = std * math.sqrt(n_samples)
    return out


def axes_doc(rep: Reproduction, run: PaperRun, baseline: str | None) -> dict[str, dict[str, Any]]:
    """tables.json's ``axes`` of a run: every seed-varying norm as the seed mean with its
    ``_sd``, ``_n`` and ``_seed1``; the bounds; the noise floor; the baseline's ‖e‖."""
    r1 = rep.results[run.name]
    ms = rep.seeds[run.name]
    seeds = rep.seed_list[run.name]
    base_ms = rep.seeds.get(baseline) if baseline else None
    n_samples = ms[0].t_end_s / ms[0].sample_period_s
    floor = noise_floor(r1.cfg, n_samples)
    ctrl = controller_for(r1.cfg, BATCH_OUTPUT)
    wn2 = r1.cfg.reference.omega_n_sq
    out: dict[str, dict[str, Any]] = {}
    for i, ax in enumerate(AXES):
        a: dict[str, Any] = {}
        for k in SEED_KEYS:
            vals = [float(getattr(m.axes[ax], k)) for m in ms]
            mean, sd = _stats(vals)
            a[k] = _num(mean)
            a[f"{k}_sd"] = _num(sd)
            a[f"{k}_n"] = len(vals)
            a[f"{k}_seed1"] = _num(vals[seeds.index(1)]) if 1 in seeds else None
        b = r1.bounds.get(ax)
        a["c1"] = b.c1 if b else None
        a["c2"] = b.c2 if b else None
        a["c2_as_printed"] = b.c2_as_printed if b else None
        a["theta_ideal"] = ms[0].axes[ax].theta_ideal
        a["noise_floor"] = floor[ax]  # std·sqrt(N); noise_norm_discrete is this draw's
        ua, un = a["u_ad_rms"], a["u_nom_rms"]
        a["u_ad_share"] = ua / un if ua is not None and un else None
        # What the adaptive loop adds to the error dynamics' stiffness ωn² while Φ holds
        # (ė2 = -ωn² e1 - ... - ΛΦΘ̃, Θ̃̇ = ΓΦ pᵀe give -(ωn² + ΛΓΦ²p22) e1), as a
        # share of ωn², with the run's mean Φ²: how much the law can move e at all.
        phi_rms = a["phi_rms"]
        d = ctrl.designs[i]
        gain = abs(d.lam) * r1.cfg.mrac.gamma[i] * abs(float(d.pb[1]))
        a["adaptive_stiffness_ratio"] = (
            gain * phi_rms**2 / wn2 if phi_rms is not None and r1.cfg.mrac.law != "none" else None
        )
        if base_ms is not None and len(base_ms) == len(ms):
            # same seeds, same noise draws: the paired difference isolates the law
            e_b = [m.axes[ax].e_norm_discrete for m in base_ms]
            et_b = [m.axes[ax].e_true_norm_discrete for m in base_ms]
            de = [m.axes[ax].e_norm_discrete - x for m, x in zip(ms, e_b, strict=True)]
            dt = [m.axes[ax].e_true_norm_discrete - x for m, x in zip(ms, et_b, strict=True)]
            a["e_norm_discrete_no_adaptation"] = _num(_stats(e_b)[0])
            a["e_true_norm_discrete_no_adaptation"] = _num(_stats(et_b)[0])
            a["e_minus_no_adaptation"], a["e_minus_no_adaptation_sd"] = map(_num, _stats(de))
            a["e_true_minus_no_adaptation"], a["e_true_minus_no_adaptation_sd"] = map(
                _num, _stats(dt)
            )
        out[ax] = a
    return out


def run_doc(rep: Reproduction, run: PaperRun, baseline: str | None) -> dict[str, Any]:
    r1 = rep.results[run.name]
    return {
        "name": run.name,
        "law": run.law,
        "sigma": run.sigma,
        "perturbed": run.perturbed,
        "paper_table": run.table or None,
        "extra": run.extra,
        "deadzone_e0": r1.cfg.mrac.deadzone_e0,
        "reading": run.reading or calibrate.CHOSEN,
        "seeds": list(rep.seed_list[run.name]),
        "n_seeds": len(rep.seed_list[run.name]),
        "diverged": any(m.diverged for m in rep.seeds[run.name]),
        "axes": axes_doc(rep, run, baseline),
    }


def sweep_summary(rep: Reproduction) -> list[dict[str, Any]]:
    """Per (Jr, κ, σ) of Fig. 1's run: Θ̂ over the last LATE_S s (mean, and its range:
    settled or still moving), its offset from Θ in units of |Θ|, and the RMS of the
    unmodelled gyroscopic term against the modelled coupling ΘΦ (pitch, the true state)."""
    out = []
    for name, r in rep.results.items():
        if not name.startswith(SWEEP + "/"):
            continue
        _, jr, kappa, sigma = name.split("/")
        t = r.col("t_s")
        late = t >= t[-1] - LATE_S
        p = r.cfg.plant
        w = [r.col(f"rotor_w{i}") for i in range(1, 5)]
        wr = -w[0] + w[1] - w[2] + w[3]
        phi_d, psi_d = r.col("true_phi_d"), r.col("true_psi_d")
        gyro = p.rotor_inertia_kgm2 / p.jy_kgm2 * wr * phi_d
        coupling = (p.jz_kgm2 - p.jx_kgm2) / p.jy_kgm2 * phi_d * psi_d
        d: dict[str, Any] = {"jr_kgm2": float(jr), "kappa": float(kappa), "sigma": float(sigma)}
        for ax in AXES:
            th = r.col(f"theta_hat_{ax}")[late]
            ideal = r.metrics.axes[ax].theta_ideal
            d[f"{ax}_theta_late_mean"] = float(np.mean(th))
            d[f"{ax}_theta_late_range"] = float(np.ptp(th))
            d[f"{ax}_offset_rel"] = (
                float((np.mean(th) - ideal) / abs(ideal)) if ideal != 0 else None
            )
        d["gyro_over_coupling_rms_pitch"] = float(
            np.sqrt(np.mean(gyro**2)) / max(np.sqrt(np.mean(coupling**2)), 1e-300)
        )
        out.append(d)
    return out


def tables_json(base: ExperimentConfig, rep: Reproduction, wall_s: float) -> dict[str, Any]:
    """The tables.json document (keys fixed by DESIGN.md, plus context)."""
    main = [r for r in RUNS if r.name in rep.seeds and not r.reading]
    runs = [run_doc(rep, r, BASELINE if r.perturbed else None) for r in main]
    readings = []
    for reading in calibrate.READING_KINDS:
        if reading == calibrate.CHOSEN:
            continue
        rr = [r for r in RUNS if r.reading == reading and r.name in rep.seeds]
        if not rr:
            continue
        cand = calibrate.READINGS[reading]
        readings.append(
            {
                "reading": reading,
                "candidate": dataclasses.asdict(cand),
                "description": cand.short(),
                "runs": [run_doc(rep, r, f"{reading}/{BASELINE}") for r in rr],
            }
        )
    return {
        "dt_s": base.run.dt_s,
        "sample_period_s": base.metrics.sample_period_s,
        "zeta_max": base.perturbation.zeta_max,
        "wall_s": wall_s,
        "paper_table1": TABLE1,
        "reading": {
            "name": calibrate.CHOSEN,
            "candidate": dataclasses.asdict(calibrate.READINGS[calibrate.CHOSEN]),
            "description": calibrate.READINGS[calibrate.CHOSEN].short(),
        },
        "n_seeds": N_SEEDS,
        "baseline": BASELINE,
        "runs": runs,
        "readings": readings,
        "jr_kappa_sweep": sweep_summary(rep),
    }


def _f(v: float | None, nd: int = 4) -> str:
    return "n/a" if v is None else f"{v:.{nd}f}"


def _pm(a: dict[str, Any], k: str, nd: int = 2) -> str:
    """mean ± sd [seed 1] of a norm (just the value for a one-seed cell)."""
    if a.get(k) is None:
        return "n/a"
    if a.get(f"{k}_n", 1) <= 1:
        return _f(a[k], nd)
    return f"{a[k]:.{nd}f} ± {a[f'{k}_sd']:.{nd}f} [{_f(a[f'{k}_seed1'], nd)}]"


_T123 = (
    ("Table 1 (e-mod, σ = 0.01)", "emod_sigma0.01_perturbed"),
    ("Table 2 (e-mod, σ = 0.001)", "emod_sigma0.001_perturbed_t2"),
    ("Table 3 (e-mod, σ = 0.0001)", "emod_sigma0.0001_perturbed"),
)
_T5 = ("sigma_sigma0.01_perturbed", "sigma_sigma0.001_perturbed", "sigma_sigma0.0001_perturbed")


def _tables(by_name: dict[str, dict[str, Any]], prefix: str, paper: bool) -> list[str]:
    """Tables 1-5 of one reading."""
    out: list[str] = []
    for tname, rname in _T123:
        r = by_name[prefix + rname]
        out += [
            f"### {tname}",
            "",
            "| axis | ‖e‖ | ‖e‖ no adaptation | noise floor | ‖e_true‖ | c1 | ‖Θ̃‖ | c2 "
            "| c2 as printed |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for ax in AXES:
            a = r["axes"][ax]
            out.append(
                f"| {ax} | {_pm(a, 'e_norm_discrete')} | "
                f"{_f(a.get('e_norm_discrete_no_adaptation'), 2)} | {_f(a['noise_floor'], 2)} | "
                f"{_pm(a, 'e_true_norm_discrete')} | {_f(a['c1'])} | "
                f"{_pm(a, 'theta_err_norm_discrete')} | {_f(a['c2'])} | {_f(a['c2_as_printed'])} |"
            )
        if paper and rname == "emod_sigma0.01_perturbed":
            out += [
                "",
                "Paper (Table 1): "
                + ", ".join(f"{ax} ‖e‖ {v['e']}, ‖Θ̃‖ {v['theta']}" for ax, v in TABLE1.items()),
            ]
        out.append("")
    r = by_name[prefix + "smooth_deadzone_perturbed"]
    out += [
        "### Table 4 (smooth dead-zone, δ = 0.9, e0 = 0.01)",
        "",
        "| axis | ‖e‖ | ‖e‖ no adaptation | noise floor | ‖e_true‖ | ‖Θ̃‖ | μ = 0 | μ = 1 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for ax in AXES:
        a = r["axes"][ax]
        out.append(
            f"| {ax} | {_pm(a, 'e_norm_discrete')} | "
            f"{_f(a.get('e_norm_discrete_no_adaptation'), 2)} | {_f(a['noise_floor'], 2)} | "
            f"{_pm(a, 'e_true_norm_discrete')} | {_pm(a, 'theta_err_norm_discrete')} | "
            f"{100 * a['mu_off_frac']:.1f} % | {100 * a['mu_full_frac']:.1f} % |"
        )
    out += [
        "",
        "### Table 5 (σ-modification), with e-mod at the same σ beside it",
        "",
        "| σ | axis | ‖e‖ σ-mod | ‖e‖ e-mod | ‖e‖ no adaptation | ‖e_true‖ σ-mod "
        "| ‖e_true‖ e-mod | ‖Θ̃‖ σ-mod |",
        "|---|---|---|---|---|---|---|---|",
    ]
    emod = {0.01: "emod_sigma0.01_perturbed", 0.001: "emod_sigma0.001_perturbed_t2"}
    emod[0.0001] = "emod_sigma0.0001_perturbed"
    for rname in _T5:
        r = by_name[prefix + rname]
        e = by_name[prefix + emod[r["sigma"]]]
        for ax in AXES:
            a, b = r["axes"][ax], e["axes"][ax]
            out.append(
                f"| {r['sigma']} | {ax} | {_pm(a, 'e_norm_discrete')} | "
                f"{_pm(b, 'e_norm_discrete')} | {_f(a.get('e_norm_discrete_no_adaptation'), 2)} | "
                f"{_pm(a, 'e_true_norm_discrete')} | {_pm(b, 'e_true_norm_discrete')} | "
                f"{_pm(a, 'theta_err_norm_discrete')} |"
            )
    out.append("")
    return out


def _readings_compared(doc: dict[str, Any], by_name: dict[str, dict[str, Any]]) -> list[str]:
    """Table 1 under every reading, with the objective the calibration minimises (here on
    this run's seeds) and the spread of ‖e‖ over every cell of Tables 1-5."""
    names = [("", doc["reading"]["name"])] + [
        (rd["reading"] + "/", rd["reading"]) for rd in doc.get("readings", [])
    ]
    cells = [r for _, r in _T123] + ["smooth_deadzone_perturbed", *_T5, BASELINE]
    out = [
        "## The readings compared (Table 1 fit; ‖e‖ across Tables 1-5)",
        "",
        "| reading | objective | roll ‖e‖, ‖Θ̃‖ | pitch ‖e‖, ‖Θ̃‖ | yaw ‖e‖, ‖Θ̃‖ "
        "| ‖e‖ range over Tables 1-5 and no adaptation |",
        "|---|---|---|---|---|---|",
    ]
    for prefix, name in names:
        t1 = by_name.get(prefix + "emod_sigma0.01_perturbed")
        if t1 is None:
            continue
        obj = 0.0
        cols = []
        for ax in AXES:
            a = t1["axes"][ax]
            e, th = a["e_norm_discrete"], a["theta_err_norm_discrete"]
            obj += math.log(e / TABLE1[ax]["e"]) ** 2 + math.log(th / TABLE1[ax]["theta"]) ** 2
            cols.append(f"{e:.2f}, {th:.1f}")
        spread = []
        for ax in AXES:
            es = [by_name[prefix + c]["axes"][ax]["e_norm_discrete"] for c in cells]
            spread.append(f"{100 * (max(es) - min(es)) / min(es):.2f} %")
        out.append(f"| {name} | {obj:.4f} | " + " | ".join(cols) + f" | {', '.join(spread)} |")
    out += [
        "",
        "Paper (Table 1): " + ", ".join(f"{ax} {v['e']}, {v['theta']}" for ax, v in TABLE1.items()),
        "",
    ]
    return out


def tables_markdown(doc: dict[str, Any]) -> str:
    """Tables 1-5 in the paper's layout (seed mean ± sd [seed 1]), the readings compared,
    then every run's full metrics, the other readings' Tables 1-5 and the Jr/κ sweep (what
    ``quadmrac reproduce`` prints ends before "## Every run")."""
    by_name = {r["name"]: r for r in doc["runs"]}
    for rd in doc.get("readings", []):
        by_name.update({r["name"]: r for r in rd["runs"]})
    n = doc["n_seeds"]
    out = [
        "# Reproduced tables",
        "",
        f"Reading: {doc['reading']['description']}.",
        "",
        f"Each perturbed cell: mean ± sd over {n} seeds [seed 1]. Norms of the sampled "
        f"signals, sample period {doc['sample_period_s']} s; physics/control step "
        f"{doc['dt_s']} s; ζmax = {doc['zeta_max']}. ‖e‖ is the discrete 2-norm of the "
        "sampled error the controller sees (norm(e(:)), e = measured - xm); ‖e_true‖ the same "
        "for the plant's true state against the reference model; 'no adaptation' is the "
        "seed mean of the same runs with Θ̂ ≡ 0; 'noise floor' is the sensor noise's "
        "std·sqrt(N).",
        "",
        f"## The chosen reading ({doc['reading']['name']})",
        "",
    ]
    out += _tables(by_name, "", paper=True)
    out += _readings_compared(doc, by_name)
    out += [
        "## Every run (seed means)",
        "",
        "| run | axis | ‖e‖ | e L2 | e RMS | e sup | ‖e_true‖ | e_true angle RMS | ‖Θ̃‖ "
        "| Θ̃ L2 | Θ̃ sup | c1 | c2 | Θ̂ final | Θ | u_ad/u_nom |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in doc["runs"]:
        label = r["name"] + (" (extra)" if r["extra"] else "")
        for ax in AXES:
            a = r["axes"][ax]
            out.append(
                f"| {label} | {ax} | {_f(a['e_norm_discrete'], 3)} | {_f(a['e_l2'], 3)} | "
                f"{_f(a['e_rms'], 4)} | {_f(a['e_sup'], 3)} | "
                f"{_f(a['e_true_norm_discrete'], 3)} | {_f(a['e_true_angle_rms'], 4)} | "
                f"{_f(a['theta_err_norm_discrete'], 3)} | {_f(a['theta_err_l2'], 3)} | "
                f"{_f(a['theta_err_sup'], 3)} | {_f(a['c1'], 3)} | {_f(a['c2'], 3)} | "
                f"{_f(a['theta_hat_final'], 4)} | {_f(a['theta_ideal'], 4)} | "
                f"{_f(a['u_ad_share'], 4)} |"
            )
    for rd in doc.get("readings", []):
        out += ["", f"## Reading {rd['reading']} (prediction)", "", rd["description"] + ".", ""]
        out += _tables(by_name, rd["reading"] + "/", paper=True)
    sw = doc.get("jr_kappa_sweep", [])
    if sw:
        out += [
            "",
            f"## Fig. 1's run over Jr and κ (Θ̂ over the last {LATE_S:g} s, offset in |Θ|)",
            "",
            "| σ | Jr (kg·m²) | κ (N·m·s²) | roll offset | pitch offset | roll range | "
            "gyro/coupling RMS (pitch) |",
            "|---|---|---|---|---|---|---|",
        ]
        for d in sw:
            out.append(
                f"| {d['sigma']:g} | {d['jr_kgm2']:g} | {d['kappa']:g} | "
                f"{100 * d['roll_offset_rel']:+.0f} % | {100 * d['pitch_offset_rel']:+.0f} % | "
                f"{d['roll_theta_late_range']:.4f} | {d['gyro_over_coupling_rms_pitch']:.2f} |"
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
