"""What an axis's step leaves behind, whichever law ran (step.axis_step, the paper's;
extended_law.extended_axis_step): the reference model advanced over the step and the
axis's row of diagnostics. One definition, so the two laws report alike."""

from __future__ import annotations

import numpy as np
from numba import njit

from quadmrac_offboard.control.layout import (
    D_E0,
    D_E1,
    D_ENORM,
    D_EPB,
    D_MU,
    D_PHI,
    D_RATE,
    D_THETA,
    D_UAD,
    D_UNOM,
    D_XM0,
    D_XM1,
    N_DA,
    S_RM,
)


@njit(cache=True, inline="always")
def advance_reference(
    state: np.ndarray, axis: int, ix: int, xm0: float, xm1: float, r: float
) -> None:
    """xm ← T xm + s r: the reference model's cached RK4 transition (S_RM) over the step,
    into the axis's reference state at ``ix``."""
    o = S_RM + 6 * axis
    state[ix] = state[o] * xm0 + state[o + 1] * xm1 + state[o + 4] * r
    state[ix + 1] = state[o + 2] * xm0 + state[o + 3] * xm1 + state[o + 5] * r


@njit(cache=True, inline="always")
def write_diag(
    diag: np.ndarray,
    axis: int,
    phi: float,
    rate: float,
    e0: float,
    e1: float,
    e_norm: float,
    epb: float,
    mu: float,
    u_nom: float,
    u_ad: float,
    theta: float,
    xm0: float,
    xm1: float,
) -> None:
    """The axis's D_* row: regressor Φ, Θ̂'s rate, the error and its norms, the dead-zone
    factor μ, the two parts of u, Θ̂ and the reference state the error was taken from."""
    b = axis * N_DA
    diag[b + D_PHI] = phi
    diag[b + D_RATE] = rate
    diag[b + D_E0] = e0
    diag[b + D_E1] = e1
    diag[b + D_ENORM] = e_norm
    diag[b + D_EPB] = epb
    diag[b + D_MU] = mu
    diag[b + D_UNOM] = u_nom
    diag[b + D_UAD] = u_ad
    diag[b + D_THETA] = theta
    diag[b + D_XM0] = xm0
    diag[b + D_XM1] = xm1
