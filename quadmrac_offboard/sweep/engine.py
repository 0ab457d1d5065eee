"""Running a plan: in this process, on a local Dask cluster, or on an existing one.

``scheduler``:

- ``"local"`` (the default): a ``distributed.LocalCluster`` of one single-threaded worker
  process per core, bound to 127.0.0.1, dashboard off; closed when the sweep ends;
- ``"tcp://HOST:PORT"``: the scheduler of a cluster that is already running (``dask
  scheduler`` and ``dask worker`` on any machines with quadmrac installed); the same tasks;
- ``"none"``: every chunk in this process, one after another (no Dask at all).

A task is one chunk (:mod:`quadmrac_offboard.sweep.chunks`); its rows come back to this
process, which writes the chunk's file (:mod:`quadmrac_offboard.sweep.storage`) as each
one arrives. Chunks whose file exists are not sent again. A worker lost mid-task (killed,
out of memory, its machine gone) makes the scheduler run the task elsewhere (Dask's
``allowed-failures``, 3 by default); an exception inside a task is retried ``RETRIES``
times. Every run depends only on its config and seed, so the rows are the same whichever
worker computes them, and however the chunks are spread.
"""

from __future__ import annotations

import logging
import os
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from quadmrac_offboard.common.errors import QuadmracError
from quadmrac_offboard.sweep.chunks import ChunkResult, ChunkTask
from quadmrac_offboard.sweep.plan import Plan, make_plan
from quadmrac_offboard.sweep.runners import run_chunk, warm_up
from quadmrac_offboard.sweep.spec import SweepSpec
from quadmrac_offboard.sweep.storage import SweepStore

LOG = logging.getLogger(__name__)
RETRIES = 2
LOOPBACK = "127.0.0.1"

Progress = Callable[[int, int], None]  # (runs done, runs in the sweep)
OnChunk = Callable[[ChunkResult, Any], None]  # (the chunk's result, the Dask client or None)


@dataclass(frozen=True)
class SweepOutcome:
    out: Path
    n_runs: int
    n_chunks: int
    chunks_before: int  # chunks already done when this call started
    chunks_computed: int
    wall_s: float  # this call, from the plan to the last file
    engine_wall_s: float  # from the first task sent to the last file written
    compute_s: float  # the workers' wall time inside the computed chunks
    cpu_s: float  # the workers' CPU time inside them
    write_cpu_s: float  # this process's CPU time writing the chunks' files
    simulated_s: float  # simulated seconds of the computed chunks
    workers: int
    scheduler: str


def dask_installed() -> bool:
    """Whether the sweep extra is here (without importing it)."""
    import importlib.util

    return importlib.util.find_spec("distributed") is not None


def _dask() -> Any:
    try:
        import distributed
    except ImportError:  # pragma: no cover - the sweep extra is missing
        raise QuadmracError(
            "quadmrac sweep runs on Dask: pip install 'quadmrac[sweep]' (dask[distributed]), "
            "or --scheduler none to run in this process"
        ) from None
    return distributed


# What a local cluster of a few workers does not need, measured idle on 2 workers: 0.08
# CPU-s per second with Dask's defaults, 0.02 with these (the event loops' 20 ms tick, the
# memory monitor's 100 ms, the system monitor, the workers' statistical profiler). Set
# while the cluster and its client start (the workers take the config when spawned).
QUIET_CONFIG = {
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.worker.profile.enabled": False,
}


def local_cluster(workers: int | None = None) -> Any:
    """A LocalCluster of single-threaded worker processes on loopback, dashboard off."""
    distributed = _dask()
    import dask

    n = workers or os.cpu_count() or 1
    # The scheduler runs in this process: its INFO lines (workers joining and leaving)
    # would drown the command's own output.
    logging.getLogger("distributed").setLevel(logging.WARNING)
    with dask.config.set(QUIET_CONFIG):
        return distributed.LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host=LOOPBACK,
            dashboard_address=None,
            worker_dashboard_address=None,
            # The scheduler's HTTP endpoint (health checks) on loopback, any free port; the
            # dashboard itself is off.
            scheduler_kwargs={"dashboard": False, "dashboard_address": f"{LOOPBACK}:0"},
            silence_logs=logging.ERROR,
        )


@contextmanager
def dask_client(scheduler: str, workers: int | None = None) -> Iterator[Any]:
    """A connected Client: to a new LocalCluster (``"local"``) or to ``scheduler``."""
    distributed = _dask()
    import dask

    if scheduler == "local":
        with local_cluster(workers) as cluster:
            with dask.config.set(QUIET_CONFIG):
                client = distributed.Client(cluster)
            with client:
                yield client
        return
    address = scheduler if "://" in scheduler else f"tcp://{scheduler}"
    try:
        client = distributed.Client(address, timeout="15s")
    except (OSError, TimeoutError) as exc:
        raise QuadmracError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    try:
        try:
            client.wait_for_workers(1, timeout=60)
        except TimeoutError:
            raise QuadmracError(f"--scheduler {scheduler}: no worker joined in 60 s") from None
        yield client
    finally:
        client.close()


def _n_workers(client: Any) -> int:
    return len(client.scheduler_info().get("workers", {}))


def _in_process(tasks: list[ChunkTask]) -> Iterator[ChunkResult]:
    for t in tasks:
        yield run_chunk(t)


def _on_dask(client: Any, tasks: list[ChunkTask], digest: str) -> Iterator[ChunkResult]:
    distributed = _dask()
    # Keys unique to this submission: a key the scheduler still holds from an earlier
    # submission (released a moment ago, or another client's) would be shared with it,
    # and re-submitting a key being forgotten can leave its future waiting for ever.
    run_id = uuid.uuid4().hex[:8]
    futures = client.map(
        run_chunk,
        tasks,
        key=[f"quadmrac-sweep-{digest[:12]}-{run_id}-chunk-{t.chunk}" for t in tasks],
        retries=RETRIES,
    )
    try:
        # with_results: each result is fetched as its task ends, not on asking for it
        for fut, res in distributed.as_completed(futures, with_results=True, raise_errors=False):
            if fut.status == "error":
                exc = fut.exception()
                raise QuadmracError(f"sweep task {fut.key} failed: {exc!r}") from exc
            fut.release()
            yield res
    finally:
        client.cancel([f for f in futures if not f.done()])


def run_plan(
    plan: Plan,
    out: str | Path,
    scheduler: str = "local",
    workers: int | None = None,
    progress: Progress | None = None,
    on_chunk: OnChunk | None = None,
    restart: bool = False,
    warm: bool = True,
    client: Any = None,
) -> SweepOutcome:
    """Run the chunks of ``plan`` not yet in ``out`` (``client``: an open Dask client to
    use instead of ``scheduler``)."""
    t0 = time.perf_counter()
    store = SweepStore(out, plan)
    done = store.open(restart=restart)
    todo = [i for i in range(len(plan.chunks)) if i not in done]
    n_runs = plan.n_runs
    runs_done = sum(plan.chunks[i][1] - plan.chunks[i][0] for i in done)
    if progress:
        progress(runs_done, n_runs)
    compute = simulated = cpu = write = 0.0
    n_workers = 1
    t_engine = time.perf_counter()

    def consume(results: Iterator[ChunkResult], cl: Any) -> None:
        nonlocal runs_done, compute, simulated, cpu, write
        for res in results:
            meta = {"compute_s": res.compute_s, "cpu_s": res.cpu_s, "worker": res.worker}
            w0 = time.thread_time()
            store.write(res.chunk, res.rows, meta)
            write += time.thread_time() - w0
            compute += res.compute_s
            cpu += res.cpu_s
            simulated += res.simulated_s
            runs_done += len(res.rows)
            if progress:
                progress(runs_done, n_runs)
            if on_chunk:
                on_chunk(res, cl)

    tasks = [plan.task(i) for i in todo]
    label = scheduler
    if tasks:
        if client is not None:
            label = str(client.scheduler.address)
            n_workers = _n_workers(client)
            t_engine = time.perf_counter()
            consume(_on_dask(client, tasks, plan.digest), client)
        elif scheduler == "none":
            t_engine = time.perf_counter()
            consume(_in_process(tasks), None)
        else:
            with dask_client(scheduler, workers) as cl:
                n_workers = _n_workers(cl)
                if warm and plan.runner == "batch":
                    cl.run(warm_up)  # every worker loads the kernel before the clock starts
                LOG.info("%s: %d workers", cl.scheduler.address, n_workers)
                t_engine = time.perf_counter()
                consume(_on_dask(cl, tasks, plan.digest), cl)
    t_end = time.perf_counter()
    outcome = SweepOutcome(
        out=Path(out),
        n_runs=n_runs,
        n_chunks=len(plan.chunks),
        chunks_before=len(done),
        chunks_computed=len(tasks),
        wall_s=t_end - t0,
        engine_wall_s=t_end - t_engine,
        compute_s=compute,
        cpu_s=cpu,
        write_cpu_s=write,
        simulated_s=simulated,
        workers=n_workers,
        scheduler=label,
    )
    store.finish(
        {
            "n_runs": n_runs,
            "n_chunks": len(plan.chunks),
            "chunks_before": outcome.chunks_before,
            "chunks_computed": outcome.chunks_computed,
            "wall_s": outcome.wall_s,
            "compute_s": compute,
            "simulated_s": simulated,
            "workers": n_workers,
            "scheduler": label,
        }
    )
    return outcome


def run_sweep(spec: SweepSpec, out: str | Path, **kw: Any) -> SweepOutcome:
    """Plan ``spec`` and run it into ``out`` (keywords: :func:`run_plan`)."""
    return run_plan(make_plan(spec), out, **kw)
