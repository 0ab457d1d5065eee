"""Sweeps run for real: the batch runner against simulate/simulate_batch, the output
directory (resume, interrupt, a foreign sweep), the same rows from this process, a real
LocalCluster, a cluster that loses a worker mid-sweep, and a `dask scheduler` + `dask
worker` pair started as separate processes on loopback; the command line and the plots."""

from __future__ import annotations

import ast
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from quadmrac_offboard.cli import main
from quadmrac_offboard.common.config import load_config
from quadmrac_offboard.control.layout import AXES
from quadmrac_offboard.control.trace import TR_TRUE, TR_XM
from quadmrac_offboard.experiments.simulate import simulate, simulate_batch
from quadmrac_offboard.sweep.chunks import RunTask
from quadmrac_offboard.sweep.engine import local_cluster, run_plan
from quadmrac_offboard.sweep.plan import make_plan
from quadmrac_offboard.sweep.runners import BatchRunner, seeded, virtual_run
from quadmrac_offboard.sweep.spec import load_spec
from quadmrac_offboard.sweep.storage import SweepStoreError, read_results
from quadmrac_offboard.sweep.uncertainty import Uncertainty

REPO = Path(__file__).resolve().parent.parent

TINY = """
[sweep]
config = "paper.toml"
seeds = 2
chunk_runs = 2

[fixed]
"run.duration_s" = {duration}
"run.dt_s" = {dt}
"run.control_period_s" = {dt}

[grid]
"mrac.law" = ["emod", "sigma"]
"sensor.angle_std_rad" = [0.0, 0.05]

[random]
samples = 3
"uncertainty.inertia" = {{ low = -0.3, high = 0.3 }}
"""


def tiny(tmp: Path, duration: float = 2.0, dt: float = 0.001, name: str = "tiny.toml") -> Path:
    p = tmp / name
    p.write_text(TINY.format(duration=duration, dt=dt))
    return p


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The tiny sweep run in this process, without Dask: what every engine must match."""
    d = tmp_path_factory.mktemp("ref")
    spec = load_spec(tiny(d))
    run_plan(make_plan(spec), d / "out", scheduler="none")
    return read_results(d / "out", complete=True)


def test_batch_rows_are_the_batch_simulators_numbers() -> None:
    cfg = load_config().replace(
        run__duration_s=3.0,
        run__dt_s=0.001,
        run__control_period_s=0.001,
        sensor__angle_std_rad=0.05,
    )
    runner = BatchRunner()
    rows = [runner.run(RunTask(i, 0, s, i, cfg, Uncertainty(), None)) for i, s in enumerate((4, 9))]
    ms = simulate_batch([seeded(cfg, 4), seeded(cfg, 9)])
    for row, m in zip(rows, ms, strict=True):
        for ax in AXES:
            a = m.axes[ax]
            assert row[f"{ax}_e_rms"] == a.e_rms and row[f"{ax}_e_sup"] == a.e_sup
            assert row[f"{ax}_theta_err_l2"] == a.theta_err_l2
            assert row[f"{ax}_theta_hat_peak"] == a.theta_hat_max_abs
        assert row["altitude_e_rms"] == m.altitude_e_rms and row["diverged"] is False
    # The true tracking error: the traced true angle against the reference model, every
    # sweep.true_error_period_s (0.02 s: every other row of a 0.01 s trace).
    r = simulate(seeded(cfg, 9), record=True)
    assert cfg.metrics.record_period_s == 0.01
    for i, ax in enumerate(AXES):
        d = r.trace[::2, TR_TRUE + 2 * i] - r.trace[::2, TR_XM + 2 * i]
        assert rows[1][f"{ax}_true_e_rms"] == pytest.approx(np.sqrt(np.mean(d * d)), rel=1e-12)
        assert rows[1][f"{ax}_true_e_rms"] < 0.5 * rows[1][f"{ax}_e_rms"]  # noise hidden in e
    assert rows[1][f"{AXES[0]}_c2"] == r.bounds["roll"].c2
    off = BatchRunner().run(RunTask(1, 0, 9, 1, cfg, Uncertainty(), None), 0.0)
    assert np.isnan(off["true_e_rms"]) and off["roll_e_rms"] == rows[1]["roll_e_rms"]
    # An inertia error changes the flight, not the controller's design.
    off = runner.run(RunTask(0, 0, 9, 0, cfg, Uncertainty(inertia=0.4), None))
    assert off["roll_theta_ideal"] == rows[1]["roll_theta_ideal"]
    assert off["roll_e_rms"] != rows[1]["roll_e_rms"]


def test_resume_interrupt_and_a_foreign_directory(tmp_path: Path, reference: Any) -> None:
    spec = load_spec(tiny(tmp_path))
    plan = make_plan(spec)
    out = tmp_path / "out"
    seen: list[int] = []

    def stop_after_three(res: Any, _client: Any) -> None:
        seen.append(res.chunk)
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_plan(plan, out, scheduler="none", on_chunk=stop_after_three)
    assert len(list((out / "runs").glob("chunk-*.parquet"))) == 3
    assert not (out / "sweep.json").exists()
    (out / "runs" / ".chunk-000005.parquet.123.tmp").write_bytes(b"half a file")
    o = run_plan(make_plan(load_spec(tiny(tmp_path))), out, scheduler="none")
    assert (o.chunks_before, o.chunks_computed) == (3, len(plan.chunks) - 3)
    t = read_results(out, complete=True)
    assert t.equals(reference) and t.column("run").to_pylist() == list(range(plan.n_runs))
    assert not list((out / "runs").glob(".*"))
    again = run_plan(plan, out, scheduler="none")
    assert again.chunks_computed == 0 and read_results(out).equals(reference)
    other = make_plan(load_spec(tiny(tmp_path, duration=1.0, name="other.toml")))
    with pytest.raises(SweepStoreError, match="holds another sweep"):
        run_plan(other, out, scheduler="none")
    o = run_plan(other, out, scheduler="none", restart=True)
    assert o.chunks_computed == len(other.chunks)
    man = json.loads((out / "manifest.json").read_text())
    assert man["digest"] == other.digest and man["n_runs"] == other.n_runs


def test_a_local_cluster_gives_the_same_rows(tmp_path: Path, reference: Any) -> None:
    plan = make_plan(load_spec(tiny(tmp_path)))
    o = run_plan(plan, tmp_path / "out", scheduler="local", workers=2)
    assert o.workers == 2 and o.chunks_computed == len(plan.chunks)
    assert read_results(tmp_path / "out", complete=True).equals(reference)


def test_a_worker_killed_mid_sweep_loses_nothing_and_duplicates_nothing(tmp_path: Path) -> None:
    from distributed import Client

    # 5 kHz physics, 50 s: each chunk is some 0.1 s of work, so the kill lands mid-task.
    spec = load_spec(tiny(tmp_path, duration=50.0, dt=0.0002))
    plan = make_plan(spec)
    run_plan(plan, tmp_path / "ref", scheduler="none")
    killed: list[int] = []

    def kill_one(res: Any, client: Any) -> None:
        if not killed:
            pids = client.run(os.getpid)
            victim = next(pid for pid in pids.values() if f":{pid}" not in res.worker)
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    def lost(dask_scheduler: Any) -> list[str]:
        """Our tasks the scheduler took back from a worker that went away mid-task."""
        return [
            str(t.key)
            for t in dask_scheduler.transition_log
            if "quadmrac-sweep" in str(t.key) and t.start == "processing" and t.finish != "memory"
        ]

    # distributed's Client.__init__ has no annotations
    with local_cluster(2) as lc, Client(lc) as client:  # type: ignore[no-untyped-call]
        o = run_plan(plan, tmp_path / "out", client=client, on_chunk=kill_one)
        after = set(client.run(os.getpid).values())
        retried = client.run_on_scheduler(lost)
    assert killed and killed[0] not in after  # the nanny started a new worker
    assert retried, "the kill landed between tasks: nothing was retried"
    t = read_results(tmp_path / "out", complete=True)
    runs = t.column("run").to_pylist()
    assert runs == list(range(plan.n_runs)) and len(set(runs)) == len(runs)
    assert o.chunks_computed == len(plan.chunks)
    assert t.equals(read_results(tmp_path / "ref"))


@pytest.fixture
def external_cluster(tmp_path: Path) -> Iterator[str]:
    """`dask scheduler` and `dask worker`, two processes of their own, on loopback."""
    dask = Path(sys.executable).parent / "dask"
    sf = tmp_path / "scheduler.json"
    loop = ["--host", "127.0.0.1", "--no-dashboard", "--dashboard-address", "127.0.0.1:0"]
    procs = [
        subprocess.Popen(
            [dask, "scheduler", "--port", "0", "--scheduler-file", sf, *loop],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not sf.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(sf.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(
            subprocess.Popen(
                [dask, "worker", address, "--nthreads", "1", "--nworkers", "1", *loop],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
        )
        yield address
    finally:
        for p in reversed(procs):
            os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def test_an_existing_scheduler_and_worker_give_the_same_rows(
    tmp_path: Path, reference: Any, external_cluster: str
) -> None:
    out = tmp_path / "out"
    spec = tiny(tmp_path)
    assert (
        main(
            ["sweep", "--spec", str(spec), "--out", str(out), "-q", "--scheduler", external_cluster]
        )
        == 0
    )
    t = read_results(out, complete=True)
    assert t.equals(reference)
    workers = {json.loads(m)["worker"] for m in _chunk_workers(out)}
    assert len(workers) == 1 and os.getpid() not in {int(w.split(":")[-1]) for w in workers}


def _chunk_workers(out: Path) -> list[str]:
    import pyarrow.parquet as pq

    return [
        (pq.read_schema(f).metadata or {})[b"quadmrac"].decode()
        for f in sorted((out / "runs").glob("chunk-*.parquet"))
    ]


def test_command_line_and_heat_maps(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    spec = tiny(tmp_path)
    assert main(["sweep", "--spec", str(spec), "--out", str(out), "--scheduler", "none"]) == 0
    assert "24 runs in 12 chunks: 12 computed now" in capsys.readouterr().out
    assert main(["sweep", "--spec", str(spec), "--out", str(out), "--scheduler", "none"]) == 0
    assert "all done already" in capsys.readouterr().out
    assert (out / "spec.toml").read_text() == spec.read_text()
    assert main(["sweep", "plot", str(out), "--x", "sensor.angle_std_rad", "--y", "mrac.law"]) == 0
    files = sorted((out / "plots").glob("*.png"))
    assert len(files) == 2 and all(f.stat().st_size > 10_000 for f in files)
    assert main(["sweep", "plot", str(out), "--x", "mrac.nope"]) == 2
    assert main(["sweep", "plot", str(out), "--metric", "nope"]) == 2


def test_a_virtual_sweep_flies_link_faults(tmp_path: Path) -> None:
    p = tmp_path / "v.toml"
    p.write_text(
        textwrap.dedent(
            """
            [sweep]
            config = "fault_matrix.toml"
            runner = "virtual"
            [fixed]
            "run.duration_s" = 3.0
            "offboard.command_retries" = 30
            [grid]
            "faults.link.loss" = [0.0, 0.3]
            """
        )
    )
    plan = make_plan(load_spec(p))
    run_plan(plan, tmp_path / "out", scheduler="none")
    run_plan(plan, tmp_path / "dask", scheduler="local", workers=2)
    assert read_results(tmp_path / "dask").equals(read_results(tmp_path / "out"))
    t = read_results(tmp_path / "out", complete=True).to_pylist()
    assert [r["phase"] for r in t] == ["DONE", "DONE"] and not any(r["failed"] for r in t)
    assert t[0]["true_e_rms"] < 0.02 and t[1]["samples"] < t[0]["samples"]  # datagrams lost
    # plant uncertainty reaches the flight as plant events at arming
    task = plan.task(0).runs[0]
    heavy = virtual_run(RunTask(0, 0, task.seed, 0, task.cfg, Uncertainty(mass=0.3), None))
    assert heavy["altitude_e_rms"] > t[0]["altitude_e_rms"]


def test_dask_and_pyarrow_stay_inside_the_sweep_package() -> None:
    """Only quadmrac_offboard/sweep/ imports dask, and only inside functions (the core and
    `quadmrac --help` never load it); pyarrow is also read lazily."""
    for f in sorted((REPO / "quadmrac_offboard").rglob("*.py")):
        tree = ast.parse(f.read_text())
        top = {id(n) for n in tree.body}
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for n in names:
                root = n.split(".")[0]
                if root in ("dask", "distributed"):
                    assert "sweep" in f.parts, (f, n)
                if root in ("dask", "distributed", "pyarrow"):
                    assert id(node) not in top, (f, n)
    code = (
        "import sys; from quadmrac_offboard.cli import build_parser; build_parser(); "
        "import quadmrac_offboard.sweep.engine, quadmrac_offboard.sweep.plots; "
        "print(sorted(m for m in sys.modules "
        "if m.split('.')[0] in ('dask', 'distributed', 'pyarrow')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.slow
def test_ctrl_c_then_the_same_command_finishes_the_sweep(tmp_path: Path) -> None:
    """Ctrl-C (SIGINT to the command's process group, as a terminal sends it) mid-sweep:
    the command exits 130 with its cluster gone; the same command again redoes nothing that
    finished, and the dataset equals an uninterrupted run's."""
    spec = tiny(tmp_path, duration=50.0, dt=0.0002)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "quadmrac_offboard.cli", "sweep", "--spec", str(spec)]
    p = subprocess.Popen(
        [*cmd, "--out", str(out), "-q"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list((out / "runs").glob("chunk-*"))) < 2:
        time.sleep(0.02)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    deadline = time.monotonic() + 20  # no worker of its cluster is left behind
    while time.monotonic() < deadline:
        try:
            os.killpg(p.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.2)
    with pytest.raises(ProcessLookupError):
        os.killpg(p.pid, 0)
    before = len(list((out / "runs").glob("chunk-*.parquet")))
    assert 2 <= before < 12 and not (out / "sweep.json").exists()
    r = subprocess.run([*cmd, "--out", str(out), "-q"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"({before} done before)" in r.stdout
    run_plan(make_plan(load_spec(spec)), tmp_path / "ref", scheduler="none")
    assert read_results(out, complete=True).equals(read_results(tmp_path / "ref"))
