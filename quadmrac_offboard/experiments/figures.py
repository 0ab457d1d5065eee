"""PNG figures analogous to the paper's Figs. 1-19 (matplotlib, no screen needed)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from quadmrac_offboard.control.layout import AXES
from quadmrac_offboard.experiments.simulate import RunResult

N_FIGURES = 20  # Figs. 1-19 and one supplement
FIG1_NOTE = (
    "full plant: Θ̂ also absorbs the gyroscopic term Jr ϖr (φ̇, θ̇), which the MRAC does not\n"
    "model, so it settles off Θ; without it Θ̂ -> Θ (supp01_theta_hat_nogyro.png)"
)

_ANGLE = {"roll": ("true_phi", "φ"), "pitch": ("true_theta", "θ"), "yaw": ("true_psi", "ψ")}
_TORQUE = {
    "roll": ("u_tx", "u1 = τx (N)"),
    "pitch": ("u_ty", "u2 = τy (N)"),
    "yaw": ("u_tz", "u3 = τz (N·m)"),
}


_SAVE: dict[str, Any] = {"fmt": "png", "dpi": 150}  # set by paper_figures for its figures


def _save(fig: Any, path: Path) -> Path:
    path = path.with_suffix("." + _SAVE["fmt"])
    fig.tight_layout()
    fig.savefig(path, dpi=_SAVE["dpi"])
    plt.close(fig)
    return path


def theta_hat(r: RunResult, title: str, path: Path, note: str = "") -> Path:
    fig, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    t = r.col("t_s")
    for ax, name in zip(axs, AXES, strict=True):
        ax.plot(t, r.col(f"theta_hat_{name}"), label="Θ̂ (estimate)")
        ax.axhline(r.metrics.axes[name].theta_ideal, color="k", ls="--", label="Θ (ideal)")
        ax.set_ylabel(f"Θ̂ {name}")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8, framealpha=0.6)
    if note:
        axs[-1].text(
            0.01,
            0.04,
            note,
            transform=axs[-1].transAxes,
            fontsize=7.5,
            va="bottom",
            bbox={"facecolor": "lightyellow", "alpha": 0.9},
        )
    axs[-1].set_xlabel("time (s)")
    axs[0].set_title(title)
    return _save(fig, path)


def tracking(r: RunResult, axis: str, title: str, path: Path) -> Path:
    col, sym = _ANGLE[axis]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    t = r.col("t_s")
    ax.plot(t, r.col(f"r_{axis}"), color="0.6", lw=1, label="command r")
    ax.plot(t, r.col(f"xm_{axis}"), "--", color="k", lw=1.2, label=f"reference model {sym}m")
    ax.plot(t, r.col(col), lw=1, label=f"response {sym}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(f"{sym} (rad)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    # below the axes: inside, it hides the square wave's edges
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.28), ncol=3, fontsize=8)
    return _save(fig, path)


def errors(r: RunResult, title: str, path: Path) -> Path:
    fig, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    t = r.col("t_s")
    for ax, name in zip(axs, AXES, strict=True):
        ax.plot(t, r.col(f"e_norm_{name}"), lw=0.8, label="‖e(t)‖")
        ax.set_ylabel(f"‖e‖ {name}")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axs[-1].set_xlabel("time (s)")
    axs[0].set_title(title)
    return _save(fig, path)


def torques(r: RunResult, title: str, path: Path) -> Path:
    fig, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    t = r.col("t_s")
    for ax, name in zip(axs, AXES, strict=True):
        col, label = _TORQUE[name]
        ax.plot(t, r.col(col), lw=0.8, label=label)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel("time (s)")
    axs[0].set_title(title)
    return _save(fig, path)


def paper_figures(
    results: dict[str, RunResult],
    out: Path,
    progress: Callable[[str], None] | None = None,
    fmt: str = "png",
    dpi: float = 150,
) -> list[Path]:
    """Figs. 1-19 from the runs of :data:`quadmrac_offboard.experiments.paper.RUNS`, as
    ``fmt`` files (png, pdf, svg) at ``dpi``."""
    _SAVE.update(fmt=fmt, dpi=dpi)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []

    def note(name: str) -> None:
        if progress:
            progress(name)

    clean = results["emod_sigma0.1_clean"]
    pert = results["emod_sigma0.1_perturbed"]
    sdz = results["smooth_deadzone_perturbed"]
    groups = (
        (clean, "e-mod σ = 0.1, unperturbed", 1),
        (pert, "e-mod σ = 0.1, perturbed", 6),
        (sdz, "smooth dead-zone δ = 0.9, e0 = 0.01, perturbed", 14),
    )
    for r, label, first in groups:
        note(f"fig{first:02d}")
        paths.append(
            theta_hat(
                r,
                f"Fig. {first}: Θ̂, {label}",
                out / f"fig{first:02d}_theta_hat.png",
                FIG1_NOTE if r is clean else "",
            )
        )
        for k, axis in enumerate(AXES):
            n = first + 1 + k
            note(f"fig{n:02d}")
            paths.append(
                tracking(
                    r,
                    axis,
                    f"Fig. {n}: {axis} tracking, {label}",
                    out / f"fig{n:02d}_{axis}_tracking.png",
                )
            )
        n = first + 4
        if r is not clean:
            note(f"fig{n:02d}")
            paths.append(
                errors(r, f"Fig. {n}: tracking errors, {label}", out / f"fig{n:02d}_errors.png")
            )
            n += 1
        note(f"fig{n:02d}")
        paths.append(
            torques(r, f"Fig. {n}: control torques, {label}", out / f"fig{n:02d}_torques.png")
        )
    note("fig12")
    paths.append(
        theta_hat(
            results["emod_sigma0.001_perturbed"],
            "Fig. 12: Θ̂, e-mod σ = 0.001, perturbed",
            out / "fig12_theta_hat.png",
        )
    )
    note("fig13")
    paths.append(
        theta_hat(
            results["emod_sigma0.3_perturbed"],
            "Fig. 13: Θ̂, e-mod σ = 0.3, perturbed",
            out / "fig13_theta_hat.png",
        )
    )
    if "emod_sigma0.1_clean_nogyro" in results:
        note("supp01")
        paths.append(
            theta_hat(
                results["emod_sigma0.1_clean_nogyro"],
                "Supplement: Θ̂, Fig. 1's run without the gyroscopic term",
                out / "supp01_theta_hat_nogyro.png",
                "same commands as Fig. 1; plant (9)-(12) with Jr ϖr = 0",
            )
        )
    return paths
