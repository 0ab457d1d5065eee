"""What travels to a worker and back: a chunk of runs, and its rows.

A chunk is a contiguous range of run numbers. Its size depends on the spec alone (never on
the cluster), so an interrupted sweep resumes with the same chunks on any number of
workers. The automatic size aims at about 1 s of one core's work per task while leaving
at least ``MIN_CHUNKS`` tasks to share out: Dask's own cost and this process's (the rows
back, the chunk's file) are then about 2.5 % of the work; at 0.25 s per task they were 5 %
(benchmarks/bench_sweep.py, docs/performance.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.fault_profile import FaultProfile
from quadmrac_offboard.sweep.uncertainty import Uncertainty

# One 1 kHz physics step of the batch kernel costs about 200 ns on this project's machine:
# 5 M steps is about 1 s (100 runs of 50 s at 1 kHz, 20 at 5 kHz).
TARGET_STEPS = 5_000_000
MIN_CHUNKS = 16


@dataclass(frozen=True)
class RunTask:
    """One run: its number, its point's number, the seed and its index in the seed list,
    and the point's config (``run.seed`` replaced by the runner), uncertainty and
    profile (virtual runner)."""

    run: int
    point: int
    seed: int
    seed_index: int
    cfg: ExperimentConfig
    uncertainty: Uncertainty
    profile: FaultProfile | None


@dataclass(frozen=True)
class ChunkTask:
    chunk: int
    runner: str
    runs: tuple[RunTask, ...]
    true_error_period_s: float = 0.02  # batch runner (0: no true error)
    token: str = ""  # the plan's digest and the chunk: names the task

    def __dask_tokenize__(self) -> object:
        """What Dask hashes for this argument: the plan's digest and the chunk number say
        it all (walking the configs inside took Dask 35 ms per task)."""
        return ("quadmrac-sweep-chunk", self.token or repr(self))


@dataclass(frozen=True)
class ChunkResult:
    """Rows (one per run, plain Python values) and the worker's time."""

    chunk: int
    rows: list[dict[str, Any]]
    compute_s: float  # wall time inside the task
    cpu_s: float  # the worker process's CPU time inside the task
    simulated_s: float
    worker: str


def chunk_size(runner: str, n_runs: int, steps_per_run: float, requested: int = 0) -> int:
    """Runs per chunk (``requested`` if > 0)."""
    if requested > 0:
        return requested
    if runner != "batch":
        return 1  # a virtual-clock flight is a second or more of work on its own
    size = max(1, round(TARGET_STEPS / max(steps_per_run, 1.0)))
    if n_runs >= MIN_CHUNKS:
        size = min(size, math.ceil(n_runs / MIN_CHUNKS))
    return max(1, min(size, n_runs))


def chunk_ranges(n_runs: int, size: int) -> list[tuple[int, int]]:
    return [(a, min(a + size, n_runs)) for a in range(0, n_runs, size)]
