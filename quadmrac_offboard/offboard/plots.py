"""Plots of a flight from its trace (control/trace.py's columns): tracking (measured beside
true attitude where the vehicle reported it), errors against Theorem 1's bound c1, Θ̂
against the ideal Θ with ‖Θ̃‖ against c2, and the controller's outputs in their units."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from quadmrac_offboard.results import read_trace_csv as read_trace

AXES = ("roll", "pitch", "yaw")
ANGLES = {"roll": ("phi", r"\phi"), "pitch": ("theta", r"\theta"), "yaw": ("psi", r"\psi")}
# In the paper's model (9)-(12) τx and τy are multiplied by the arm length l: they are
# differential thrusts (N); τz is a torque (N·m).
OUTPUT_LABELS = {
    "actuator": (r"$F$ (N)", r"$\tau_x$ (N)", r"$\tau_y$ (N)", r"$\tau_z$ (N$\cdot$m)"),
    "attitude": (r"$F$ (N)", r"$\tau_x$ (N)", r"$\tau_y$ (N)", r"$\tau_z$ (N$\cdot$m)"),
    "rates": (
        r"$F$ (N)",
        r"$\dot\phi_{cmd}$ (rad/s)",
        r"$\dot\theta_{cmd}$ (rad/s)",
        r"$\dot\psi_{cmd}$ (rad/s)",
    ),
}


def _axis_info(summary: dict[str, Any] | None, ax: str, key: str) -> float | None:
    if not summary:
        return None
    v = summary.get("axes", {}).get(ax, {}).get(key)
    return float(v) if v is not None else None


def demo_plots(
    trace_path: str | Path,
    out: Path,
    summary: dict[str, Any] | None = None,
    fmt: str = "png",
    dpi: float = 150,
) -> list[Path]:
    """The demo's four figures of a flight's trace, in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # loaded once here, before the workers fork

    tr = read_trace(trace_path)
    if not tr or len(tr["t_s"]) == 0:
        return []
    jobs = [
        (_tracking_figure, tr, out / f"demo_tracking.{fmt}", summary, dpi),
        (_errors_figure, tr, out / f"demo_errors.{fmt}", summary, dpi),
        (_theta_hat_of_flight, tr, out / f"demo_theta_hat.{fmt}", summary, dpi),
        (_outputs_figure, tr, out / f"demo_outputs.{fmt}", summary, dpi),
    ]
    return _render(jobs)


Job = tuple[Any, dict[str, np.ndarray], Path, "dict[str, Any] | None", float]


def _run_job(job: Job) -> Path:
    figure, tr, path, summary, dpi = job
    return Path(figure(tr, path, summary, dpi))


def _render(jobs: list[Job]) -> list[Path]:
    """Each figure drawn and saved by one of two forked workers where the platform forks
    (Agg draws the same pixels in any process: the files are the same). The demo's four
    took 3.0 s one after the other, 2.0-2.2 s so. Elsewhere, in a process with threads,
    or if the workers cannot start: one after the other here."""
    import multiprocessing as mp
    import threading
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    # Fork on Linux only (macOS offers fork, but its system libraries may have started
    # threads) and only a single-threaded process (the CLI's): a thread holding a lock at
    # the fork would leave it held in the child.
    forks = (
        sys.platform.startswith("linux")
        and "fork" in mp.get_all_start_methods()
        and threading.active_count() == 1
    )
    if len(jobs) > 1 and (os.cpu_count() or 1) > 1 and forks:
        sys.stdout.flush()  # what is buffered would be written again by each child
        sys.stderr.flush()
        try:
            with ProcessPoolExecutor(2, mp_context=mp.get_context("fork")) as pool:
                return list(pool.map(_run_job, jobs))
        except (OSError, BrokenProcessPool):
            pass  # no processes to be had (a limit, a sandbox): draw them here
    return [_run_job(j) for j in jobs]


def _tracking_figure(
    tr: dict[str, np.ndarray], path: Path, summary: dict[str, Any] | None, dpi: float
) -> Path:
    import matplotlib.pyplot as plt

    t = tr["t_s"]
    has_truth = bool(np.isfinite(tr["true_phi"]).any())
    fig, ax = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    for i, a in enumerate(AXES):
        col, sym = ANGLES[a]
        ax[i].plot(t, tr[col], lw=0.4, color="0.65", label="measured (what the controller saw)")
        if has_truth:
            ax[i].plot(t, tr[f"true_{col}"], lw=1.0, color="C0", label="true (the plant)")
        ax[i].plot(t, tr[f"xm_{a}"], lw=1.2, color="C1", label=r"reference model $x_m$")
        ax[i].plot(t, tr[f"r_{a}"], lw=1.0, ls="--", color="k", label="command $r$")
        ax[i].set_ylabel(f"${sym}$ (rad)")
        ax[i].grid(alpha=0.3)
    ax[3].plot(t, tr["z"], lw=1.0, label="altitude $z$")
    ax[3].plot(t, tr["r_z"], lw=1.0, ls="--", color="k", label="command")
    ax[3].set_ylabel("$z$ (m)")
    ax[3].set_xlabel("flight time (s)")
    ax[3].grid(alpha=0.3)
    ax[0].legend(loc="upper center", bbox_to_anchor=(0.5, 1.38), ncol=4, fontsize=8)
    ax[3].legend(loc="lower right", fontsize=8)
    fig.suptitle("Tracking over MAVLink")
    return _save(fig, path, dpi)


def _errors_figure(
    tr: dict[str, np.ndarray], path: Path, summary: dict[str, Any] | None, dpi: float
) -> Path:
    import matplotlib.pyplot as plt

    t = tr["t_s"]
    has_truth = bool(np.isfinite(tr["true_phi"]).any())
    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for i, a in enumerate(AXES):
        col, sym = ANGLES[a]
        ax[i].semilogy(
            t,
            np.maximum(tr[f"e_norm_{a}"], 1e-6),
            lw=0.5,
            color="0.5",
            label=r"$\|e\| = \|x - x_m\|$ (measured $x$)",
        )
        if has_truth:
            true_e = np.abs(_wrap(tr[f"true_{col}"] - tr[f"xm_{a}"]))
            ax[i].semilogy(
                t,
                np.maximum(true_e, 1e-6),
                lw=0.8,
                color="C0",
                label=f"true angle error $|{sym} - {sym}_m|$",
            )
        c1 = _axis_info(summary, a, "c1")
        if c1 is not None:
            ax[i].axhline(c1, color="C3", ls="--", lw=1.0, label=f"$c_1$ = {c1:.3g} (Theorem 1)")
        ax[i].set_ylabel(f"{a} (rad)")
        ax[i].grid(alpha=0.3, which="both")
        ax[i].legend(loc="lower right", fontsize=7)
    ax[2].set_xlabel("flight time (s)")
    fig.suptitle(r"Tracking error per axis against the ultimate bound $c_1$")
    return _save(fig, path, dpi)


def _theta_hat_of_flight(
    tr: dict[str, np.ndarray], path: Path, summary: dict[str, Any] | None, dpi: float
) -> Path:
    title = "Adaptive parameter estimates"
    return theta_hat_figure(tr["t_s"], tr, "flight time (s)", title, path, dpi, summary)


def _outputs_figure(
    tr: dict[str, np.ndarray], path: Path, summary: dict[str, Any] | None, dpi: float
) -> Path:
    import matplotlib.pyplot as plt

    t = tr["t_s"]
    output = str(summary.get("output", "actuator")) if summary else "actuator"
    labels = OUTPUT_LABELS.get(output, OUTPUT_LABELS["actuator"])
    fig, ax = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
    for i, c in enumerate(("u_f", "u_tx", "u_ty", "u_tz")):
        ax[i].plot(t, tr[c], lw=0.4)
        ax[i].set_ylabel(labels[i])
        ax[i].grid(alpha=0.3)
    ax[3].set_xlabel("flight time (s)")
    fig.suptitle(f"Controller outputs ({output} output, before normalising)")
    return _save(fig, path, dpi)


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.asarray((a + np.pi) % (2.0 * np.pi) - np.pi)


def theta_hat_figure(
    t: np.ndarray,
    cols: dict[str, np.ndarray],
    xlabel: str,
    title: str,
    path: Path,
    dpi: float = 150,
    summary: dict[str, Any] | None = None,
) -> Path:
    """Θ̂ of the three axes against time (columns theta_hat_roll/pitch/yaw), saved; with a
    summary, the ideal Θ beside each and a second panel of |Θ̃| = |Θ̂ - Θ| against c2."""
    import matplotlib.pyplot as plt

    bounds = summary is not None and _axis_info(summary, "roll", "theta_ideal") is not None
    fig, axs = plt.subplots(2 if bounds else 1, 1, figsize=(10, 7 if bounds else 4), sharex=True)
    top = axs[0] if bounds else axs
    for k, a in enumerate(AXES):
        top.plot(t, cols[f"theta_hat_{a}"], lw=1.0, color=f"C{k}", label=rf"$\hat\Theta$ {a}")
        ideal = _axis_info(summary, a, "theta_ideal")
        if ideal is not None:
            top.axhline(ideal, color=f"C{k}", ls="--", lw=0.8, label=rf"$\Theta$ {a} (ideal)")
    top.set_ylabel(r"$\hat\Theta$")
    top.grid(alpha=0.3)
    top.legend(loc="upper right", fontsize=7, ncol=2)  # "best" scans every point
    top.set_title(title)
    if bounds:
        low = axs[1]
        for k, a in enumerate(AXES):
            ideal = _axis_info(summary, a, "theta_ideal") or 0.0
            err = np.abs(cols[f"theta_hat_{a}"] - ideal)
            low.semilogy(
                t, np.maximum(err, 1e-8), lw=0.8, color=f"C{k}", label=rf"$|\tilde\Theta|$ {a}"
            )
            c2 = _axis_info(summary, a, "c2")
            if c2 is not None:
                low.axhline(c2, color=f"C{k}", ls=":", lw=1.0, label=f"$c_2$ {a} = {c2:.3g}")
        low.set_ylabel(r"$|\tilde\Theta| = |\hat\Theta - \Theta|$")
        low.grid(alpha=0.3, which="both")
        low.legend(loc="upper right", fontsize=7, ncol=2)
    (axs[-1] if bounds else axs).set_xlabel(xlabel)
    return _save(fig, path, dpi)


def _save(fig: object, path: Path, dpi: float = 150) -> Path:
    fig.tight_layout()  # type: ignore[attr-defined]
    fig.savefig(path, dpi=dpi)  # type: ignore[attr-defined]
    import matplotlib.pyplot as plt

    plt.close(fig)  # type: ignore[arg-type]
    return path
