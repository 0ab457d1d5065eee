"""Issue 21's numbers: the extended law beside the paper's and the non-adaptive baseline.

Run: python benchmarks/bench_extended_law.py [--out DIR] [--seeds N] [--figures DIR]
(about 2 min on the shared 2-core machine). Writes DIR/extended_law.json and
DIR/extended_law.md, and with --figures the figures of docs/extended_mrac.md. Every
number is a median over seeds; none of the seeds used here (101-108 for the flights,
1-16 for the paper's scenario, 1-8 for the soak) was used to choose the extended law's
default gains (seed 1 of the flights was).

- The flight cases (quadmrac_offboard/faults/airframe_cases.py): JSBSim's F450, rotor 1
  at 70 % from t = 20 s, mass +30 % with inertia +/-30 %; the demo's flight (250 Hz,
  0.08 rad of angle noise), and the same without the noise.
- The paper's scenario: the reproduction's perturbed e-mod cells (sigma 0.01: Table 1;
  0.1: Figs. 6-11), 5 kHz, seeds 1-16, true attitude error over the whole run.
- The soak: 200 s of Table 1's scenario; every estimate's range against its box.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.control.build import controller_for
from quadmrac_offboard.control.layout import AXES, EXT_ESTIMATES, N_EXT, P_X_HI, P_X_LO
from quadmrac_offboard.experiments.simulate import BATCH_OUTPUT, simulate_batch
from quadmrac_offboard.faults.airframe_cases import (
    BASE_CONFIG,
    CASES,
    DURATION_S,
    LAW_LABELS,
    LAWS,
    median_row,
    run_case,
    with_full_controller,
)

FLIGHT_SEEDS = tuple(range(101, 109))
PAPER_SEEDS = tuple(range(1, 17))
SOAK_SEEDS = tuple(range(1, 9))
SOAK_S = 200.0


# The flights' sensing: (label, angle noise on, mrac.angle_filter_k) per variant.
VARIANTS: dict[str, tuple[str, bool, float]] = {
    "noise": ("0.08 rad angle noise, seeds 101-108", True, 0.0),
    "gyro_aided": (
        "0.08 rad angle noise, gyro-aided angle (mrac.angle_filter_k = 1 rad/s), seeds 101-108",
        True,
        1.0,
    ),
    "noise_free": ("no sensor noise (one flight)", False, 0.0),
    "full": (
        "0.08 rad angle noise, gyro-aided angle on every law, and for the extended law the "
        "actuators identified in flight (mrac.actuator.identify), seeds 101-108",
        True,
        1.0,
    ),
}


def flights(seeds: tuple[int, ...], variant: str) -> list[dict[str, Any]]:
    _, noise, angle_k = VARIANTS[variant]
    base = load_config(bundled_config_path(BASE_CONFIG))
    base = base.replace(mrac__angle_filter_k=[angle_k] * 3)
    if not noise:
        base = base.replace(sensor__angle_std_rad=0.0)
        seeds = seeds[:1]  # nothing random is left: one flight is every seed's
    rows = []
    for case in CASES:
        for law in LAWS:
            cfg = base
            if variant == "full" and law == "extended":  # the paper's law cannot (build.py)
                cfg = with_full_controller(base)
            runs = [run_case(case, law, s, cfg) for s in seeds]
            row = median_row(runs)
            row["noise"] = noise
            row["variant"] = variant
            rows.append(row)
            print(
                f"{case:18s} {law:9s} {variant:10s} "
                f"angle {row['true_angle_rms_max_median']:.4f} "
                f"‖e‖ {row['true_e_rms_max_median']:.4f} inside={row['inside_bounds']}",
                flush=True,
            )
    return rows


def paper_scenario() -> list[dict[str, Any]]:
    base = load_config()
    out = []
    for sigma in (0.01, 0.1):
        med: dict[str, np.ndarray] = {}
        for law, (name, structure) in LAWS.items():
            cfgs = [
                base.replace(
                    mrac__law=name, mrac__structure=[structure] * 3, mrac__sigma=sigma, run__seed=s
                )
                for s in PAPER_SEEDS
            ]
            ms = simulate_batch(cfgs)
            ang = np.array([[m.axes[a].e_true_angle_rms for a in AXES] for m in ms])
            med[law] = np.median(ang, axis=0)
            if law == "extended":  # and with the gyro-aided angle and the actuator model
                ms = simulate_batch([with_full_controller(c) for c in cfgs])
                ang = np.array([[m.axes[a].e_true_angle_rms for a in AXES] for m in ms])
                med["full"] = np.median(ang, axis=0)
        ratio = med["extended"] / med["paper"]
        ratio_full = med["full"] / med["paper"]
        row = {
            "sigma": sigma,
            "seeds": list(PAPER_SEEDS),
            "true_angle_rms_median": {
                law: dict(zip(AXES, map(float, v), strict=True)) for law, v in med.items()
            },
            "extended_over_paper": dict(zip(AXES, map(float, ratio), strict=True)),
            "worst_ratio": float(np.max(ratio)),
            "full_over_paper": dict(zip(AXES, map(float, ratio_full), strict=True)),
            "worst_ratio_full": float(np.max(ratio_full)),
        }
        out.append(row)
        print(
            f"paper scenario sigma={sigma}: extended/paper per axis {np.round(ratio, 3)}, "
            f"with the gyro-aided angle and the actuator model {np.round(ratio_full, 3)}",
            flush=True,
        )
    return out


def lag_floor(tau_s: float, step_rad: float = 0.2, edges: int = 2, window_s: float = 30.0) -> float:
    """‖x − xm‖ rms of a response that is the reference model's own, only ``tau_s`` late:
    what a controller that does not anticipate a lag of tau_s (the F450's motors) scores at
    best on the F450 case (two 0.2 rad edges of the 0.1 rad square waves in the 30 s
    window). Late by τ, e ≈ −τ ẋm: the rms of τ (ẋm, ẍm) over the edges' responses."""
    from scipy import signal

    cfg = load_config(bundled_config_path(BASE_CONFIG)).reference
    wn2, xi = cfg.omega_n_sq, cfg.xi
    wn = float(np.sqrt(wn2))
    t = np.linspace(0.0, 10.0, 100_001)
    den = [1.0, 2.0 * xi * wn, wn2]
    _, vel = signal.step(signal.lti([wn2, 0.0], den), T=t)
    _, acc = signal.step(signal.lti([wn2, 0.0, 0.0], den), T=t)
    energy = float(np.trapezoid((tau_s * step_rad) ** 2 * (vel**2 + acc**2), t))
    return float(np.sqrt(edges * energy / window_s))


def soak(full: bool = False) -> dict[str, Any]:
    base = load_config().replace(
        mrac__sigma=0.01, mrac__structure=["extended"] * 3, run__duration_s=SOAK_S
    )
    if full:
        base = with_full_controller(base)
    cfgs = [base.replace(run__seed=s) for s in SOAK_SEEDS]
    ms = simulate_batch(cfgs)
    v = controller_for(base, BATCH_OUTPUT)
    lo_box = v.axp[:, P_X_LO : P_X_LO + N_EXT]
    hi_box = v.axp[:, P_X_HI : P_X_HI + N_EXT]
    lo = np.min([np.array(m.estimates_min) for m in ms], axis=0)
    hi = np.max([np.array(m.estimates_max) for m in ms], axis=0)
    inside = bool(np.all(lo >= lo_box) and np.all(hi <= hi_box))
    # the share of the box each estimate used (0: never moved, 1: reached an edge)
    used = np.maximum(
        lo / np.where(lo_box < 0, lo_box, -np.inf), hi / np.where(hi_box > 0, hi_box, np.inf)
    )
    out = {
        "full": full,
        "duration_s": SOAK_S,
        "seeds": list(SOAK_SEEDS),
        "inside_bounds": inside,
        "diverged": sum(m.diverged for m in ms),
        "range": {
            ax: {e: [float(lo[i, j]), float(hi[i, j])] for j, e in enumerate(EXT_ESTIMATES)}
            for i, ax in enumerate(AXES)
        },
        "box": {
            ax: {e: [float(lo_box[i, j]), float(hi_box[i, j])] for j, e in enumerate(EXT_ESTIMATES)}
            for i, ax in enumerate(AXES)
        },
        "largest_share_of_box": float(np.max(used)),
    }
    print(
        f"soak {SOAK_S:g} s x {len(SOAK_SEEDS)} seeds{' (full)' if full else ''}: inside={inside}, "
        f"largest share of a box {out['largest_share_of_box']:.3f}"
    )
    return out


def markdown(doc: dict[str, Any]) -> str:
    lines = [
        "# Extended law: the numbers",
        "",
        f"`python benchmarks/bench_extended_law.py` ({doc['wall_s']:.0f} s). True attitude "
        "error: rms of (true angle - reference model angle), worst of roll, pitch, yaw, median "
        "over seeds [lowest, highest]; ‖e‖: the same of the (angle, rate) pair.",
        "",
    ]
    for variant, (label, _, _) in VARIANTS.items():
        lines += [
            "## Flights, " + label,
            "",
            "| case | target | "
            + " | ".join(LAW_LABELS[law] for law in LAWS)
            + " | ‖e‖ (ext / paper / none) |",
            "|---|---|" + "---|" * len(LAWS) + "---|",
        ]
        for case in CASES:
            rows = {
                r["law"]: r
                for r in doc["flights"]
                if r["case"] == case and r.get("variant", "") == variant
            }
            cells = []
            for law in LAWS:
                r = rows[law]
                lo, hi = r["true_angle_rms_max_range"]
                mark = "" if r["inside_bounds"] else " (left a box)"
                cells.append(f"{r['true_angle_rms_max_median']:.4f} [{lo:.4f}, {hi:.4f}]{mark}")
            e = " / ".join(f"{rows[law]['true_e_rms_max_median']:.3f}" for law in LAWS)
            lines.append(
                f"| {case} | ≤ {rows['extended']['target_rad']:g} | "
                + " | ".join(cells)
                + f" | {e} |"
            )
        lines.append("")
    lines += ["## The paper's scenario (5 kHz, 0.1 rad noise, seeds 1-16)", ""]
    lines += [
        "| σ | extended / paper's law, roll, pitch, yaw | worst "
        "| with gyro-aided angle and actuator model | worst |",
        "|---|---|---|---|---|",
    ]
    for r in doc["paper_scenario"]:
        ratio = ", ".join(f"{r['extended_over_paper'][ax]:.3f}" for ax in AXES)
        full = ", ".join(f"{r['full_over_paper'][ax]:.3f}" for ax in AXES)
        lines.append(
            f"| {r['sigma']:g} | {ratio} | {r['worst_ratio']:.3f} | {full} "
            f"| {r['worst_ratio_full']:.3f} |"
        )
    lines += [
        "",
        "## The F450's lag floor: ‖x − xm‖ of the reference response delivered τ late",
        "",
        "| τ (s) | " + " | ".join(doc["lag_floor"]) + " |",
        "|---|" + "---|" * len(doc["lag_floor"]),
        "| rms | " + " | ".join(f"{v:.4f}" for v in doc["lag_floor"].values()) + " |",
    ]
    for key in ("soak", "soak_full"):
        lines += _soak_lines(doc[key])
    return "\n".join(lines) + "\n"


def _soak_lines(s: dict[str, Any]) -> list[str]:
    with_full = ", with the gyro-aided angle and the actuator model" if s["full"] else ""
    return [
        "",
        f"## Soak: {s['duration_s']:g} s of Table 1's scenario{with_full}, "
        f"seeds {s['seeds'][0]}-{s['seeds'][-1]}",
        "",
        f"Every estimate inside its box: {s['inside_bounds']}; the largest share of a box used: "
        f"{s['largest_share_of_box']:.3f}; diverged runs: {s['diverged']}.",
        "",
    ]


def figures(out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    files = []
    colors = {"extended": "C0", "paper": "C1", "none": "C7"}
    for case, axis, title in (
        ("rotor1_70", 1, "rotor 1 at 70 % from t = 20 s (paper's plant)"),
        ("airframe_f450", 0, "JSBSim's F450, controller designed for the paper's plant"),
    ):
        fig, ax = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
        ext = None
        for law in LAWS:
            r = run_case(case, law, FLIGHT_SEEDS[0], trace=True)
            tr = r["trace"]
            ax[0].plot(
                tr["t_s"], tr["err"][:, 2 * axis], lw=0.8, color=colors[law], label=LAW_LABELS[law]
            )
            if law == "extended":
                ext = tr
        ax[0].axvspan(
            CASES[case].window_s, tr["t_s"][-1], color="k", alpha=0.05, label="scored window"
        )
        ax[0].set_ylabel(f"true {AXES[axis]} - reference (rad)")
        ax[0].set_title(f"{title}: seed {FLIGHT_SEEDS[0]}, 0.08 rad angle noise")
        ax[0].legend(fontsize=8, loc="upper right")
        assert ext is not None
        for j, name in enumerate(EXT_ESTIMATES):
            ax[1].plot(ext["t_s"], ext["estimates"][:, axis, j], lw=1.0, label=name)
        ax[1].set_ylabel(f"extended law's estimates, {AXES[axis]}")
        ax[1].set_xlabel("t (s)")
        ax[1].legend(fontsize=8, ncol=5, loc="upper left")
        fig.tight_layout()
        p = out / f"extended_mrac_{case}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        files.append(p)
    return files


def gyro_aided_figure(out: Path) -> Path:
    """The F450's roll on the extended law, seed 101: the measured angle fed back against
    the gyro-aided one; true angle and rate error to the reference model."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = load_config(bundled_config_path(BASE_CONFIG))
    fig, ax = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for k, color, label in ((0.0, "C7", "measured angle"), (1.0, "C0", "gyro-aided, k = 1 rad/s")):
        cfg = base.replace(mrac__angle_filter_k=[k] * 3)
        r = run_case("airframe_f450", "extended", FLIGHT_SEEDS[0], cfg, trace=True)
        tr = r["trace"]
        e = r["true_e_rms"]["roll"]
        ax[0].plot(tr["t_s"], tr["err"][:, 0], lw=0.7, color=color, label=label)
        ax[1].plot(tr["t_s"], tr["err"][:, 1], lw=0.7, color=color, label=f"{label}: ‖e‖ {e:.3f}")
    ax[0].set_ylabel("true roll − reference (rad)")
    ax[1].set_ylabel("true roll rate − reference (rad/s)")
    ax[1].set_xlabel("t (s)")
    ax[0].set_title("JSBSim's F450, extended law, 0.08 rad angle noise, seed 101")
    for a in ax:
        a.axvspan(CASES["airframe_f450"].window_s, DURATION_S, color="k", alpha=0.05)
        a.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    p = out / "extended_mrac_gyro_aided.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def bar_figure(doc: dict[str, Any], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4.2))
    cases = list(CASES)
    width = 0.26
    for k, law in enumerate(LAWS):
        vals = [
            next(
                r
                for r in doc["flights"]
                if r["case"] == c and r["law"] == law and r["variant"] == "noise"
            )
            for c in cases
        ]
        med = [v["true_angle_rms_max_median"] for v in vals]
        lo = [v["true_angle_rms_max_median"] - v["true_angle_rms_max_range"][0] for v in vals]
        hi = [v["true_angle_rms_max_range"][1] - v["true_angle_rms_max_median"] for v in vals]
        x = np.arange(len(cases)) + (k - 1) * width
        ax.bar(x, med, width, yerr=[lo, hi], capsize=3, label=LAW_LABELS[law])
    for i, c in enumerate(cases):
        ax.hlines(CASES[c].target_rad, i - 0.45, i + 0.45, colors="k", linestyles=":", lw=1.2)
    ax.set_xticks(range(len(cases)), cases)
    ax.set_yscale("log")
    ax.set_ylabel("true attitude error, rms, worst axis (rad)")
    ax.set_title("median over seeds 101-108 (bars: lowest to highest); dotted: issue 21's target")
    ax.legend(fontsize=8)
    fig.tight_layout()
    p = out / "extended_mrac_cases.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="bench_extended_law_out")
    ap.add_argument("--figures", default=None, help="write the doc figures here")
    ap.add_argument("--seeds", type=int, default=len(FLIGHT_SEEDS))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    seeds = FLIGHT_SEEDS[: args.seeds]
    doc: dict[str, Any] = {
        "flights": [row for v in VARIANTS for row in flights(seeds, v)],
        "paper_scenario": paper_scenario(),
        "soak": soak(),
        "soak_full": soak(full=True),
        "lag_floor": {str(tau): lag_floor(tau) for tau in (0.02, 0.04, 0.05, 0.054)},
    }
    doc["wall_s"] = time.perf_counter() - t0
    (out / "extended_law.json").write_text(json.dumps(doc, indent=2) + "\n")
    md = markdown(doc)
    (out / "extended_law.md").write_text(md)
    print(md)
    if args.figures:
        figs = [*figures(Path(args.figures)), bar_figure(doc, Path(args.figures))]
        figs.append(gyro_aided_figure(Path(args.figures)))
        print("figures:", ", ".join(str(f) for f in figs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
