"""Figures analogous to the paper's Figs. 1-19, and supplements (matplotlib, no screen).

Each figure shows seed 1 of its run (the tables give the spread over seeds). Units follow
the paper's model: τx, τy are differential thrusts (N, multiplied by l in (9)-(10)), τz
is a torque (N·m). Tracking figures draw the plant's true attitude beside what the
controller measured; the update laws are overlaid on shared axes (supp03, supp04).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from quadmrac_offboard.control.layout import AXES
from quadmrac_offboard.experiments.simulate import RunResult

FORMATS = ("png", "pdf", "svg")
N_FIGURES = 25  # Figs. 1-19 and six supplements (one progress call each)

_SYM = {"roll": r"\phi", "pitch": r"\theta", "yaw": r"\psi"}
_ANGLE = {"roll": "phi", "pitch": "theta", "yaw": "psi"}
_TORQUE = {
    "roll": ("u_tx", r"$u_1 = \tau_x$ (N)"),
    "pitch": ("u_ty", r"$u_2 = \tau_y$ (N)"),
    "yaw": ("u_tz", r"$u_3 = \tau_z$ (N$\cdot$m)"),
}
# Φ of each axis, from the measured rates the controller used (PAPER.md §2).
_PHI = {"roll": ("theta_d", "psi_d"), "pitch": ("phi_d", "psi_d"), "yaw": ("phi_d", "theta_d")}
_LAW_STYLE: dict[str, tuple[str, str]] = {
    # run name -> (label, colour)
    "emod_sigma0.01_perturbed": (r"e-mod $\sigma=0.01$", "C0"),
    "sigma_sigma0.01_perturbed": (r"$\sigma$-mod $\sigma=0.01$", "C1"),
    "mrac_perturbed": ("plain MRAC", "C3"),
    "smooth_deadzone_perturbed": (r"smooth dead-zone $e_0=0.01$", "C4"),
    "smooth_deadzone_e0_0.1_perturbed": (r"smooth dead-zone $e_0=0.1$", "C2"),
    "projection_perturbed": ("projection", "C5"),
    "none_perturbed": (r"no adaptation ($\hat\Theta\equiv 0$)", "0.3"),
}
DZ_ENGAGED = "smooth_deadzone_e0_0.1_perturbed"


class Style:
    """Output format and resolution of one figure set."""

    def __init__(self, fmt: str = "png", dpi: int = 150) -> None:
        if fmt not in FORMATS:
            raise ValueError(f"figure format {fmt!r}: expected one of {', '.join(FORMATS)}")
        if not dpi > 0:
            raise ValueError(f"dpi must be positive, got {dpi}")
        self.fmt = fmt
        self.dpi = dpi

    def save(self, fig: Any, stem: Path) -> Path:
        path = stem.with_suffix("." + self.fmt)
        fig.tight_layout()
        fig.savefig(path, dpi=self.dpi)
        plt.close(fig)
        return path


def _late_mean(r: RunResult, col: str, seconds: float = 5.0) -> float:
    """Mean over the last ``seconds`` (paper.LATE_S: after the last edge's transient)."""
    t = r.col("t_s")
    return float(np.mean(r.col(col)[t >= t[-1] - seconds]))


def _moving_rms(x: np.ndarray, n: int) -> np.ndarray:
    """RMS over a centred window of n samples (edges over what there is)."""
    k = np.ones(n) / n
    return np.sqrt(np.convolve(x * x, k, mode="same") / np.convolve(np.ones_like(x), k, "same"))


def gyro_over_coupling(r: RunResult) -> float:
    """RMS of the unmodelled gyroscopic term (Jr/Jy) ϖr φ̇ of the pitch equation against the
    modelled coupling ((Jz - Jx)/Jy) φ̇ψ̇ (true state, the run's trace)."""
    p = r.cfg.plant
    w = [r.col(f"rotor_w{i}") for i in range(1, 5)]
    wr = -w[0] + w[1] - w[2] + w[3]
    phi_d, psi_d = r.col("true_phi_d"), r.col("true_psi_d")
    gyro = p.rotor_inertia_kgm2 / p.jy_kgm2 * wr * phi_d
    coup = (p.jz_kgm2 - p.jx_kgm2) / p.jy_kgm2 * phi_d * psi_d
    return float(np.sqrt(np.mean(gyro**2)) / max(float(np.sqrt(np.mean(coup**2))), 1e-300))


def theta_hat(
    runs: Sequence[tuple[RunResult, str, str]],
    title: str,
    stem: Path,
    style: Style,
    note: str = "",
) -> Path:
    """Θ̂ per axis of one or more runs (label, colour each), the ideal Θ dashed; ``note``
    goes under the axes."""
    lines = note.count("\n") + 1 if note else 0
    fig = plt.figure(figsize=(7.5, 6.5 + 0.22 * lines))
    ratios = [1.0, 1.0, 1.0] + ([0.08 * lines] if note else [])
    grid = fig.add_gridspec(len(ratios), 1, height_ratios=ratios)
    axs = [fig.add_subplot(grid[0])]
    axs += [fig.add_subplot(grid[k], sharex=axs[0]) for k in (1, 2)]
    for ax, name in zip(axs, AXES, strict=True):
        for r, label, colour in runs:
            ax.plot(r.col("t_s"), r.col(f"theta_hat_{name}"), lw=1.1, color=colour, label=label)
        ideal = runs[0][0].metrics.axes[name].theta_ideal
        ax.axhline(ideal, color="k", ls="--", lw=1, label=rf"$\Theta_{{{_SYM[name]}}}$ (ideal)")
        ax.set_ylabel(rf"$\hat\Theta_{{{_SYM[name]}}}$")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7.5, framealpha=0.7)
    for ax in axs[:2]:
        ax.tick_params(labelbottom=False)
    axs[-1].set_xlabel("time (s)")
    axs[0].set_title(title, fontsize=10)
    if note:
        t = fig.add_subplot(grid[3])
        t.axis("off")
        t.text(0.0, 1.0, note, transform=t.transAxes, fontsize=8, va="top", ha="left")
    return style.save(fig, stem)


def tracking(r: RunResult, axis: str, title: str, stem: Path, style: Style) -> Path:
    """Command, reference model, measured and true attitude of one axis; below, the true
    tracking error (the measured one is the sensor noise: Fig. 10)."""
    sym = _SYM[axis]
    a = _ANGLE[axis]
    fig, (ax, ex) = plt.subplots(
        2, 1, figsize=(7.5, 5.0), sharex=True, gridspec_kw={"height_ratios": [2.2, 1]}
    )
    t = r.col("t_s")
    meas, true = r.col(a), r.col(f"true_{a}")
    if not np.allclose(meas, true):
        ax.plot(t, meas, lw=0.4, color="C0", alpha=0.35, label=rf"measured ${sym}$")
    ax.plot(t, r.col(f"r_{axis}"), color="0.55", lw=1, label="command $r$")
    ax.plot(t, r.col(f"xm_{axis}"), "--", color="k", lw=1.2, label=rf"reference model ${sym}_m$")
    ax.plot(t, true, lw=1.1, color="C3", label=rf"true ${sym}$ (plant)")
    ax.set_ylabel(rf"${sym}$ (rad)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, 1.0), ncol=4, fontsize=7.5, framealpha=0.8)
    ex.plot(t, true - r.col(f"xm_{axis}"), lw=0.8, color="C3")
    ex.set_ylabel(rf"true ${sym} - {sym}_m$ (rad)", fontsize=8)
    ex.set_xlabel("time (s)")
    ex.grid(alpha=0.3)
    return style.save(fig, stem)


def _true_enorm(r: RunResult, axis: str) -> np.ndarray:
    a = _ANGLE[axis]
    e0 = r.col(f"true_{a}") - r.col(f"xm_{axis}")
    e1 = r.col(f"true_{a}_d") - r.col(f"xm_{axis}_d")
    return np.sqrt(e0 * e0 + e1 * e1)


def errors(r: RunResult, title: str, stem: Path, style: Style, e0: Sequence[float] = ()) -> Path:
    """‖e(t)‖ as the controller sees it (measured - xm) and as it is (true - xm)."""
    fig, axs = plt.subplots(3, 1, figsize=(7.5, 6.5), sharex=True)
    t = r.col("t_s")
    for ax, name in zip(axs, AXES, strict=True):
        ax.plot(
            t,
            r.col(f"e_norm_{name}"),
            lw=0.5,
            color="C0",
            alpha=0.6,
            label=r"$\|e\|$, measured $-\ x_m$",
        )
        ax.plot(t, _true_enorm(r, name), lw=1.0, color="C3", label=r"$\|e\|$, true $-\ x_m$")
        for k, v in enumerate(e0):
            ax.axhline(v, color="k", ls=("--", ":")[k % 2], lw=0.9, label=rf"$e_0 = {v:g}$")
        ax.set_ylabel(rf"$\|e_{{{_SYM[name]}}}\|$")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7.5, ncol=2, framealpha=0.7)
    axs[-1].set_xlabel("time (s)")
    axs[0].set_title(title, fontsize=10)
    return style.save(fig, stem)


def torques(r: RunResult, title: str, stem: Path, style: Style) -> Path:
    """u per axis, with its adaptive part -Θ̂Φ on the same axes."""
    fig, axs = plt.subplots(3, 1, figsize=(7.5, 6.5), sharex=True)
    t = r.col("t_s")
    for ax, name in zip(axs, AXES, strict=True):
        col, label = _TORQUE[name]
        a, b = _PHI[name]
        u_ad = -r.col(f"theta_hat_{name}") * r.col(a) * r.col(b)
        ax.plot(t, r.col(col), lw=0.7, color="C0", label="$u$")
        ax.plot(t, u_ad, lw=0.9, color="C3", label=r"adaptive part $-\hat\Theta\Phi$")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7.5, framealpha=0.7)
    axs[-1].set_xlabel("time (s)")
    axs[0].set_title(title, fontsize=10)
    return style.save(fig, stem)


def laws_theta(results: dict[str, RunResult], stem: Path, style: Style) -> Path:
    """Θ̂ of every update law of the Table 1 scenario, overlaid, per axis on shared axes."""
    runs = [(results[n], lab, c) for n, (lab, c) in _LAW_STYLE.items() if n in results]
    fig, axs = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    for ax, name in zip(axs, AXES, strict=True):
        for r, label, colour in runs:
            ax.plot(r.col("t_s"), r.col(f"theta_hat_{name}"), lw=0.9, color=colour, label=label)
        ideal = runs[0][0].metrics.axes[name].theta_ideal
        ax.axhline(ideal, color="k", ls="--", lw=1, label=r"$\Theta$ (ideal)")
        ax.set_ylabel(rf"$\hat\Theta_{{{_SYM[name]}}}$")
        ax.grid(alpha=0.3)
    axs[0].legend(loc="upper center", bbox_to_anchor=(0.5, 1.55), ncol=3, fontsize=7.5)
    axs[-1].set_xlabel("time (s)")
    fig.suptitle(r"Update laws compared (perturbed, seed 1): $\hat\Theta(t)$", fontsize=10)
    return style.save(fig, stem)


def laws_error(results: dict[str, RunResult], stem: Path, style: Style) -> Path:
    """The true attitude error (plant against reference model) of every law, as a 1 s
    moving RMS, per axis on shared axes; the measured error of e-mod for scale."""
    runs = [(results[n], lab, c) for n, (lab, c) in _LAW_STYLE.items() if n in results]
    fig, axs = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    for ax, name in zip(axs, AXES, strict=True):
        a = _ANGLE[name]
        for r, label, colour in runs:
            t = r.col("t_s")
            n = max(1, round(1.0 / (t[1] - t[0])))
            err = r.col(f"true_{a}") - r.col(f"xm_{name}")
            ax.plot(t, _moving_rms(err, n), lw=0.9, color=colour, label=label)
        ax.set_ylabel(rf"RMS$_{{1\,s}}({_SYM[name]} - {_SYM[name]}_m)$ (rad)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    axs[0].legend(loc="upper center", bbox_to_anchor=(0.5, 1.55), ncol=3, fontsize=7.5)
    axs[-1].set_xlabel("time (s)")
    fig.suptitle("Update laws compared: true attitude tracking error", fontsize=10)
    return style.save(fig, stem)


def dead_zone_mu(results: dict[str, RunResult], stem: Path, style: Style) -> Path:
    """μ(t) of the smooth dead-zone at the paper's e0 and at one where it engages."""
    fig, axs = plt.subplots(3, 1, figsize=(7.5, 6.5), sharex=True)
    for name, colour in (("smooth_deadzone_perturbed", "C4"), (DZ_ENGAGED, "C2")):
        if name not in results:
            continue
        r = results[name]
        t = r.col("t_s")
        n = max(1, round(0.5 / (t[1] - t[0])))
        e0 = r.cfg.mrac.deadzone_e0
        for ax, axis in zip(axs, AXES, strict=True):
            mu = r.col(f"mu_{axis}")
            a = r.metrics.axes[axis]
            ax.plot(t, mu, lw=0.3, color=colour, alpha=0.25)
            ax.plot(
                t,
                np.convolve(mu, np.ones(n) / n, mode="same"),
                lw=1.2,
                color=colour,
                label=rf"$e_0={e0:g}$: 0.5 s mean; $\mu=0$ {100 * a.mu_off_frac:.0f} %, "
                rf"$\mu=1$ {100 * a.mu_full_frac:.0f} % of samples",
            )
    for ax, axis in zip(axs, AXES, strict=True):
        ax.set_ylabel(rf"$\mu_{{{_SYM[axis]}}}$")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=7.5, framealpha=0.8)
    axs[-1].set_xlabel("time (s)")
    axs[0].set_title(
        r"Smooth dead-zone weight $\mu(\|e\|)$ (52), $\delta = 0.9$ (raw, faint, and its mean)",
        fontsize=10,
    )
    return style.save(fig, stem)


def sweep_map(results: dict[str, RunResult], stem: Path, style: Style) -> Path:
    """Fig. 1's run over Jr x κ: where Θ̂ settles (offset from Θ in % of |Θ|), per σ,
    and how large the unmodelled gyroscopic term is against the modelled coupling."""
    from quadmrac_offboard.experiments.paper import LATE_S, SWEEP, SWEEP_JR, SWEEP_KAPPA
    from quadmrac_offboard.experiments.paper import SWEEP_SIGMA as SIGMAS

    chosen = results.get("emod_sigma0.1_clean")
    fig, axs = plt.subplots(len(SIGMAS), 3, figsize=(11, 3.6 * len(SIGMAS)))
    for row, sigma in enumerate(SIGMAS):
        grids = {k: np.full((len(SWEEP_JR), len(SWEEP_KAPPA)), np.nan) for k in range(3)}
        for i, jr in enumerate(SWEEP_JR):
            for j, kappa in enumerate(SWEEP_KAPPA):
                r = results.get(f"{SWEEP}/{jr:g}/{kappa:g}/{sigma:g}")
                if r is None:
                    continue
                for k, axis in enumerate(("roll", "pitch")):
                    ideal = r.metrics.axes[axis].theta_ideal
                    late = _late_mean(r, f"theta_hat_{axis}", LATE_S)
                    grids[k][i, j] = 100 * (late - ideal) / abs(ideal)
                grids[2][i, j] = gyro_over_coupling(r)
        for k in range(3):
            ax = axs[row, k]
            g = grids[k]
            if k < 2:
                # ±100 %: beyond it Θ̂ is no estimate of Θ at all (the numbers say how far)
                im = ax.imshow(g, cmap="RdBu_r", vmin=-100, vmax=100, aspect="auto", origin="lower")
                what = ("roll", "pitch")[k]
                ax.set_title(
                    rf"$\sigma={sigma:g}$: {what} $\hat\Theta$ offset from $\Theta$ "
                    r"(% of $|\Theta|$)",
                    fontsize=9,
                )
                fmt = "{:+.0f}"
            else:
                im = ax.imshow(g, cmap="viridis", aspect="auto", origin="lower")
                ax.set_title("RMS gyroscopic term / RMS modelled coupling (pitch)", fontsize=9)
                fmt = "{:.2f}"
            hi = float(np.nanmax(g)) if k == 2 else 100.0
            for i in range(g.shape[0]):
                for j in range(g.shape[1]):
                    if math.isfinite(g[i, j]):
                        # light text on the dark ends of either colour map
                        dark = abs(g[i, j]) > 0.6 * hi if k < 2 else g[i, j] < 0.45 * hi
                        ax.text(
                            j,
                            i,
                            fmt.format(g[i, j]),
                            ha="center",
                            va="center",
                            fontsize=6.5,
                            color="w" if dark else "k",
                        )
            ax.set_xticks(
                range(len(SWEEP_KAPPA)), [f"{v * 1e7:.3g}" for v in SWEEP_KAPPA], fontsize=7
            )
            ax.set_yticks(range(len(SWEEP_JR)), [f"{v * 1e5:.3g}" for v in SWEEP_JR], fontsize=7)
            ax.set_xlabel(r"$\kappa$ ($10^{-7}$ N$\cdot$m$\cdot$s$^2$)", fontsize=8)
            ax.set_ylabel(r"$J_r$ ($10^{-5}$ kg$\cdot$m$^2$)", fontsize=8)
            if chosen is not None:
                p = chosen.cfg.plant
                if p.rotor_inertia_kgm2 in SWEEP_JR and p.drag_coeff in SWEEP_KAPPA:
                    ax.add_patch(
                        matplotlib.patches.Rectangle(
                            (
                                SWEEP_KAPPA.index(p.drag_coeff) - 0.5,
                                SWEEP_JR.index(p.rotor_inertia_kgm2) - 0.5,
                            ),
                            1,
                            1,
                            fill=False,
                            lw=2,
                            ec="k",
                        )
                    )
            fig.colorbar(im, ax=ax, fraction=0.046, extend="both" if k < 2 else "neither")
    fig.suptitle(
        rf"Fig. 1's run (clean e-mod) over $J_r$ and $\kappa$: $\hat\Theta$ over the last "
        rf"{LATE_S:g} s (box: configs/paper.toml)",
        fontsize=10,
    )
    return style.save(fig, stem)


def readings_fit(results: Any, stem: Path, style: Style) -> Path:
    """Table 1 under each reading (seed mean ± sd) against the paper's single run."""
    from quadmrac_offboard.experiments import calibrate

    seeds = getattr(results, "seeds", {})
    names = [calibrate.CHOSEN] + [r for r in calibrate.READING_KINDS if r != calibrate.CHOSEN]
    fig, axs = plt.subplots(1, 2, figsize=(10, 3.8))
    width = 0.8 / len(names)
    for k, (key, attr, label) in enumerate(
        (
            ("e", "e_norm_discrete", r"$\|e\|$"),
            ("theta", "theta_err_norm_discrete", r"$\|\tilde\Theta\|$"),
        )
    ):
        ax = axs[k]
        for j, reading in enumerate(names):
            run = "emod_sigma0.01_perturbed"
            ms = seeds.get(run if reading == calibrate.CHOSEN else f"{reading}/{run}")
            if not ms:
                continue
            vals = np.array([[getattr(m.axes[a], attr) for a in AXES] for m in ms])
            x = np.arange(3) + (j - (len(names) - 1) / 2) * width
            ax.bar(
                x,
                vals.mean(0),
                width,
                yerr=vals.std(0, ddof=1) if len(ms) > 1 else None,
                capsize=2,
                label=reading,
                color=f"C{j}",
            )
        ax.plot(
            np.arange(3),
            [calibrate.TABLE1[a][key] for a in AXES],
            "k*",
            ms=10,
            label="paper (one run)",
        )
        ax.set_xticks(range(3), AXES)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
    axs[0].legend(fontsize=7.5)
    fig.suptitle(
        r"Table 1 (e-mod, $\sigma = 0.01$) under each reading: seed mean $\pm$ sd", fontsize=10
    )
    return style.save(fig, stem)


def paper_figures(
    results: dict[str, RunResult],
    out: Path,
    progress: Callable[[str], None] | None = None,
    fmt: str = "png",
    dpi: int = 150,
) -> list[Path]:
    """Figs. 1-19 and the supplements from the runs of
    :data:`quadmrac_offboard.experiments.paper.RUNS` (seed 1 of each; ``results`` may carry
    every seed's norms as ``results.seeds``, see paper.Results), as ``fmt`` (png, pdf or
    svg) at ``dpi``; ``progress`` is called once per figure (N_FIGURES times)."""
    style = Style(fmt, dpi)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []

    def note(name: str) -> None:
        if progress:
            progress(name)

    clean = results["emod_sigma0.1_clean"]
    pert = results["emod_sigma0.1_perturbed"]
    sdz = results["smooth_deadzone_perturbed"]
    off = [
        100
        * (_late_mean(clean, f"theta_hat_{a}") - clean.metrics.axes[a].theta_ideal)
        / abs(clean.metrics.axes[a].theta_ideal)
        for a in ("roll", "pitch")
    ]
    p = clean.cfg.plant
    fig1_note = (
        rf"Full plant, $J_r$ = {p.rotor_inertia_kgm2:g} kg$\cdot$m$^2$, $\kappa$ = "
        rf"{p.drag_coeff:g} N$\cdot$m$\cdot$s$^2$: over the last 5 s $\hat\Theta$ sits "
        rf"{off[0]:+.0f} % (roll) and {off[1]:+.0f} % (pitch)" + "\n"
        r"of $|\Theta|$ from $\Theta$. The unmodelled gyroscopic term $(J_r/J_y)\varpi_r\dot\phi$ "
        rf"is {gyro_over_coupling(clean):.1f}x the modelled coupling" + "\n"
        r"$\Theta\Phi$ (RMS); it biases $\hat\Theta$ by an amount that depends on $\sigma$, "
        r"$J_r$ and $\kappa$, not monotonically (supp02)." + "\n"
        r"Without it $\hat\Theta \to \Theta$ (supp01)."
    )
    groups = (
        (clean, r"e-mod $\sigma = 0.1$, unperturbed", 1),
        (pert, r"e-mod $\sigma = 0.1$, perturbed", 6),
        (sdz, r"smooth dead-zone $\delta = 0.9$, $e_0 = 0.01$, perturbed", 14),
    )
    for r, label, first in groups:
        note(f"fig{first:02d}")
        runs = [(r, r"$\hat\Theta$ (estimate)", "C0")]
        if r is sdz and DZ_ENGAGED in results:
            runs = [
                (r, r"$e_0 = 0.01$ (the paper's)", "C4"),
                (results[DZ_ENGAGED], r"$e_0 = 0.1$ (engages: supp05)", "C2"),
            ]
        paths.append(
            theta_hat(
                runs,
                f"Fig. {first}: " + r"$\hat\Theta$, " + label,
                out / f"fig{first:02d}_theta_hat",
                style,
                fig1_note if r is clean else "",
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
                    out / f"fig{n:02d}_{axis}_tracking",
                    style,
                )
            )
        n = first + 4
        if r is not clean:
            note(f"fig{n:02d}")
            e0s = (
                (r.cfg.mrac.deadzone_e0, results[DZ_ENGAGED].cfg.mrac.deadzone_e0)
                if (r is sdz and DZ_ENGAGED in results)
                else ()
            )
            paths.append(
                errors(
                    r, f"Fig. {n}: tracking errors, {label}", out / f"fig{n:02d}_errors", style, e0s
                )
            )
            n += 1
        note(f"fig{n:02d}")
        paths.append(
            torques(r, f"Fig. {n}: control inputs, {label}", out / f"fig{n:02d}_torques", style)
        )
    note("fig12")
    paths.append(
        theta_hat(
            [(results["emod_sigma0.001_perturbed"], r"$\hat\Theta$", "C0")],
            r"Fig. 12: $\hat\Theta$, e-mod $\sigma = 0.001$, perturbed",
            out / "fig12_theta_hat",
            style,
        )
    )
    note("fig13")
    paths.append(
        theta_hat(
            [(results["emod_sigma0.3_perturbed"], r"$\hat\Theta$", "C0")],
            r"Fig. 13: $\hat\Theta$, e-mod $\sigma = 0.3$, perturbed",
            out / "fig13_theta_hat",
            style,
        )
    )
    note("supp01")
    paths.append(
        theta_hat(
            [(results["emod_sigma0.1_clean_nogyro"], r"$\hat\Theta$", "C0")],
            r"Supplement: $\hat\Theta$, Fig. 1's run without the gyroscopic term",
            out / "supp01_theta_hat_nogyro",
            style,
            r"same commands as Fig. 1; plant (9)-(12) with $J_r\varpi_r = 0$",
        )
    )
    note("supp02")
    paths.append(sweep_map(results, out / "supp02_jr_kappa_sweep", style))
    note("supp03")
    paths.append(laws_theta(results, out / "supp03_laws_theta_hat", style))
    note("supp04")
    paths.append(laws_error(results, out / "supp04_laws_true_error", style))
    note("supp05")
    paths.append(dead_zone_mu(results, out / "supp05_deadzone_mu", style))
    note("supp06")
    paths.append(readings_fit(results, out / "supp06_readings_table1", style))
    return paths
