"""Sweep throughput through Dask, side by side with the bare batch kernel, in one run:

    python benchmarks/bench_sweep.py [--runs 1000] [--repeats 3]

1. The same 1000 runs (50 s at 1 kHz, paper.toml, 10 values of σ x 100 seeds) through
   ``simulate_batch`` (the bare kernel: numba threads on every core, no true error) and
   through ``quadmrac sweep``'s engine on a LocalCluster of one worker per core (started and
   warmed once, as the kernel is warmed once): planning, tasks, rows back, every chunk's
   Parquet file written; once as the sweep is by default (the true tracking error sampled
   every 20 ms) and once with ``true_error_period_s = 0`` (the kernel's work exactly).
   Alternated, medians. Simulated seconds are counted as run (a diverged run counts to
   where it stopped), for all.
2. Scaling: the same sweep (``--scaling-runs``) on 1 worker and on 2, alternated, medians
   (each cluster and this process warmed with a 40-run sweep first).
3. The cost of scheduling: 1 - (the workers' CPU time inside tasks) / (the CPU time of
   the whole process tree: client, scheduler, nannies, workers).

This machine is shared: other processes take CPU at the same time (the load average is
printed). So every figure is given twice: per wall second (what was seen) and per CPU
second of this benchmark's own processes, read from /proc (what the code costs; a
2-core machine to itself would get at most twice that per wall second).
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

SPEC = """
[sweep]
name = "bench"
config = "paper.toml"
seeds = {seeds}
true_error_period_s = {period}

[fixed]
"run.duration_s" = 50.0
"run.dt_s" = 0.001
"run.control_period_s" = 0.001

[grid]
"mrac.sigma" = [0.05, 0.08, 0.1, 0.12, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5]
"""
TICK = os.sysconf("SC_CLK_TCK")


def spec_file(d: Path, runs: int, period: float = 0.02) -> Path:
    p = d / f"bench_{runs}_{period}.toml"
    p.write_text(SPEC.format(seeds=max(1, runs // 10), period=period))
    return p


def tree_cpu_s() -> float:
    """CPU seconds (user + system) of this process and every descendant alive now, plus
    what this process has reaped."""
    me = os.getpid()
    parent: dict[int, int] = {}
    cpu: dict[int, float] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as fh:
                f = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parent[int(d)] = int(f[1])
        cpu[int(d)] = (int(f[11]) + int(f[12])) / TICK
    total = 0.0
    for pid, c in cpu.items():
        p = pid
        while p not in (0, 1, me) and p in parent:
            p = parent[p]
        if p == me:
            total += c
    ru = os.times()
    return total + ru.children_user + ru.children_system


def measured(fn: Callable[[], float], tree: bool = True) -> tuple[float, float, float]:
    """(simulated s, wall s, CPU s) of one call: of the process tree, or (``tree`` false:
    the bare kernel) of this process alone, so the idle cluster beside it does not count."""
    clock = tree_cpu_s if tree else time.process_time
    c0, t0 = clock(), time.perf_counter()
    sim = fn()
    return sim, time.perf_counter() - t0, clock() - c0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--scaling-runs", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    import numba
    from distributed import Client

    from quadmrac_offboard.experiments.simulate import simulate_batch
    from quadmrac_offboard.sweep.engine import local_cluster, run_plan
    from quadmrac_offboard.sweep.plan import make_plan
    from quadmrac_offboard.sweep.runners import seeded, warm_up
    from quadmrac_offboard.sweep.spec import load_spec

    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}, numba {numba.__version__}, "
        f"load average {os.getloadavg()[0]:.2f} at start"
    )
    tmp = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    try:
        specs = {
            "sweep": load_spec(spec_file(tmp, args.runs)),
            "sweep, no true error": load_spec(spec_file(tmp, args.runs, 0.0)),
        }
        t0 = time.perf_counter()
        plan = make_plan(specs["sweep"])
        t_plan = time.perf_counter() - t0
        cfgs = []
        for r in range(plan.n_runs):
            p, seed, _ = plan.run_ref(r)
            cfgs.append(seeded(p.cfg, seed))
        print(
            f"{plan.n_runs} runs x 50 s at 1 kHz in {len(plan.chunks)} chunks; plan {t_plan:.2f} s"
        )
        simulate_batch(cfgs[:4])  # warm-up: the kernel's cache loaded
        res: dict[str, list[tuple[float, float, float]]] = {"kernel": []}
        res.update({k: [] for k in specs})
        overhead: list[float] = []
        # distributed's Client.__init__ has no annotations
        with local_cluster() as lc, Client(lc) as client:  # type: ignore[no-untyped-call]
            client.run(warm_up)
            # warm-up of this process's side too (pyarrow's first file, the first tasks)
            run_plan(make_plan(load_spec(spec_file(tmp, 40))), tmp / "warm", client=client)
            nw = len(client.scheduler_info()["workers"])
            for i in range(args.repeats):
                res["kernel"].append(
                    measured(lambda: sum(m.t_end_s for m in simulate_batch(cfgs)), tree=False)
                )
                for name, spec in specs.items():
                    out = tmp / f"dask{i}"
                    box: dict[str, Any] = {}

                    def sweep(
                        spec: Any = spec, out: Path = out, box: dict[str, Any] = box
                    ) -> float:
                        box["o"] = run_plan(make_plan(spec), out, client=client)
                        return float(box["o"].simulated_s)

                    res[name].append(measured(sweep))
                    if name == "sweep":
                        overhead.append(1 - box["o"].cpu_s / res[name][-1][2])
                    shutil.rmtree(out)
                line = "  ".join(
                    f"{k} {v[-1][0] / v[-1][1]:6.0f} ({v[-1][0] / v[-1][2]:5.0f}/cpu-s)"
                    for k, v in res.items()
                )
                print(f"  repeat {i + 1}: {line}; load {os.getloadavg()[0]:.2f}")

        def wall(k: str) -> float:
            return statistics.median(s / w for s, w, _ in res[k])

        def cpu(k: str) -> float:
            return statistics.median(s / c for s, _, c in res[k])

        print(f"\nsim-s per wall-s (medians of {args.repeats}), and per CPU-s of our processes:")
        for k in res:
            print(
                f"  {k:22s} {wall(k):8.0f} per wall-s = {100 * wall(k) / wall('kernel'):5.1f} % "
                f"of the kernel;  {cpu(k):6.0f} per CPU-s = {100 * cpu(k) / cpu('kernel'):5.1f} %"
            )
        print(
            f"  CPU outside the tasks (client, scheduler, nannies, workers idle): "
            f"{100 * statistics.median(overhead):.1f} % of the sweep's CPU, {nw} workers"
        )

        sspec = load_spec(spec_file(tmp, args.scaling_runs))
        rates: dict[int, list[tuple[float, float, float]]] = {1: [], 2: []}
        clusters: dict[int, Any] = {}
        try:
            for n in (1, 2):
                lc = local_cluster(n)
                clusters[n] = (lc, Client(lc))  # type: ignore[no-untyped-call]
                clusters[n][1].run(warm_up)
                warm = make_plan(load_spec(spec_file(tmp, 40)))
                run_plan(warm, tmp / f"warm{n}", client=clusters[n][1])
            for i in range(args.repeats):
                for n in (1, 2):
                    out = tmp / f"scale{n}_{i}"

                    def run_n(n: int = n, out: Path = out) -> float:
                        o = run_plan(make_plan(sspec), out, client=clusters[n][1])
                        return float(o.simulated_s)

                    rates[n].append(measured(run_n))
                    shutil.rmtree(out)
        finally:
            for lc, cl in clusters.values():
                cl.close()
                lc.close()
        w1, w2 = (statistics.median(s / w for s, w, _ in rates[n]) for n in (1, 2))
        c1, c2 = (statistics.median(s / c for s, _, c in rates[n]) for n in (1, 2))
        print(
            f"scaling, {sspec.n_runs} runs: 1 worker {w1:.0f}, 2 workers {w2:.0f} sim-s per "
            f"wall-s (x{w2 / w1:.2f}); per CPU-s {c1:.0f} and {c2:.0f} ({100 * c2 / c1:.0f} %)"
        )

        out = tmp / "cli"
        sim, wall_s, cpu_s = measured(
            lambda: (
                subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "quadmrac_offboard.cli",
                        "sweep",
                        "--spec",
                        str(spec_file(tmp, args.runs)),
                        "--out",
                        str(out),
                        "--quiet",
                    ],
                    check=True,
                    capture_output=True,
                ),
                plan.simulated_s(),
            )[1]
        )
        print(
            f"quadmrac sweep (fresh process, cold cluster), {plan.n_runs} runs: {wall_s:.1f} s "
            f"wall, {cpu_s:.1f} CPU-s = {sim / wall_s:.0f} nominal sim-s per wall-s; "
            f"load {os.getloadavg()[0]:.2f} at end"
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
