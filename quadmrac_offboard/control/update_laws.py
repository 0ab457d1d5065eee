"""The update laws as small strategy objects over the compiled kernels of :mod:`laws`.

Each strategy fills its fields into the per-axis parameter vector and can evaluate its
Θ̂̇ directly (for tests and for readers); the step function only sees the code.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from quadmrac_offboard.control import laws


class UpdateLaw(Protocol):
    """An adaptive law Θ̂̇ = f(Θ̂, Φ, eᵀPB, ‖e‖)."""

    name: str

    def rate(self, theta: float, phi: float, epb: float, e_norm: float, gamma: float) -> float: ...


@dataclass(frozen=True)
class _Law:
    name: str
    sigma: float = 0.0
    e0: float = 0.01
    delta: float = 0.9
    theta_max: float = 1.0
    eps: float = 0.1

    def rate(self, theta: float, phi: float, epb: float, e_norm: float, gamma: float) -> float:
        r, _ = laws.law_rate(
            laws.LAW_CODES[self.name],
            theta,
            phi,
            epb,
            e_norm,
            gamma,
            self.sigma,
            self.e0,
            self.delta,
            self.theta_max,
            self.eps,
        )
        return float(r)


def PlainMRAC() -> _Law:
    """Θ̂̇ = Γ Φ eᵀPB."""
    return _Law("mrac")


def SigmaMod(sigma: float) -> _Law:
    """Θ̂̇ = Γ (Φ eᵀPB - σ Θ̂)."""
    return _Law("sigma", sigma=sigma)


def EMod(sigma: float) -> _Law:
    """Θ̂̇ = Γ (Φ eᵀPB - σ |eᵀPB| Θ̂)  (38)."""
    return _Law("emod", sigma=sigma)


def DeadZone(e0: float) -> _Law:
    """Θ̂̇ = Γ Φ eᵀPB when ‖e‖ > e0, else 0  (50)."""
    return _Law("deadzone", e0=e0)


def SmoothDeadZone(e0: float, delta: float) -> _Law:
    """Θ̂̇ = Γ Φ μ(‖e‖) eᵀPB  (51)-(52)."""
    return _Law("smooth_deadzone", e0=e0, delta=delta)


def Projection(theta_max: float, eps: float = 0.1) -> _Law:
    """Θ̂̇ = Γ Proj(Θ̂, Φ eᵀPB) onto |Θ̂| ≤ θmax (Lavretsky and Wise)."""
    return _Law("projection", theta_max=theta_max, eps=eps)
