"""The fault report's airframe rows (issue 21): each case of faults/airframe_cases.py (the
F450 on JSBSim, a rotor at 70 %, mass and inertia off by 30 %) flown by the extended law,
the paper's law and the non-adaptive baseline, and by the full controller (the extended
law with the gyro-aided angle and the actuator model, docs/extended_mrac.md), medians over
seeds: the true angle error and the true (angle, rate) error ‖x − xm‖."""

from __future__ import annotations

import functools
import statistics
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from quadmrac_offboard.common.config import ExperimentConfig, bundled_config_path, load_config
from quadmrac_offboard.faults.airframe_cases import (
    BASE_CONFIG,
    CASES,
    LAW_LABELS,
    LAWS,
    run_case,
    with_full_controller,
)

SEEDS = 8  # issue 21: medians over at least 8 seeds
FIRST_SEED = 101  # the seeds docs/extended_mrac.md reports (not used in tuning)


# The full controller: the extended law fed the gyro-aided angle, its actuators identified.
FULL = "extended_full"
REPORT_LAWS = (*LAWS, FULL)
REPORT_LABELS = {**LAW_LABELS, FULL: "extended + gyro-aided angle + actuator model"}


@functools.cache
def _base() -> ExperimentConfig:
    return load_config(bundled_config_path(BASE_CONFIG))


def _one(args: tuple[str, str, int]) -> dict[str, Any]:
    case, law, seed = args
    if law == FULL:
        r = run_case(case, "extended", seed, with_full_controller(_base()))
        r["law"] = FULL
    else:
        r = run_case(case, law, seed)
    r.pop("trace", None)
    return r


def airframe_rows(
    seeds: int = SEEDS,
    jobs: int = 2,
    progress: Callable[[int, int], None] | None = None,
    cases: tuple[str, ...] = tuple(CASES),
) -> list[dict[str, Any]]:
    """One row per (case, law): the median over ``seeds`` of the worst axis's true angle
    error, per axis too, and whether every seed kept its estimates inside their bounds."""
    work = [(c, law, FIRST_SEED + s) for c in cases for law in REPORT_LAWS for s in range(seeds)]
    flights: list[dict[str, Any]] = []
    if jobs <= 1:
        for k, w in enumerate(work):
            flights.append(_one(w))
            if progress:
                progress(k + 1, len(work))
    else:
        with ProcessPoolExecutor(jobs) as pool:
            for k, r in enumerate(pool.map(_one, work)):
                flights.append(r)
                if progress:
                    progress(k + 1, len(work))
    rows = []
    for c in cases:
        for law in REPORT_LAWS:
            fl = [f for f in flights if f["case"] == c and f["law"] == law]
            rows.append(
                {
                    "case": c,
                    "description": CASES[c].description,
                    "law": law,
                    "seeds": [f["seed"] for f in fl],
                    "true_angle_rms_max_median": statistics.median(
                        f["true_angle_rms_max"] for f in fl
                    ),
                    "true_e_rms_max_median": statistics.median(f["true_e_rms_max"] for f in fl),
                    "per_axis_median": {
                        ax: statistics.median(f["true_angle_rms"][ax] for f in fl)
                        for ax in ("roll", "pitch", "yaw")
                    },
                    "inside_bounds": all(f["inside_bounds"] for f in fl),
                    "crashed": sum(f["crashed"] for f in fl),
                    "target_rad": CASES[c].target_rad,
                    "window_s": CASES[c].window_s,
                }
            )
    return rows


def markdown_lines(rows: list[dict[str, Any]]) -> list[str]:
    if not rows:
        return []
    laws = list(dict.fromkeys(r["law"] for r in rows))
    n = len(rows[0]["seeds"])
    lines = [
        "## Airframes and faults it was not designed for",
        "",
        "The controller designed from the paper's nominal plant, flying another: median over "
        f"{n} seeds of the worst axis's rms of (true angle − reference model), rad, and of "
        "(true angle and rate − reference model) ‖x − xm‖, after each case's transient "
        "window; ✗ a flight crashed or an estimate left its projection box "
        "(docs/extended_mrac.md).",
        "",
    ]
    for key, title in (
        ("true_angle_rms_max_median", "true angle error"),
        ("true_e_rms_max_median", "‖x − xm‖"),
    ):
        lines += [
            f"| case ({title}) | scored from | target | "
            + " | ".join(REPORT_LABELS[x] for x in laws)
            + " |",
            "|---|---|---|" + "---|" * len(laws),
        ]
        for c in dict.fromkeys(r["case"] for r in rows):
            by = {r["law"]: r for r in rows if r["case"] == c}
            first = next(iter(by.values()))
            cells = []
            for law in laws:
                r = by[law]
                bad = r["crashed"] or (law in ("extended", FULL) and not r["inside_bounds"])
                cells.append(f"{r[key]:.4f}" + (" ✗" if bad else ""))
            lines.append(
                f"| {first['description']} | t ≥ {first['window_s']:g} s | "
                f"≤ {first['target_rad']:g} | " + " | ".join(cells) + " |"
            )
        lines.append("")
    return lines[:-1]


def plot(rows: list[dict[str, Any]], out: Path, fmt: str = "png", dpi: float = 150) -> Path | None:
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(r["case"] for r in rows))
    laws = list(dict.fromkeys(r["law"] for r in rows))
    fig, ax = plt.subplots(figsize=(9, 4))
    width = 0.8 / len(laws)
    for j, law in enumerate(laws):
        vals = [next(r for r in rows if r["case"] == c and r["law"] == law) for c in cases]
        xs = [i + (j - (len(laws) - 1) / 2) * width for i in range(len(cases))]
        ax.bar(xs, [v["true_angle_rms_max_median"] for v in vals], width, label=REPORT_LABELS[law])
    for i, c in enumerate(cases):
        t = CASES[c].target_rad
        ax.hlines(t, i - 0.45, i + 0.45, colors="k", linestyles="--", lw=1)
    ax.set_yscale("log")
    ax.set_xticks(range(len(cases)), [CASES[c].description.split(":")[0] for c in cases])
    ax.tick_params(axis="x", labelsize=8)
    ax.set_ylabel("true angle error, worst axis (rad, median)")
    ax.set_title("Airframes it was not designed for (dashed: issue 21's targets)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = (out / "faults_airframes").with_suffix("." + fmt)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
