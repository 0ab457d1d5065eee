"""Calibrate the setup the paper leaves out against its Table 1 (and nothing else).

Grid search, in one parallel batch, over sensor angle-noise level, roll/pitch square-wave
amplitude and period, and yaw square-wave amplitude, for the run of Table 1 (e-mod,
σ = 0.01, perturbed). The objective is the sum of squared log-ratios of the six numbers
‖e‖ and ‖Θ̃‖ per axis. Run ``python -m quadmrac_offboard.experiments.calibrate`` to redo it;
docs/reproduction.md records the result that configs/paper.toml holds.
"""

from __future__ import annotations

import itertools
import json
import math
import sys
import time
from dataclasses import dataclass

from quadmrac_offboard.config import ExperimentConfig, load_config
from quadmrac_offboard.experiments.simulate import RunMetrics, simulate_batch

# PAPER.md §5, Table 1: e-mod, σ = 0.01, perturbed, ζmax = 0.25.
TABLE1 = {
    "roll": {"e": 22.2595, "theta": 24.1888},
    "pitch": {"e": 23.1711, "theta": 27.2698},
    "yaw": {"e": 12.0338, "theta": 9.6264},
}


SEEDS = tuple(range(1, 17))  # 16 seeds: with 4 the best candidate changed with the noise stream


def mean_norms(ms: list[RunMetrics]) -> dict[str, tuple[float, float]]:
    """Per axis (mean ‖e‖, mean ‖Θ̃‖) over the seeds."""
    return {
        ax: (
            sum(m.axes[ax].e_norm_discrete for m in ms) / len(ms),
            sum(m.axes[ax].theta_err_norm_discrete for m in ms) / len(ms),
        )
        for ax in TABLE1
    }


def objective(ms: list[RunMetrics]) -> float:
    """Σ over axes of (log(model/paper))² for the seed-mean ‖e‖ and ‖Θ̃‖."""
    if any(m.diverged for m in ms):
        return math.inf
    s = 0.0
    for axis, (e, th) in mean_norms(ms).items():
        s += math.log(e / TABLE1[axis]["e"]) ** 2
        s += math.log(max(th, 1e-12) / TABLE1[axis]["theta"]) ** 2
    return s


@dataclass(frozen=True)
class Candidate:
    angle_std_rad: float
    amplitude_rad: float
    period_s: float
    yaw_amplitude_rad: float


def apply(base: ExperimentConfig, c: Candidate) -> ExperimentConfig:
    return base.replace(
        sensor__angle_std_rad=c.angle_std_rad,
        command__roll__amplitude=c.amplitude_rad,
        command__pitch__amplitude=c.amplitude_rad,
        command__roll__period_s=c.period_s,
        command__pitch__period_s=c.period_s,
        command__yaw__amplitude=c.yaw_amplitude_rad,
        command__yaw__period_s=c.period_s,
        mrac__law="emod",
        mrac__sigma=0.01,
    )


DEFAULT_GRID = {
    "angle_std_rad": (0.05, 0.06, 0.07, 0.08),
    "amplitude_rad": (0.05, 0.1, 0.15),
    "period_s": (20.0, 40.0),
    "yaw_amplitude_rad": (0.05, 0.1, 0.15),
}


def calibrate(
    base: ExperimentConfig, grid: dict[str, tuple[float, ...]] | None = None
) -> list[tuple[float, Candidate, list[RunMetrics]]]:
    """All candidates with their per-seed metrics, best (lowest objective) first."""
    g = grid or DEFAULT_GRID
    cands = [
        Candidate(*vals)
        for vals in itertools.product(
            g["angle_std_rad"], g["amplitude_rad"], g["period_s"], g["yaw_amplitude_rad"]
        )
    ]
    cfgs = [apply(base, c).replace(run__seed=s) for c in cands for s in SEEDS]
    flat = simulate_batch(cfgs)
    n = len(SEEDS)
    per_cand = [flat[i * n : (i + 1) * n] for i in range(len(cands))]
    return sorted(
        ((objective(ms), c, ms) for c, ms in zip(cands, per_cand, strict=True)),
        key=lambda t: t[0],
    )


def main() -> int:
    base = load_config(sys.argv[1] if len(sys.argv) > 1 else None)
    t0 = time.perf_counter()
    scored = calibrate(base)
    print(f"{len(scored)} candidates x {len(SEEDS)} seeds in {time.perf_counter() - t0:.1f} s")
    for score, c, ms in scored[:10]:
        row = {ax: (round(e, 2), round(th, 2)) for ax, (e, th) in mean_norms(ms).items()}
        print(f"{score:8.4f} {c} {json.dumps(row)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
