"""The online face of the step function: one object per vehicle, called per sample.

Holds the parameter vectors and the state vector; every call goes to the compiled
:func:`~quadmrac_offboard.control.step.control_step_into`, the same code batch runs use.
"""

from __future__ import annotations

import numpy as np

from quadmrac_offboard.control.build import ControllerVectors
from quadmrac_offboard.control.extended_law import estimates
from quadmrac_offboard.control.laws import LAW_CODES
from quadmrac_offboard.control.layout import (
    C_FREEZE,
    D_ENORM,
    D_MEAS_BAD,
    D_THETA,
    N_CMD,
    N_DA,
    N_DIAG,
    N_MEAS,
    N_STATE,
    N_U,
    P_G_BIAS,
    P_G_KR,
    P_G_KX0,
    P_G_KX1,
    P_GAMMA,
    P_KR,
    P_KX0,
    P_KX1,
    P_LAW,
    P_SIGMA,
    P_STRUCT,
    S_INIT,
    S_THETA,
)
from quadmrac_offboard.control.step import control_step_into, reset_state, resync_reference


class MracController:
    """Three MRACs and the altitude PID with their state; not thread-safe, no I/O."""

    def __init__(self, vectors: ControllerVectors) -> None:
        self.vectors = vectors
        self.axp = vectors.axp.copy()
        self.alt = vectors.alt.copy()
        self.state = np.zeros(N_STATE)
        self.u = np.zeros(N_U)
        self.diag = np.zeros(N_DIAG)
        self._meas = np.zeros(N_MEAS)
        self._cmd = np.zeros(N_CMD)

    @property
    def initialised(self) -> bool:
        return bool(self.state[S_INIT])

    def reset(self, meas: np.ndarray) -> None:
        """Start (or restart) at the measured state with Θ̂ = Θ̂0."""
        reset_state(self.state, np.asarray(meas, dtype=float), self.vectors.theta0)

    def resync(self, meas: np.ndarray) -> None:
        """Reference models to the measured state; Θ̂ kept (after a telemetry gap)."""
        resync_reference(self.state, np.asarray(meas, dtype=float))

    def step(
        self, meas: np.ndarray, cmd: np.ndarray, dt: float, freeze: bool = False
    ) -> np.ndarray:
        """One sample: returns the setpoint [F, τx, τy, τz] (a view; copy to keep it)."""
        m = self._meas
        m[:] = meas
        c = self._cmd
        c[: len(cmd)] = cmd
        c[C_FREEZE] = 1.0 if freeze else 0.0
        if not self.state[S_INIT]:  # self.initialised, without a property call per step
            reset_state(self.state, m, self.vectors.theta0)
        control_step_into(self.axp, self.alt, self.state, m, c, dt, self.u, self.diag)
        return self.u

    @property
    def measurement_rejected(self) -> bool:
        return bool(self.diag[D_MEAS_BAD])

    @property
    def theta_hat(self) -> np.ndarray:
        return self.state[S_THETA : S_THETA + 3].copy()

    def e_norm(self) -> np.ndarray:
        return np.array([self.diag[i * N_DA + D_ENORM] for i in range(3)])

    def theta_from_diag(self) -> np.ndarray:
        return np.array([self.diag[i * N_DA + D_THETA] for i in range(3)])

    def set_law(
        self, law: str, sigma: float | None = None, gamma: tuple[float, float, float] | None = None
    ) -> None:
        """Change the update law, σ or Γ in flight (for a ground station's PARAM_SET)."""
        if law not in LAW_CODES:
            raise ValueError(f"unknown update law {law!r}; known: {sorted(LAW_CODES)}")
        self.axp[:, P_LAW] = LAW_CODES[law]
        if sigma is not None:
            if not sigma >= 0:
                raise ValueError(f"sigma must be >= 0, got {sigma}")
            self.axp[:, P_SIGMA] = sigma
        if gamma is not None:
            if any(not g >= 0 for g in gamma):
                raise ValueError(f"gamma must be >= 0, got {gamma}")
            self.axp[:, P_GAMMA] = gamma

    @property
    def extended_axes(self) -> tuple[bool, bool, bool]:
        """Which axes run the extended law (control/extended_law.py)."""
        return (
            bool(self.axp[0, P_STRUCT]),
            bool(self.axp[1, P_STRUCT]),
            bool(self.axp[2, P_STRUCT]),
        )

    def extended_estimates(self) -> np.ndarray:
        """(3, 5): per axis ΔK̂x0, ΔK̂x1, ΔK̂r, Θ̂, d̂ (the gains less the nominal design)."""
        return estimates(self.state)

    def extended_gains(self) -> np.ndarray:
        """(3, 5): per axis the gains flown, K̂x0, K̂x1, K̂r, and Θ̂, d̂."""
        g = self.extended_estimates()
        g[:, 0] += self.axp[:, P_KX0]
        g[:, 1] += self.axp[:, P_KX1]
        g[:, 2] += self.axp[:, P_KR]
        return g

    def set_extended_gamma(self, axis: int, gamma: tuple[float, float, float, float]) -> None:
        """Adaptation gains of ΔKx0, ΔKx1, ΔKr and d̂ of one axis, in flight."""
        if any(not g >= 0 for g in gamma):
            raise ValueError(f"extended gains must be >= 0, got {gamma}")
        self.axp[axis, P_G_KX0], self.axp[axis, P_G_KX1] = gamma[0], gamma[1]
        self.axp[axis, P_G_KR], self.axp[axis, P_G_BIAS] = gamma[2], gamma[3]
