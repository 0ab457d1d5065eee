"""The one trace schema: a row per control sample, the same columns whether the row comes
from the batch kernel, a flight (``fly --trace``, the virtual flight) or a replayed log.

Columns a source does not have are NaN (a flight knows no true state; only replay has
recorded setpoints). Every column index is named here (``TR_*``), generated from the
column groups below, and :func:`trace_row` fills a row from the step's vectors, so no
caller writes a column by number.
"""

from __future__ import annotations

import numpy as np

from quadmrac_offboard.common.jit import hot
from quadmrac_offboard.control.layout import (
    D_ENORM,
    D_MU,
    D_THETA,
    D_XM0,
    D_XM1,
    N_DA,
    N_MEAS,
    N_U,
)

_MEAS = ("phi", "phi_d", "theta", "theta_d", "psi", "psi_d", "z", "z_d")
# (group, its columns) in order; units: rad, rad/s, m, m/s, N, N·m (docs/architecture.md)
GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("t", ("t_s",)),  # time since the flight's (or run's, or log session's) start
    ("clock", ("time_boot_s",)),  # the source's own clock: vehicle boot time, log time
    ("meas", _MEAS),  # what the controller stepped on (noisy in batch and flight)
    ("true", tuple(f"true_{c}" for c in _MEAS)),  # the plant's state, where known
    ("r", ("r_roll", "r_pitch", "r_yaw", "r_z")),  # reference r(t)
    ("u", ("u_f", "u_tx", "u_ty", "u_tz")),  # controller output [F, τx, τy, τz] (or rates)
    ("xm", ("xm_roll", "xm_roll_d", "xm_pitch", "xm_pitch_d", "xm_yaw", "xm_yaw_d")),
    ("theta", ("theta_hat_roll", "theta_hat_pitch", "theta_hat_yaw")),
    ("enorm", ("e_norm_roll", "e_norm_pitch", "e_norm_yaw")),  # ‖x - xm‖ per axis
    ("mu", ("mu_roll", "mu_pitch", "mu_yaw")),  # smooth dead-zone weight μ
    ("frozen", ("frozen",)),  # 1 while adaptation is held (link loss, unconfirmed mode)
    ("rotor", ("rotor_w1", "rotor_w2", "rotor_w3", "rotor_w4")),  # rad/s (batch only)
    ("substeps", ("substeps",)),  # replay: steps one log interval was cut into
    ("rec_sp", ("rec_sp_roll", "rec_sp_pitch", "rec_sp_yaw", "rec_sp_thrust")),  # logged
    ("rec_act", ("rec_act_0", "rec_act_1", "rec_act_2", "rec_act_3")),  # logged actuators
)
TRACE_COLUMNS: tuple[str, ...] = tuple(c for _, cols in GROUPS for c in cols)
N_TRACE = len(TRACE_COLUMNS)
_START = {g: TRACE_COLUMNS.index(cols[0]) for g, cols in GROUPS}
TR_T = _START["t"]
TR_TIME_BOOT = _START["clock"]
TR_MEAS = _START["meas"]
TR_TRUE = _START["true"]
TR_R = _START["r"]
TR_U = _START["u"]
TR_XM = _START["xm"]
TR_THETA = _START["theta"]
TR_ENORM = _START["enorm"]
TR_MU = _START["mu"]
TR_FROZEN = _START["frozen"]
TR_ROTOR = _START["rotor"]
TR_SUBSTEPS = _START["substeps"]
TR_REC_SP = _START["rec_sp"]
TR_REC_ACT = _START["rec_act"]


# Columns every source fills (the others are NaN where a source lacks them).
CORE_COLUMNS: tuple[int, ...] = tuple(
    TRACE_COLUMNS.index(c)
    for g, cols in GROUPS
    if g in ("t", "clock", "meas", "r", "u", "xm", "theta", "enorm", "mu", "frozen")
    for c in cols
)


def core_finite(rows: np.ndarray) -> bool:
    """Whether every column all sources fill is finite (a diverged flight is not)."""
    return bool(np.all(np.isfinite(rows[:, list(CORE_COLUMNS)]))) if len(rows) else True


def column(name: str) -> int:
    """Index of a trace column by name (KeyError-like ValueError naming the known ones)."""
    try:
        return TRACE_COLUMNS.index(name)
    except ValueError:
        raise ValueError(f"no trace column {name!r}; columns: {', '.join(TRACE_COLUMNS)}") from None


def empty_rows(n: int) -> np.ndarray:
    """n rows of NaN (the columns a source does not fill stay NaN)."""
    return np.full((n, N_TRACE), np.nan)


@hot
def trace_row(
    row: np.ndarray,
    t: float,
    time_boot: float,
    meas: np.ndarray,
    truth: np.ndarray,
    r4: np.ndarray,
    u: np.ndarray,
    diag: np.ndarray,
    frozen: float,
) -> None:
    """Fill the shared columns of one row at time ``t`` (``time_boot`` on the source's own
    clock) from the step's vectors (``diag`` of the step
    just taken: its xm is the reference state the sample was compared with). ``truth``
    is N_MEAS values, NaN where the plant's state is unknown."""
    row[TR_T] = t
    row[TR_TIME_BOOT] = time_boot
    for q in range(N_MEAS):
        row[TR_MEAS + q] = meas[q]
        row[TR_TRUE + q] = truth[q]
    for c in range(4):
        row[TR_R + c] = r4[c]
    for c in range(N_U):
        row[TR_U + c] = u[c]
    for i in range(3):
        b = i * N_DA
        row[TR_XM + 2 * i] = diag[b + D_XM0]
        row[TR_XM + 2 * i + 1] = diag[b + D_XM1]
        row[TR_THETA + i] = diag[b + D_THETA]
        row[TR_ENORM + i] = diag[b + D_ENORM]
        row[TR_MU + i] = diag[b + D_MU]
    row[TR_FROZEN] = frozen
