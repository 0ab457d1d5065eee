"""Plots of a flight from its trace CSV: tracking, errors, Θ̂ and torques."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadmrac_offboard.results import read_trace_csv as read_trace


def demo_plots(trace_path: str | Path, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = read_trace(trace_path)
    if not tr or len(tr["t_s"]) == 0:
        return []
    t = tr["t_s"]
    files = []
    axes = ("roll", "pitch", "yaw")
    ang = ("phi", "theta", "psi")

    fig, ax = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    for i, a in enumerate(axes):
        ax[i].plot(t, tr[ang[i]], lw=0.4, color="0.6", label="measured (noisy)")
        ax[i].plot(t, tr[f"xm_{a}"], lw=1.2, label="reference model xm")
        ax[i].plot(t, tr[f"r_{a}"], lw=1.0, ls="--", color="k", label="command r")
        ax[i].set_ylabel(f"{a} (rad)")
    ax[3].plot(t, tr["z"], lw=1.0, label="altitude z")
    ax[3].plot(t, tr["r_z"], lw=1.0, ls="--", color="k", label="command")
    ax[3].set_ylabel("z (m)")
    ax[3].set_xlabel("flight time (s)")
    ax[0].legend(loc="upper center", bbox_to_anchor=(0.5, 1.35), ncol=3, fontsize=8)
    ax[3].legend(loc="lower right", fontsize=8)
    fig.suptitle("Tracking over MAVLink (lockstep SITL)")
    files.append(_save(fig, out / "demo_tracking.png"))

    fig, ax = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for i, a in enumerate(axes):
        ax[i].plot(t, tr[f"e_norm_{a}"], lw=0.5)
        ax[i].set_ylabel(f"‖e‖ {a} (rad)")
    ax[2].set_xlabel("flight time (s)")
    fig.suptitle("Tracking error norm ‖xm − x‖ per axis")
    files.append(_save(fig, out / "demo_errors.png"))

    files.append(
        theta_hat_figure(
            t, tr, "flight time (s)", "Adaptive parameter estimates", out / "demo_theta_hat.png"
        )
    )

    fig, ax = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
    for i, (c, lab) in enumerate(
        (("u_f", "F (N)"), ("u_tx", "τx (N)"), ("u_ty", "τy (N)"), ("u_tz", "τz (N·m)"))
    ):
        ax[i].plot(t, tr[c], lw=0.4)
        ax[i].set_ylabel(lab)
    ax[3].set_xlabel("flight time (s)")
    fig.suptitle("Controller outputs sent as SET_ACTUATOR_CONTROL_TARGET (before normalising)")
    files.append(_save(fig, out / "demo_torques.png"))
    return files


def theta_hat_figure(
    t: np.ndarray, cols: dict[str, np.ndarray], xlabel: str, title: str, path: Path
) -> Path:
    """Θ̂ of the three axes against time (columns theta_hat_roll/pitch/yaw), saved."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 1, figsize=(10, 4))
    for a in ("roll", "pitch", "yaw"):
        ax.plot(t, cols[f"theta_hat_{a}"], lw=1.0, label=f"Θ̂ {a}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("Θ̂")
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def _save(fig: object, path: Path) -> Path:
    fig.tight_layout()  # type: ignore[attr-defined]
    fig.savefig(path, dpi=110)  # type: ignore[attr-defined]
    import matplotlib.pyplot as plt

    plt.close(fig)  # type: ignore[arg-type]
    return path
