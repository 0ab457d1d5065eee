"""Sweep throughput through Dask, side by side with the bare batch kernel, in one run:

    python benchmarks/bench_sweep.py [--runs 1000] [--repeats 3]

1. The same 1000 runs (50 s at 1 kHz, paper.toml, 10 values of σ x 100 seeds) through
   ``simulate_batch`` (the bare kernel, numba threads on every core) and through
   ``quadmrac sweep``'s engine on a LocalCluster of one worker per core (started and
   warmed once, as the kernel is warmed once): planning, tasks, rows back, every chunk's
   Parquet file written. Alternated, medians. Simulated seconds are counted as run (a
   diverged run counts to where it stopped), for both.
2. Scaling: the same sweep (``--scaling-runs``) on 1 worker and on 2, alternated, medians.
3. Scheduling cost: 1 - (the workers' time inside tasks) / (wall x workers).
4. The command itself, cold: ``quadmrac sweep --spec FILE --out DIR`` in a fresh process
   (imports, cluster start, kernel load on the workers, plan, run, files).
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
from pathlib import Path
from typing import Any

SPEC = """
[sweep]
name = "bench"
config = "paper.toml"
seeds = {seeds}

[fixed]
"run.duration_s" = 50.0
"run.dt_s" = 0.001
"run.control_period_s" = 0.001

[grid]
"mrac.sigma" = [0.05, 0.08, 0.1, 0.12, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5]
"""


def spec_file(d: Path, runs: int) -> Path:
    p = d / f"bench_{runs}.toml"
    p.write_text(SPEC.format(seeds=max(1, runs // 10)))
    return p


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
        spec = load_spec(spec_file(tmp, args.runs))
        t0 = time.perf_counter()
        plan = make_plan(spec)
        t_plan = time.perf_counter() - t0
        cfgs = []
        for r in range(plan.n_runs):
            p, seed, _ = plan.run_ref(r)
            cfgs.append(seeded(p.cfg, seed))
        print(
            f"{plan.n_runs} runs x 50 s at 1 kHz in {len(plan.chunks)} chunks; plan {t_plan:.2f} s"
        )
        simulate_batch(cfgs[:4])  # warm-up: the kernel's cache loaded
        kern: list[float] = []
        dask: list[float] = []
        dask_engine: list[float] = []
        overhead: list[float] = []
        with local_cluster() as lc, Client(lc) as client:
            client.run(warm_up)
            nw = len(client.scheduler_info()["workers"])
            for i in range(args.repeats):
                t0 = time.perf_counter()
                ms = simulate_batch(cfgs)
                wall = time.perf_counter() - t0
                kern.append(sum(m.t_end_s for m in ms) / wall)
                out = tmp / f"dask{i}"
                t0 = time.perf_counter()
                o = run_plan(make_plan(spec), out, client=client)
                wall = time.perf_counter() - t0
                dask.append(o.simulated_s / wall)
                dask_engine.append(o.simulated_s / o.engine_wall_s)
                overhead.append(1 - o.compute_s / (o.engine_wall_s * nw))
                shutil.rmtree(out)
                print(
                    f"  repeat {i + 1}: kernel {kern[-1]:8.0f}  dask {dask[-1]:8.0f} sim-s/wall-s "
                    f"(engine only {dask_engine[-1]:.0f}; sched+io {100 * overhead[-1]:.1f} %); "
                    f"load {os.getloadavg()[0]:.2f}"
                )
        k, d = statistics.median(kern), statistics.median(dask)
        print(
            f"bare batch kernel (simulate_batch, {os.cpu_count()} threads): {k:8.0f} "
            "sim-s per wall-s"
        )
        print(
            f"sweep through Dask, LocalCluster {nw} workers (plan + tasks + files): {d:8.0f} "
            f"sim-s per wall-s = {100 * d / k:.1f} % of the kernel"
        )
        print(
            f"  engine alone {statistics.median(dask_engine):.0f}; scheduling + I/O "
            f"{100 * statistics.median(overhead):.1f} % of the workers' wall time"
        )

        sspec = load_spec(spec_file(tmp, args.scaling_runs))
        rates: dict[int, list[float]] = {1: [], 2: []}
        clusters: dict[int, Any] = {}
        try:
            for n in (1, 2):
                lc = local_cluster(n)
                clusters[n] = (lc, Client(lc))
                clusters[n][1].run(warm_up)
            for i in range(args.repeats):
                for n in (1, 2):
                    out = tmp / f"scale{n}_{i}"
                    t0 = time.perf_counter()
                    o = run_plan(make_plan(sspec), out, client=clusters[n][1])
                    rates[n].append(o.simulated_s / (time.perf_counter() - t0))
                    shutil.rmtree(out)
        finally:
            for lc, cl in clusters.values():
                cl.close()
                lc.close()
        r1, r2 = statistics.median(rates[1]), statistics.median(rates[2])
        print(
            f"scaling, {sspec.n_runs} runs: 1 worker {r1:.0f}, 2 workers {r2:.0f} sim-s per "
            f"wall-s: x{r2 / r1:.2f} (runs {[round(x) for x in rates[1]]} / "
            f"{[round(x) for x in rates[2]]})"
        )

        out = tmp / "cli"
        t0 = time.perf_counter()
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
        )
        wall = time.perf_counter() - t0
        sim = plan.simulated_s()
        print(
            f"quadmrac sweep (fresh process, cold cluster), {plan.n_runs} runs: {wall:.1f} s "
            f"= {sim / wall:.0f} nominal sim-s per wall-s; load {os.getloadavg()[0]:.2f} at end"
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
