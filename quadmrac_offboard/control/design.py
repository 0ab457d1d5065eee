"""Offline MRAC design: reference model, matching gains, Lyapunov P, ultimate bounds.

PAPER.md §3-§4. Pure functions of numbers; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from quadmrac_offboard.common.errors import DesignError

FloatArray = np.ndarray


@dataclass(frozen=True)
class ReferenceModel:
    """Second-order reference model ẋm = Am xm + Bm r (23)."""

    am: FloatArray
    bm: FloatArray


@dataclass(frozen=True)
class AxisDesign:
    """Everything one axis's MRAC needs that is computed once, offline."""

    a: FloatArray  # plant A (2x2)
    b: FloatArray  # plant B (2,)
    lam: float  # Λ (control effectiveness), scalar per axis
    am: FloatArray
    bm: FloatArray
    kx: FloatArray  # state feedback gains (2,)
    kr: float  # feedforward gain
    p: FloatArray  # Lyapunov solution (2x2)
    q: FloatArray  # Lyapunov weight (2x2)
    pb: FloatArray  # P @ B (2,)


def reference_model(xi: float, omega_n_sq: float) -> ReferenceModel:
    """Am = [[0,1],[-ωn², -2ξωn]], Bm = [0, ωn²]ᵀ."""
    if not xi > 0:
        raise DesignError(f"damping ratio xi must be > 0, got {xi}")
    if not omega_n_sq > 0:
        raise DesignError(f"omega_n_sq must be > 0, got {omega_n_sq}")
    wn = math.sqrt(omega_n_sq)
    am = np.array([[0.0, 1.0], [-omega_n_sq, -2.0 * xi * wn]])
    bm = np.array([0.0, omega_n_sq])
    return ReferenceModel(am=am, bm=bm)


def matching_gains(
    a: FloatArray, b: FloatArray, lam: float, am: FloatArray, bm: FloatArray
) -> tuple[FloatArray, float]:
    """Solve A + BΛKxᵀ = Am and BΛKr = Bm (24)-(25) for Kx, Kr.

    Solved in the least-squares sense and then checked: a residual means the reference
    model is not reachable through B (the matching conditions have no solution).
    """
    b = np.asarray(b, dtype=float).reshape(2, 1)
    bl = b * lam
    kx_t, *_ = np.linalg.lstsq(bl, am - a, rcond=None)  # (1,2)
    kr_v, *_ = np.linalg.lstsq(bl, np.asarray(bm, dtype=float).reshape(2, 1), rcond=None)
    res_x = np.max(np.abs(a + bl @ kx_t - am))
    res_r = np.max(np.abs(bl @ kr_v - bm.reshape(2, 1)))
    scale = max(1.0, float(np.max(np.abs(am))))
    if res_x > 1e-9 * scale or res_r > 1e-9 * scale:
        raise DesignError(
            f"matching conditions unsolvable (residuals {res_x:.3g}, {res_r:.3g}): "
            "Am - A and Bm must lie in the range of B"
        )
    return kx_t.reshape(2), float(kr_v[0, 0])


def lyapunov_p(am: FloatArray, q: FloatArray) -> FloatArray:
    """P solving P Am + Amᵀ P = -Q (35); checks that P is symmetric positive definite."""
    p = scipy.linalg.solve_continuous_lyapunov(am.T, -q)
    p = 0.5 * (p + p.T)
    if np.min(np.linalg.eigvalsh(p)) <= 0:
        raise DesignError("Lyapunov solution P is not positive definite: is Am Hurwitz?")
    return np.asarray(p)


def design_axis(
    lam: float,
    xi: float,
    omega_n_sq: float,
    q_diag: tuple[float, float],
    a: FloatArray | None = None,
    b: FloatArray | None = None,
) -> AxisDesign:
    """The full per-axis design; A, B default to the double integrator of (19)-(20)."""
    if lam == 0 or not math.isfinite(lam):
        raise DesignError(f"control effectiveness Λ must be finite and non-zero, got {lam}")
    a = np.array([[0.0, 1.0], [0.0, 0.0]]) if a is None else np.asarray(a, dtype=float)
    b = np.array([0.0, 1.0]) if b is None else np.asarray(b, dtype=float)
    rm = reference_model(xi, omega_n_sq)
    kx, kr = matching_gains(a, b, lam, rm.am, rm.bm)
    q = np.diag(np.asarray(q_diag, dtype=float))
    if np.min(np.diag(q)) <= 0:
        raise DesignError("Q must be positive definite")
    p = lyapunov_p(rm.am, q)
    return AxisDesign(
        a=a, b=b, lam=float(lam), am=rm.am, bm=rm.bm, kx=kx, kr=kr, p=p, q=q, pb=p @ b
    )


@dataclass(frozen=True)
class Bounds:
    """Ultimate bounds of Theorem 1 (47)-(49).

    ``c2`` squares ‖PB‖ in the first term under the root (the reading that reproduces the
    paper's printed tables to about 0.1 %); ``c2_as_printed`` takes the formula literally.
    """

    c1: float
    c2: float
    c2_as_printed: float


def ultimate_bounds(
    design: AxisDesign, theta_ideal: float | FloatArray, sigma: float, zeta_max: float
) -> Bounds:
    """c1 and c2 of (47)-(49) for one axis (Λ scalar, so ‖Λ‖F = Λmin = |Λ|)."""
    if not sigma > 0:
        raise DesignError(f"sigma must be > 0 for the bounds, got {sigma}")
    theta_f = float(np.linalg.norm(np.atleast_1d(np.asarray(theta_ideal, dtype=float))))
    lam_f = abs(design.lam)
    lam_min = abs(design.lam)
    pb = float(np.linalg.norm(design.pb))
    lmin_q = float(np.min(np.linalg.eigvalsh(design.q)))
    lmax_p = float(np.max(np.linalg.eigvalsh(design.p)))
    c1 = sigma * pb * theta_f**2 * lam_f**2 / (2 * lmin_q * lam_min) + (
        2 * lmax_p * zeta_max / lmin_q
    )
    tail = theta_f * lam_f / (2 * lam_min)
    under = theta_f**2 * lam_f**2 / (4 * lam_min**2)
    c2_sq = math.sqrt(lmax_p * zeta_max / (sigma * pb**2 * lam_min) + under) + tail
    c2_lit = math.sqrt(lmax_p * zeta_max / (sigma * pb * lam_min) + under) + tail
    return Bounds(c1=c1, c2=c2_sq, c2_as_printed=c2_lit)
