"""Calibrate the setup the paper leaves out against its Table 1 (and nothing else).

The paper does not say what its perturbation is, how many samples its norms sum, what b,
κ, Jr its plant has, nor its command amplitudes. Each *reading* is one answer to the
first question, with the other unknowns as its free parameters:

- ``sensor``: Gaussian noise on the measured φ, θ, ψ (held 1 ms); ζ = 0.
- ``zeta_angle``: the bounded process disturbance ζ(t) of (18) on the angle rows
  ("on each attitude angle"), ‖ζi‖ <= ζmax = 0.25, held ``zeta_hold_s``; no sensor noise.
- ``zeta_rate``: the same ζ on the rate rows (an angular-acceleration disturbance).
- ``both``: sensor noise as in ``sensor`` plus ζ on the angle rows.

Each reading's parameters are searched by blocks (its noise block, the commands, the plant's
Jr and κ), each block a full grid over a window of a fixed ladder of values; when a block's
best point lies on the window's edge the window is widened by the next ladder value and the
block run again, so a best point on an edge is one at the ladder's end (a physical or
plausibility limit, reported as such). Blocks are swept until a sweep changes nothing.
Every candidate runs on the same seeds (:data:`SEEDS`, common random numbers: candidates
differ by their parameters, not their draws); the best few of each reading run again on
fresh seeds (:data:`CONFIRM_SEEDS`) and are ranked by the mean over all of them.

The objective is Σ (log(model/paper))² over the six numbers ‖e‖ and ‖Θ̃‖ per axis of
Table 1, on seed means. Tables 2-5 are never looked at: they are the prediction.
``quadmrac calibrate`` runs it; ``python -m quadmrac_offboard.experiments.calibrate`` also
prints the per-reading report (fit, limits, what each predicts for Tables 2-5).
docs/reproduction.md records the result; :data:`READINGS` holds each reading's best point
and configs/paper.toml the chosen one (a test checks that the two agree).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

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
N_CONFIRM = 4  # per reading

READING_KINDS = ("sensor", "zeta_angle", "zeta_rate", "both")
REF_SAMPLE_MS = 1.0  # the noise levels are given as their equivalent at this sample period


@dataclass(frozen=True)
class Candidate:
    """One point of a reading. ``noise_eq`` is the roll/pitch perturbation std (sensor:
    rad; ζ on the angle rows: rad/s; on the rate rows: rad/s²) *at a 1 ms sample period*:
    the std run is noise_eq·sqrt(sample_ms / 1 ms), which keeps the noise's share of ‖e‖
    (std·sqrt(N)) the same across sample periods, so that the sample period moves only what
    it should (how ‖Θ̃‖ and the tracking error compare with the noise). ``yaw_scale`` is
    yaw's level as a factor of roll/pitch's (for sensor noise and ζ alike). ``zeta_eq``
    is the ζ of the ``both`` reading (rad/s on the angle rows, 1 ms equivalent)."""

    reading: str
    noise_eq: float
    yaw_scale: float
    sample_ms: float
    zeta_hold_s: float
    zeta_eq: float
    amplitude_rad: float
    yaw_amplitude_rad: float
    period_s: float
    jr_kgm2: float
    kappa: float

    def short(self) -> str:
        """The parameters that matter for this reading, compactly."""
        noise = "σn" if self.reading in ("sensor", "both") else "ζ"
        s = (
            f"{self.reading}: {noise} {self.noise_eq:g} (yaw x{self.yaw_scale:g}), "
            f"Ts {self.sample_ms:g} ms"
        )
        if self.reading != "sensor":
            s += f", ζ hold {self.zeta_hold_s:g} s"
        if self.reading == "both":
            s += f", ζ {self.zeta_eq:g}"
        return s + (
            f", steps {self.amplitude_rad:g}/{self.yaw_amplitude_rad:g} rad, "
            f"period {self.period_s:g} s, Jr {self.jr_kgm2:g}, κ {self.kappa:g}"
        )


def moved(c: Candidate, **values: float) -> Candidate:
    """``c`` with some parameters set (by name)."""
    return Candidate(**{**dataclasses.asdict(c), **values})


def _std(c: Candidate, eq: float) -> float:
    return eq * math.sqrt(c.sample_ms / REF_SAMPLE_MS)


def apply(base: ExperimentConfig, c: Candidate) -> tuple[ExperimentConfig, tuple[float, ...]]:
    """The Table 1 run (e-mod, σ = 0.01) of a candidate, and its ζ axis scale (the config
    has no per-axis ζ level: see simulate.prepare)."""
    sensor = c.reading in ("sensor", "both")
    zeta = {"zeta_angle": c.noise_eq, "zeta_rate": c.noise_eq, "both": c.zeta_eq}.get(
        c.reading, 0.0
    )
    on_rate = c.reading == "zeta_rate"
    cfg = base.replace(
        sensor__angle_std_rad=_std(c, c.noise_eq) if sensor else 0.0,
        sensor__angle_axis_scale=(1.0, 1.0, c.yaw_scale),
        sensor__rate_std_rad_s=0.0,
        perturbation__angle_std=0.0 if on_rate else _std(c, zeta),
        perturbation__rate_std=_std(c, zeta) if on_rate else 0.0,
        perturbation__hold_s=c.zeta_hold_s,
        metrics__sample_period_s=c.sample_ms / 1000.0,
        command__roll__kind="square",
        command__pitch__kind="square",
        command__yaw__kind="square",
        command__roll__amplitude=c.amplitude_rad,
        command__pitch__amplitude=c.amplitude_rad,
        command__yaw__amplitude=c.yaw_amplitude_rad,
        command__roll__period_s=c.period_s,
        command__pitch__period_s=c.period_s,
        command__yaw__period_s=c.period_s,
        plant__rotor_inertia_kgm2=c.jr_kgm2,
        plant__drag_coeff=c.kappa,
        mrac__law="emod",
        mrac__sigma=0.01,
    )
    return cfg, (1.0, 1.0, c.yaw_scale) if zeta > 0 else (1.0, 1.0, 1.0)


# Each dimension's ladder of values, in order. A block's window is a contiguous run of it;
# the ends are the limits of what is plausible (for Jr and κ: physical ranges for a 1.8 kg
# quadrotor with 9-11 inch propellers, docs/reproduction.md).
LADDERS: dict[str, tuple[float, ...]] = {
    "noise_eq/sensor": (0.03, 0.05, 0.06, 0.07, 0.08, 0.09, 0.1, 0.11, 0.12, 0.14, 0.17, 0.2),
    "noise_eq/zeta_angle": (0.01, 0.02, 0.03, 0.05, 0.07, 0.1, 0.14, 0.2, 0.3),
    "noise_eq/zeta_rate": (0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 4.0),
    "noise_eq/both": (0.03, 0.05, 0.06, 0.07, 0.08, 0.09, 0.1, 0.11, 0.12, 0.14, 0.17, 0.2),
    "yaw_scale": (0.2, 0.3, 0.4, 0.45, 0.5, 0.55, 0.6, 0.7, 0.8, 1.0, 1.25),
    # multiples of the 0.2 ms control period (the norms sample control steps)
    "sample_ms": (0.2, 0.4, 1.0, 2.0, 5.0, 10.0, 20.0),
    "zeta_hold_s": (0.001, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0),
    "zeta_eq": (0.0, 0.005, 0.01, 0.02, 0.04, 0.08, 0.16),
    # 0: no command at all (the end of what a "square wave" can mean)
    "amplitude_rad": (0.0, 0.00625, 0.0125, 0.025, 0.05, 0.1, 0.15, 0.2, 0.3),
    "yaw_amplitude_rad": (0.0, 0.00625, 0.0125, 0.025, 0.05, 0.1, 0.2, 0.3),
    "period_s": (5.0, 10.0, 20.0, 40.0, 100.0),  # 100 s: one step at t = 0 in a 50 s run
    "jr_kgm2": (1e-5, 2e-5, 4e-5, 6e-5, 1e-4, 1.5e-4, 2e-4),
    "kappa": (1.1e-7, 1.65e-7, 2.5e-7, 3.3e-7, 4.4e-7),  # κ/b = 0.01 ... 0.04 m
}

# Where each reading starts (its prior: a block leaves it only for a significantly better
# fit, see Z_MOVE) and the initial windows (a few ladder values around it). The sensor
# reading starts at the calibration of 2026-12-13; the ζ readings where a first, wider run
# of this search ended (docs/reproduction.md), so that a rerun does not repeat its widening.
_COMMON = {
    "zeta_hold_s": 0.001,
    "zeta_eq": 0.0,
    "amplitude_rad": 0.05,
    "yaw_amplitude_rad": 0.05,
    "period_s": 40.0,
    "jr_kgm2": 6e-5,
    "kappa": 2.5e-7,
}
START: dict[str, Candidate] = {
    "sensor": Candidate("sensor", noise_eq=0.1, yaw_scale=0.5, sample_ms=1.0, **_COMMON),
    "zeta_angle": Candidate(
        "zeta_angle",
        noise_eq=0.14,
        yaw_scale=0.6,
        sample_ms=0.4,
        **{**_COMMON, "zeta_hold_s": 0.1, "amplitude_rad": 0.025, "yaw_amplitude_rad": 0.025},
    ),
    "zeta_rate": Candidate(
        "zeta_rate",
        noise_eq=2.0,
        yaw_scale=1.0,
        sample_ms=0.4,
        **{**_COMMON, "zeta_hold_s": 0.1, "amplitude_rad": 0.025, "yaw_amplitude_rad": 0.025},
    ),
    # ζ starts at 0 (the sensor reading) and is held 0.1 s, the default sample time of
    # Simulink's noise blocks: this reading asks how much ζ Table 1 allows on top of the
    # sensor noise (UPPER_LIMIT)
    "both": Candidate(
        "both",
        noise_eq=0.1,
        yaw_scale=0.5,
        sample_ms=1.0,
        **{**_COMMON, "zeta_hold_s": 0.1, "zeta_eq": 0.0},
    ),
}
_SENSOR_W = {"noise_eq": (0.09, 0.1, 0.11), "yaw_scale": (0.45, 0.5, 0.55)}
WINDOWS: dict[str, dict[str, tuple[float, ...]]] = {
    "sensor": {**_SENSOR_W, "sample_ms": (0.4, 1.0, 2.0, 5.0)},
    "zeta_angle": {
        "noise_eq": (0.1, 0.14, 0.2),
        "zeta_hold_s": (0.03, 0.1, 0.3, 1.0),
        "yaw_scale": (0.5, 0.6, 0.7),
        "sample_ms": (0.2, 0.4, 1.0),
    },
    "zeta_rate": {
        "noise_eq": (0.5, 1.0, 2.0, 4.0),
        "zeta_hold_s": (0.03, 0.1, 0.3, 1.0),
        "yaw_scale": (0.8, 1.0, 1.25),
        "sample_ms": (0.2, 0.4, 1.0),
    },
    "both": {
        **_SENSOR_W,
        "zeta_eq": (0.0, 0.01, 0.02, 0.04),
        "sample_ms": (0.4, 1.0, 2.0),
    },
}
for _w in WINDOWS.values():
    _w.update(
        amplitude_rad=(0.025, 0.05, 0.1),
        period_s=(20.0, 40.0, 100.0),
        yaw_amplitude_rad=(0.025, 0.05, 0.1),
        jr_kgm2=(2e-5, 6e-5, 1e-4),
        kappa=(1.1e-7, 2.5e-7, 4.4e-7),
    )
# The blocks searched in turn; dimensions that interact share a block (the noise level
# and how long it is held; amplitude and period, which set how often Φ is excited; Jr and
# κ, whose ratio sets the gyroscopic term). The noise level is parametrized so that the
# sample period hardly moves the noise's share of ‖e‖, and yaw's level acts on yaw alone,
# so they get blocks of their own.
BLOCKS: dict[str, tuple[tuple[str, ...], ...]] = {
    "sensor": (("noise_eq", "yaw_scale"), ("sample_ms",)),
    "zeta_angle": (("noise_eq", "zeta_hold_s"), ("yaw_scale",), ("sample_ms",)),
    "zeta_rate": (("noise_eq", "zeta_hold_s"), ("yaw_scale",), ("sample_ms",)),
    "both": (("noise_eq", "yaw_scale"), ("zeta_eq",), ("sample_ms",)),
}
SHARED_BLOCKS = (("amplitude_rad", "period_s"), ("yaw_amplitude_rad",), ("jr_kgm2", "kappa"))
MAX_SWEEPS = 3
# Readings shown at the largest value of one dimension that Table 1 does not reject (not
# significantly worse than the reading's best over all the seeds), rather than at their
# best: "both" at the most ζ the fit allows on top of the sensor noise.
UPPER_LIMIT = {"both": "zeta_eq"}
# A block moves the point only when its grid's best beats the current point by this many
# jackknife standard errors over the seeds: a parameter Table 1 does not see (its objective
# is flat within the seed noise) stays at its start, the prior, instead of following noise.
Z_MOVE = 2.0


def ladder(reading: str, dim: str) -> tuple[float, ...]:
    return LADDERS.get(f"{dim}/{reading}", LADDERS.get(dim, ()))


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
    if not ms or any(m.diverged for m in ms):
        return math.inf
    s = 0.0
    for axis, (e, th) in mean_norms(ms).items():
        s += math.log(max(e, 1e-12) / TABLE1[axis]["e"]) ** 2
        s += math.log(max(th, 1e-12) / TABLE1[axis]["theta"]) ** 2
    return s


def jackknife_se(a: list[RunMetrics], b: list[RunMetrics]) -> tuple[float, float]:
    """(objective(a) - objective(b), its jackknife standard error) for two candidates run
    on the same seeds: how far the difference moves when one seed is left out."""
    n = len(a)
    d = objective(a) - objective(b)
    if n < 3 or len(b) != n or not math.isfinite(d):
        return d, math.inf
    loo = [objective(a[:i] + a[i + 1 :]) - objective(b[:i] + b[i + 1 :]) for i in range(n)]
    m = statistics.fmean(loo)
    return d, math.sqrt((n - 1) / n * sum((x - m) ** 2 for x in loo))


def better(a: list[RunMetrics], b: list[RunMetrics], z: float = Z_MOVE) -> bool:
    """Whether a fits Table 1 better than b by more than z jackknife errors (same seeds)."""
    d, se = jackknife_se(a, b)
    if not math.isfinite(objective(b)):
        return math.isfinite(objective(a))
    return d < 0 and -d > z * se


Scored = tuple[float, Candidate, list[RunMetrics]]
Evaluate = Callable[[list[Candidate], tuple[int, ...]], list[list[RunMetrics]]]


def batch_evaluator(
    base: ExperimentConfig, progress: Callable[[int], None] | None = None
) -> Evaluate:
    """Candidates x seeds through the parallel kernel, in chunks so progress shows."""

    def run(cands: list[Candidate], seeds: tuple[int, ...]) -> list[list[RunMetrics]]:
        out: list[list[RunMetrics]] = []
        n = len(seeds)
        per_batch = max(1, 160 // n)
        for i in range(0, len(cands), per_batch):
            chunk = cands[i : i + per_batch]
            cfgs, scales = [], []
            for c in chunk:
                cfg, z = apply(base, c)
                for s in seeds:
                    cfgs.append(cfg.replace(run__seed=s))
                    scales.append(z)
            flat = simulate_batch(cfgs, scales)
            out += [flat[k * n : (k + 1) * n] for k in range(len(chunk))]
            if progress:
                progress(len(chunk))
        return out

    return run


@dataclass
class ReadingFit:
    """What the search found for one reading."""

    reading: str
    best: Candidate
    score: float  # over SEEDS + CONFIRM_SEEDS
    metrics: list[RunMetrics]  # of the best, every seed
    windows: dict[str, tuple[float, ...]]  # the grid explored per dimension
    at_limit: list[str]  # dimensions whose best is at the end of its ladder
    flat: dict[str, float]  # per block: objective range over the block's final grid
    confirmed: list[Scored] = field(default_factory=list)
    screened: list[Scored] = field(default_factory=list)
    fit_point: Candidate | None = None  # the best fit where ``best`` is an upper limit
    fit_score: float = math.nan


class Search:
    """The block search of one reading (see the module docstring)."""

    def __init__(self, reading: str, evaluate: Evaluate) -> None:
        self.reading = reading
        self.evaluate = evaluate
        self.windows = {k: tuple(v) for k, v in WINDOWS[reading].items()}
        self.cache: dict[Candidate, list[RunMetrics]] = {}
        self.blocks = BLOCKS[reading] + SHARED_BLOCKS

    def _scores(self, cands: list[Candidate]) -> list[float]:
        todo = [c for c in dict.fromkeys(cands) if c not in self.cache]
        if todo:
            for c, ms in zip(todo, self.evaluate(todo, SEEDS), strict=True):
                self.cache[c] = ms
        return [objective(self.cache[c]) for c in cands]

    def _grid(self, center: Candidate, dims: tuple[str, ...]) -> list[Candidate]:
        vals = [self.windows[d] for d in dims]
        return [
            moved(center, **dict(zip(dims, combo, strict=True)))
            for combo in itertools.product(*vals)
        ]

    def _widen(self, best: Candidate, dims: tuple[str, ...]) -> bool:
        """Extend each window whose end the best point sits on; False if none could be."""
        grew = False
        for d in dims:
            w = self.windows[d]
            lad = ladder(self.reading, d)
            v = getattr(best, d)
            i = lad.index(v)
            if v == min(w) and i > 0:
                self.windows[d] = (lad[i - 1], *w)
                grew = True
            if v == max(w) and i + 1 < len(lad):
                self.windows[d] = (*self.windows[d], lad[i + 1])
                grew = True
        return grew

    def _steps(self, a: Candidate, b: Candidate, dims: tuple[str, ...]) -> int:
        """How many ladder steps apart two points are in ``dims``."""
        return sum(
            abs(
                ladder(self.reading, d).index(getattr(a, d))
                - ladder(self.reading, d).index(getattr(b, d))
            )
            if getattr(b, d) in ladder(self.reading, d)
            else 1
            for d in dims
        )

    def _pick(self, grid: list[Candidate], center: Candidate, dims: tuple[str, ...]) -> Candidate:
        """Of the grid points the grid's best does not beat significantly, the one nearest
        ``center``: a dimension the objective does not see is left where it was, instead
        of following the best point's noise (or its ties) to an edge."""
        scores = self._scores(grid)
        best = grid[min(range(len(grid)), key=scores.__getitem__)]
        close = [g for g in grid if not better(self.cache[best], self.cache[g])]
        return min(close, key=lambda g: (self._steps(g, center, dims), objective(self.cache[g])))

    def block(self, center: Candidate, dims: tuple[str, ...]) -> Candidate:
        """The block's grid around ``center``, widened until the point it picks is inside;
        that point if it is significantly better than ``center``, else ``center``."""
        while True:
            grid = self._grid(center, dims)
            pick = self._pick(grid, center, dims)
            if not self._widen(pick, dims):
                break
        self._scores([center])
        return pick if better(self.cache[pick], self.cache[center]) else center

    def run(self) -> Candidate:
        best = START[self.reading]
        for _ in range(MAX_SWEEPS):
            before = best
            for dims in self.blocks:
                best = self.block(best, dims)
            if best == before:
                break
        return best

    def at_limit(self, best: Candidate) -> list[str]:
        out = []
        for dims in self.blocks:
            for d in dims:
                lad = ladder(self.reading, d)
                if len(self.windows[d]) > 1 and getattr(best, d) in (lad[0], lad[-1]):
                    out.append(d)
        return out

    def flatness(self, best: Candidate) -> dict[str, float]:
        """Per block, the objective's range over the block's final grid around ``best``
        (already run: the windows only grew): how strongly Table 1 pins that block."""
        out = {}
        for dims in self.blocks:
            s = [x for x in self._scores(self._grid(best, dims)) if math.isfinite(x)]
            out["+".join(dims)] = (max(s) - min(s)) if s else math.nan
        return out


def fit_reading(reading: str, evaluate: Evaluate) -> ReadingFit:
    """Search one reading, confirm its best few on fresh seeds."""
    search = Search(reading, evaluate)
    best = search.run()
    screened = sorted(
        ((objective(ms), c, ms) for c, ms in search.cache.items()), key=lambda t: t[0]
    )
    # The search's point and the screen's best others, again on fresh seeds; the point
    # stays unless another beats it significantly over all the seeds.
    mine = (objective(search.cache[best]), best, search.cache[best])
    others = [t for t in screened if math.isfinite(t[0]) and t[1] != best]
    top = [mine, *others[: N_CONFIRM - 1]]
    more = evaluate([c for _, c, _ in top], CONFIRM_SEEDS)
    confirmed = [
        (objective(ms + extra), c, ms + extra) for (_, c, ms), extra in zip(top, more, strict=True)
    ]
    chosen_t = confirmed[0]
    for t in sorted(confirmed[1:], key=lambda t: t[0]):
        if better(t[2], chosen_t[2]):
            chosen_t = t
            break
    confirmed = [chosen_t] + sorted((t for t in confirmed if t is not chosen_t), key=lambda t: t[0])
    score, chosen, ms = chosen_t
    fit = ReadingFit(
        reading=reading,
        best=chosen,
        score=score,
        metrics=ms,
        windows=dict(search.windows),
        at_limit=search.at_limit(chosen),
        flat=search.flatness(best),
        confirmed=confirmed,
        screened=[t for t in screened if t[1] not in {c for _, c, _ in top}],
    )
    if reading in UPPER_LIMIT:
        _upper_limit(fit, UPPER_LIMIT[reading], search, evaluate)
    return fit


def _upper_limit(fit: ReadingFit, dim: str, search: Search, evaluate: Evaluate) -> None:
    """Move ``fit.best`` up ``dim``'s ladder while the fit is not significantly worse than
    at the best point, over all the seeds."""
    best_ms = fit.metrics
    fit.fit_point, fit.fit_score = fit.best, fit.score
    for v in ladder(fit.reading, dim):
        if v <= getattr(fit.fit_point, dim):
            continue
        c = moved(fit.fit_point, **{dim: v})
        ms = search.cache.get(c) or evaluate([c], SEEDS)[0]
        ms = ms + evaluate([c], CONFIRM_SEEDS)[0]
        if better(best_ms, ms):
            break
        fit.best, fit.score, fit.metrics = c, objective(ms), ms
    fit.at_limit = search.at_limit(fit.best)


def fit_all(
    base: ExperimentConfig,
    readings: Sequence[str] = READING_KINDS,
    progress: Callable[[int], None] | None = None,
    evaluate: Evaluate | None = None,
) -> list[ReadingFit]:
    """Every reading, best fit first."""
    ev = evaluate or batch_evaluator(base, progress)
    return sorted((fit_reading(r, ev) for r in readings), key=lambda f: f.score)


def calibrate(
    base: ExperimentConfig,
    grid: object = None,
    progress: Callable[[int], None] | None = None,
    evaluate: Evaluate | None = None,
) -> list[Scored]:
    """The face ``quadmrac calibrate`` prints: each reading's point (its confirmed best, or
    for "both" the upper limit, over SEEDS + CONFIRM_SEEDS), best reading first, then the
    other confirmed candidates, then the rest of the screen (over SEEDS). ``grid`` is
    unused (the search builds its grids). ``progress`` gets the candidates run, and at the
    end what is left of :func:`n_candidates`, so a bar with that total ends full."""
    done = [0]

    def count(n: int) -> None:
        done[0] += n
        if progress:
            progress(n)

    fits = fit_all(base, progress=count, evaluate=_counted(evaluate, count) if evaluate else None)
    if progress and done[0] < n_candidates():
        progress(n_candidates() - done[0])
    head = sorted(((f.score, f.best, f.metrics) for f in fits), key=lambda t: t[0])
    rest = sorted((t for f in fits for t in f.confirmed if t[1] != f.best), key=lambda t: t[0])
    screen = sorted((t for f in fits for t in f.screened), key=lambda t: t[0])
    return head + rest + screen


def _counted(evaluate: Evaluate, count: Callable[[int], None]) -> Evaluate:
    """``evaluate`` reporting its candidates to ``count`` (as batch_evaluator does)."""

    def run(cands: list[Candidate], seeds: tuple[int, ...]) -> list[list[RunMetrics]]:
        out = evaluate(cands, seeds)
        count(len(cands))
        return out

    return run


def n_candidates(grid: object = None) -> int:
    """An upper estimate of the candidates :func:`calibrate` runs (its progress bar's total;
    the widening makes the exact count known only at the end): three sweeps of every
    reading's first grids, the confirmations and the upper-limit scan. The calibration of
    2026-12-15 ran 312 of these 489."""
    total = 0
    for r in READING_KINDS:
        w = WINDOWS[r]
        total += 3 * sum(math.prod(len(w[d]) for d in dims) for dims in BLOCKS[r] + SHARED_BLOCKS)
        total += N_CONFIRM
    return total + 2 * len(ladder("both", "zeta_eq"))


# The best point of each reading, from `quadmrac calibrate` (docs/reproduction.md gives its
# output and date); configs/paper.toml holds CHOSEN's (tests/test_reproduce.py checks it).
# `quadmrac reproduce` runs Tables 1-5 under each of them.
READINGS: dict[str, Candidate] = {
    "sensor": START["sensor"],
    "zeta_angle": dataclasses.replace(
        START["zeta_angle"],
        noise_eq=0.14,
        yaw_scale=0.6,
        sample_ms=0.2,
        zeta_hold_s=0.1,
        amplitude_rad=0.00625,
        yaw_amplitude_rad=0.025,
        period_s=100.0,
        jr_kgm2=1e-5,
        kappa=4.4e-7,
    ),
    "zeta_rate": dataclasses.replace(
        START["zeta_rate"],
        noise_eq=4.0,
        yaw_scale=1.0,
        sample_ms=0.2,
        zeta_hold_s=0.3,
        amplitude_rad=0.025,
        yaw_amplitude_rad=0.0125,
        period_s=100.0,
    ),
    "both": dataclasses.replace(START["both"], zeta_eq=0.02),
}
CHOSEN = "sensor"


def summary(ms: list[RunMetrics]) -> dict[str, dict[str, float]]:
    """Per axis and number (e, theta): the seed mean, sd, and where the paper's single run
    falls among the seeds (the share of seeds below it)."""
    out: dict[str, dict[str, float]] = {}
    for ax in TABLE1:
        for key, attr in (("e", "e_norm_discrete"), ("theta", "theta_err_norm_discrete")):
            v = [getattr(m.axes[ax], attr) for m in ms]
            p = TABLE1[ax][key]
            out[f"{ax}.{key}"] = {
                "paper": p,
                "mean": statistics.fmean(v),
                "sd": statistics.stdev(v) if len(v) > 1 else 0.0,
                "ratio": statistics.fmean(v) / p,
                "paper_rank": sum(x < p for x in v) / len(v),
            }
    return out


def _main() -> None:  # pragma: no cover - a report over minutes of runs
    import sys
    import time

    from tqdm import tqdm

    from quadmrac_offboard.common.config import load_config

    base = load_config(sys.argv[1] if len(sys.argv) > 1 else None)
    t0 = time.perf_counter()
    with tqdm(
        total=n_candidates(), desc="calibrate", unit="cand", disable=not sys.stderr.isatty()
    ) as bar:
        fits = fit_all(base, progress=bar.update)
    print(
        f"calibration: {time.perf_counter() - t0:.0f} s, Table 1 only; objective over "
        f"seeds {SEEDS[0]}-{CONFIRM_SEEDS[-1]}"
    )
    for f in fits:
        print(f"\n== {f.reading}: objective {f.score:.4f}")
        print(f"   best: {f.best.short()}")
        print(f"   {f.best}")
        print(f"   at a ladder end: {', '.join(f.at_limit) or 'none'}")
        print("   grid explored: " + "; ".join(f"{k} {v}" for k, v in f.windows.items()))
        print(
            "   objective range per block: " + ", ".join(f"{k} {v:.3f}" for k, v in f.flat.items())
        )
        for k, s in summary(f.metrics).items():
            print(
                f"   {k:11s} model {s['mean']:8.3f} ± {s['sd']:6.3f}  paper {s['paper']:8.4f}"
                f"  ratio {s['ratio']:.3f}  paper above {100 * s['paper_rank']:.0f} % of seeds"
            )
        for sc, c, _ in f.confirmed[1:]:
            print(f"   runner-up {sc:.4f}: {c.short()}")


if __name__ == "__main__":  # pragma: no cover
    _main()
