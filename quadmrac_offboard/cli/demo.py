"""``quadmrac demo``: ``quadmrac sim`` and ``quadmrac fly`` as two processes on loopback,
the paper's scenario flown over MAVLink, compared with the batch simulation of the same
configuration and seed."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from quadmrac_offboard.common.config import bundled_config_path, load_config, resolve_config
from quadmrac_offboard.common.errors import QuadmracError
from quadmrac_offboard.common.udp import free_udp_port
from quadmrac_offboard.control.layout import AXES
from quadmrac_offboard.control.trace import TR_TRUE, TRACE_COLUMNS
from quadmrac_offboard.results import read_trace_csv, write_trace_csv
from sim_bridge.server import TRUTH_COLUMNS

LOG = logging.getLogger(__name__)

METRICS = ("e_rms", "e_sup", "e_norm_discrete")


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "quadmrac_offboard.cli", *args]


def compare_with_batch(
    cfg_path: Path, summary: dict[str, Any], duration: float | None
) -> dict[str, Any]:
    """The batch simulation of the same config and seed, and the relative differences."""
    from quadmrac_offboard.experiments.simulate import simulate

    cfg = load_config(cfg_path)
    if duration is not None:
        cfg = cfg.replace(run__duration_s=duration)
    res = simulate(cfg, record=False).metrics
    out: dict[str, Any] = {"batch": {}, "rel_diff": {}}
    for ax in AXES:
        b = res.axes[ax]
        out["batch"][ax] = {m: getattr(b, m) for m in METRICS}
        out["batch"][ax]["theta_hat_final"] = b.theta_hat_final
        out["rel_diff"][ax] = {
            m: abs(summary["axes"][ax][m] - getattr(b, m)) / max(abs(getattr(b, m)), 1e-12)
            for m in METRICS
        }
    out["batch"]["altitude_e_rms"] = res.altitude_e_rms
    out["max_rel_diff"] = max(v for ax in AXES for v in out["rel_diff"][ax].values())
    return out


def print_table(summary: dict[str, Any]) -> None:
    cmp_ = summary.get("agreement")
    head = (
        f"{'axis':6} {'e_rms':>9} {'e_sup':>8} {'‖e‖':>8} {'Θ̂ final':>9} {'Θ ideal':>8} {'c1':>8}"
    )
    if cmp_:
        head += f" {'batch e_rms':>11} {'Δ max':>8}"
    print(head)
    for ax in AXES:
        a = summary["axes"][ax]
        line = (
            f"{ax:6} {a['e_rms']:9.5f} {a['e_sup']:8.4f} {a['e_norm_discrete']:8.3f} "
            f"{a['theta_hat_final']:9.4f} {a['theta_ideal']:8.4f} {a['c1']:8.4f}"
        )
        if cmp_:
            d = max(cmp_["rel_diff"][ax].values())
            line += f" {cmp_['batch'][ax]['e_rms']:11.5f} {100 * d:7.3f}%"
        print(line)
    alt = summary["altitude"]
    lat = summary["latency_us"]
    print(
        f"altitude e_rms {alt['e_rms']:.4f} m, final {alt['final_m']:.3f} m; "
        f"latency p50 {lat['p50']:.0f} µs, p99 {lat['p99']:.0f} µs"
    )


def merge_truth(trace_path: Path, truth_path: Path) -> int:
    """The vehicle's true state (``sim --truth``) into the flight trace's ``true_*``
    columns, matched on vehicle time; returns how many rows got it."""
    if not truth_path.is_file() or not trace_path.is_file():
        return 0
    tr = read_trace_csv(trace_path)
    truth = read_trace_csv(truth_path)
    if not tr or not truth or not len(truth["time_boot_ms"]):
        return 0
    at = {int(ms): i for i, ms in enumerate(truth["time_boot_ms"])}
    rows = np.column_stack([tr[c] for c in TRACE_COLUMNS])
    n = 0
    for k, tb in enumerate(tr["time_boot_s"]):
        j = at.get(round(tb * 1000))
        if j is None:
            continue
        n += 1
        for q, name in enumerate(TRUTH_COLUMNS[1:]):
            rows[k, TR_TRUE + q] = truth[name][j]
    write_trace_csv(trace_path, rows)
    return n


def _wait_for_controller(fly: subprocess.Popen[bytes]) -> bool:
    """Wait for the controller (a process of its own session: the terminal's Ctrl-C
    reaches only us). Each Ctrl-C or SIGTERM is passed on as one SIGINT: the first makes
    it land the vehicle and write what it flew, a second makes it exit at once. True if
    interrupted."""
    hits: list[int] = []

    def forward(signum: int, _frame: object) -> None:
        hits.append(signum)
        with contextlib.suppress(ProcessLookupError):
            fly.send_signal(signal.SIGINT)

    previous = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        fly.wait()
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    return bool(hits)


def run_demo(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = resolve_config(args.config) if args.config else bundled_config_path("demo.toml")
    cfg = load_config(cfg_path)  # fails here, with the field and file, before any process
    duration = args.duration if args.duration is not None else cfg.run.duration_s
    sim_port, ctl_port = free_udp_port(), free_udp_port()
    clock = "realtime" if args.realtime else "lockstep"
    faults: list[str] = []
    if getattr(args, "faults", None):
        from quadmrac_offboard.common.fault_profile import load_profile, resolve_profile

        path = resolve_profile(args.faults)
        profile = load_profile(path)  # fails here, naming the field, before any process
        if profile.has_link_faults and clock == "lockstep":
            # A lockstep vehicle waits for each setpoint: a lost or delayed datagram would
            # stall its clock rather than age its telemetry. Link faults are wall-clock faults.
            LOG.info("link faults: flying on the real-time clock")
            clock = "realtime"
        faults = ["--faults", str(path)]
    verbosity = ["-q"] if args.quiet else ["-v"] * args.verbose
    rt = ["--rt", args.rt or ("auto" if clock == "realtime" else "off")]
    vehicle_tlog, ctl_tlog = out / "vehicle.tlog", out / "controller.tlog"
    summary_path, trace_path = out / "summary.json", out / "trace.csv"
    truth_path = out / "vehicle_truth.csv"
    sim_cmd = _cli(
        "sim",
        "--bind",
        f"127.0.0.1:{sim_port}",
        "--remote",
        f"127.0.0.1:{ctl_port}",
        "--clock",
        clock,
        "--backend",
        args.backend,
        "--config",
        str(cfg_path),
        "--tlog",
        str(vehicle_tlog),
        "--truth",
        str(truth_path),
        "--report",
        str(out / "vehicle_report.json"),
        "-q",
        *rt,
        *faults,
    )
    fly_cmd = _cli(
        "fly",
        "--connect",
        f"udpin:127.0.0.1:{ctl_port}",
        "--config",
        str(cfg_path),
        "--tlog",
        str(ctl_tlog),
        "--summary",
        str(summary_path),
        "--trace",
        str(trace_path),
        "--duration",
        str(duration),
        *rt,
        *faults,
        *verbosity,
    )
    LOG.info("vehicle (%s plant, %s clock) and controller on 127.0.0.1", args.backend, clock)
    t0 = time.perf_counter()
    # The vehicle in a session of its own: a Ctrl-C at the terminal reaches the controller
    # (which lands the vehicle and writes what it flew), not the vehicle it is landing.
    sim = subprocess.Popen(
        sim_cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    interrupted = False
    try:
        fly = subprocess.Popen(fly_cmd, start_new_session=True)
        interrupted = _wait_for_controller(fly)
    finally:
        sim.terminate()
        try:
            _, sim_err = sim.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            sim.kill()
            _, sim_err = sim.communicate()
    wall = time.perf_counter() - t0
    if not summary_path.exists():
        raise QuadmracError(
            f"the controller wrote no summary (exit {fly.returncode}); simulator said: "
            f"{sim_err.strip()[-500:]}"
        )
    summary = json.loads(summary_path.read_text())
    summary["clock"] = clock
    summary["backend"] = args.backend
    summary["wall_s"] = wall
    summary["tlogs"] = [str(vehicle_tlog), str(ctl_tlog)]
    rep_path = out / "vehicle_report.json"
    if rep_path.exists():
        rep = json.loads(rep_path.read_text())
        summary["failsafes"] = summary.get("failsafes", []) + [
            e for e in rep.get("events", []) if e["kind"] == "offboard_lost"
        ]
        keys = ("rx_frames", "tx_frames", "rejected", "events", "failsafes", "vehicle_faults")
        summary["vehicle_report"] = {k: rep.get(k) for k in keys}
    summary["truth_rows"] = merge_truth(trace_path, truth_path)
    # The batch simulation is of the paper's plant: only that backend has a twin to agree with.
    comparable = (
        clock == "lockstep" and args.backend == "paper" and not cfg.command.csv and not faults
    )
    if not args.no_compare and comparable and summary.get("samples"):
        summary["agreement"] = compare_with_batch(cfg_path, summary, duration)
    summary_path.write_text(json.dumps(summary, indent=2) + "\n")
    print_table(summary)  # the results first: the figures take a few seconds more
    if "agreement" in summary:
        print(
            f"agreement with the batch run: largest relative difference "
            f"{100 * summary['agreement']['max_rel_diff']:.3f} %"
        )
    sys.stdout.flush()
    from quadmrac_offboard.offboard.plots import demo_plots

    figs = demo_plots(trace_path, out, summary, args.format, args.dpi)
    LOG.info("wrote %s, %d plots, tlogs in %s (%.1f s wall)", summary_path, len(figs), out, wall)
    if interrupted or summary.get("interrupted"):
        LOG.warning("interrupted: the outputs hold the flight up to the interruption")
        return 130
    if summary.get("error"):
        LOG.error("controller: %s", summary["error"])
        return 1
    if any(not math.isfinite(summary["axes"][ax]["e_rms"]) for ax in AXES):
        return 1
    return 0
