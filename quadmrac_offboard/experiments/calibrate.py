"""Calibrate the setup the paper leaves out against its Table 1 (and nothing else).

Grid search, in parallel batches, over the sensor angle-noise level of roll and pitch, the
yaw sensor's noise as a factor of it, the roll/pitch square-wave amplitude and period, and
the yaw square-wave amplitude, for the run of Table 1 (e-mod, σ = 0.01, perturbed). The
objective is the sum of squared log-ratios of the six numbers ‖e‖ and ‖Θ̃‖ per axis, over
the seed means. Every candidate is screened on SEEDS; the best few are run again on
CONFIRM_SEEDS (fresh draws) and ranked by the mean over all their seeds, so that the choice
does not rest on one small sample. ``quadmrac calibrate`` redoes it; docs/reproduction.md
records the result that configs/paper.toml holds.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.control.scoring import RunMetrics
from quadmrac_offboard.experiments.simulate import simulate_batch

# PAPER.md §5, Table 1: e-mod, σ = 0.01, perturbed, ζmax = 0.25.
TABLE1 = {
    "roll": {"e": 22.2595, "theta": 24.1888},
    "pitch": {"e": 23.1711, "theta": 27.2698},
    "yaw": {"e": 12.0338, "theta": 9.6264},
}


SEEDS = tuple(range(1, 9))  # the screen
CONFIRM_SEEDS = tuple(range(9, 25))  # the top candidates again, on fresh draws
N_CONFIRM = 6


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
    yaw_noise_scale: float
    amplitude_rad: float
    period_s: float
    yaw_amplitude_rad: float


def apply(base: ExperimentConfig, c: Candidate) -> ExperimentConfig:
    return base.replace(
        sensor__angle_std_rad=c.angle_std_rad,
        sensor__angle_axis_scale=(1.0, 1.0, c.yaw_noise_scale),
        command__roll__amplitude=c.amplitude_rad,
        command__pitch__amplitude=c.amplitude_rad,
        command__roll__period_s=c.period_s,
        command__pitch__period_s=c.period_s,
        command__yaw__amplitude=c.yaw_amplitude_rad,
        command__yaw__period_s=c.period_s,
        mrac__law="emod",
        mrac__sigma=0.01,
    )


# yaw_noise_scale 1.0 is the equal-noise reading; amplitudes of 0.15 rad were never among
# the best ten of the earlier grids (docs/reproduction.md) and are left out.
DEFAULT_GRID: dict[str, tuple[float, ...]] = {
    "angle_std_rad": (0.07, 0.08, 0.09, 0.1, 0.11),
    "yaw_noise_scale": (0.4, 0.5, 0.6, 0.8, 1.0),
    "amplitude_rad": (0.05, 0.1),
    "period_s": (20.0, 40.0),
    "yaw_amplitude_rad": (0.05, 0.1),
}
GRID_KEYS = tuple(DEFAULT_GRID)

Scored = tuple[float, Candidate, list[RunMetrics]]


def _run(
    base: ExperimentConfig,
    cands: list[Candidate],
    seeds: tuple[int, ...],
    progress: Callable[[int], None] | None,
) -> list[list[RunMetrics]]:
    """Per candidate, its runs over ``seeds``; in batches so progress can be shown."""
    out: list[list[RunMetrics]] = []
    n = len(seeds)
    per_batch = max(1, 160 // n)
    for i in range(0, len(cands), per_batch):
        chunk = cands[i : i + per_batch]
        flat = simulate_batch([apply(base, c).replace(run__seed=s) for c in chunk for s in seeds])
        out += [flat[k * n : (k + 1) * n] for k in range(len(chunk))]
        if progress:
            progress(len(chunk))
    return out


def calibrate(
    base: ExperimentConfig,
    grid: dict[str, tuple[float, ...]] | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[Scored]:
    """The confirmed candidates (over SEEDS + CONFIRM_SEEDS) best first, then the rest of the
    screen (over SEEDS). ``progress`` is called with the number of candidates just run."""
    g = grid or DEFAULT_GRID
    cands = [Candidate(*vals) for vals in itertools.product(*(g[k] for k in GRID_KEYS))]
    screened = sorted(
        (
            (objective(ms), c, ms)
            for c, ms in zip(cands, _run(base, cands, SEEDS, progress), strict=True)
        ),
        key=lambda t: t[0],
    )
    top = screened[:N_CONFIRM]
    more = _run(base, [c for _, c, _ in top], CONFIRM_SEEDS, progress)
    confirmed = sorted(
        (
            (objective(ms + extra), c, ms + extra)
            for (_, c, ms), extra in zip(top, more, strict=True)
        ),
        key=lambda t: t[0],
    )
    return confirmed + screened[N_CONFIRM:]


def n_candidates(grid: dict[str, tuple[float, ...]] | None = None) -> int:
    """Candidates run by :func:`calibrate`, the confirmation included."""
    g = grid or DEFAULT_GRID
    return math.prod(len(g[k]) for k in GRID_KEYS) + N_CONFIRM
