"""Wall time of the full `quadmrac reproduce` (16 seeds per cell; target <= 60 s, issue 20).

Run: python benchmarks/bench_reproduce.py [--repeat 3]  (writes nothing; paste into
docs/performance.md). Times the whole command as a process (warm numba cache: the first,
compiling run is reported apart), then the same work in this process split into its parts:
the seeded batch runs of the paper's cells, the other readings' cells, the Jr/κ sweep and
the figures.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from quadmrac_offboard.common.config import load_config
from quadmrac_offboard.experiments import figures, paper


def _process(out: str) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "quadmrac_offboard.cli", "reproduce", "--out", out, "--quiet"],
        check=True,
        capture_output=True,
    )
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}; {paper.N_SEEDS} seeds per perturbed cell, "
        f"{len(paper.RUNS)} runs in the list"
    )
    with tempfile.TemporaryDirectory() as d:
        first = _process(d)
        ts = [_process(d) for _ in range(args.repeat)]
    print(f"quadmrac reproduce, first run      : {first:6.1f} s (compiles what is not cached)")
    print(
        f"quadmrac reproduce, warm cache     : {statistics.median(ts):6.1f} s median of "
        f"{len(ts)} ({', '.join(f'{t:.1f}' for t in ts)})"
    )
    base = load_config()
    parts: dict[str, float] = {}
    mark_t, mark_name = [time.perf_counter()], [""]

    def tick(name: str) -> None:
        now = time.perf_counter()
        if mark_name[0]:
            key = (
                "other readings"
                if "/" in mark_name[0]
                else ("Jr/κ sweep" if mark_name[0] == paper.SWEEP else "paper's cells and extras")
            )
            parts[key] = parts.get(key, 0.0) + now - mark_t[0]
        mark_t[0], mark_name[0] = now, name

    t0 = time.perf_counter()
    rep = paper.run_all(base, progress=tick)
    tick("")
    runs_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as d:
        t1 = time.perf_counter()
        figures.paper_figures(rep.results, Path(d))
        fig_s = time.perf_counter() - t1
    n = sum(len(v) for v in rep.seeds.values()) + sum(
        "/" in k and k.startswith(paper.SWEEP) for k in rep.results
    )
    print(f"in process: runs {runs_s:.1f} s ({n} runs of 50 s at 5 kHz), figures {fig_s:.1f} s")
    for k, v in parts.items():
        print(f"  {k:26s} {v:6.1f} s")


if __name__ == "__main__":
    main()
