"""What a flight did, kept as it happens: its score (the batch kernel's accumulators,
control/scoring.py), its trace (control/trace.py's schema), its events and its link
losses. No I/O; the session writes into it, the summary and ``fly --trace`` read it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadmrac_offboard.control.design import Bounds
from quadmrac_offboard.control.layout import AXES, M_Z, N_MEAS
from quadmrac_offboard.control.reference import R_Z
from quadmrac_offboard.control.scoring import (
    MT_N,
    N_MT,
    accumulate_sample,
    metrics_from_vector,
    track_theta_peak,
)
from quadmrac_offboard.control.trace import N_TRACE, trace_row

_NO_TRUTH = np.full(N_MEAS, np.nan)  # a flight does not know the plant's true state


@dataclass
class FlightRecord:
    theta_ideal: np.ndarray
    bounds: dict[str, Bounds]
    sup_after_s: float
    metrics: np.ndarray = field(default_factory=lambda: np.zeros(N_MT))
    trace: list[np.ndarray] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    # Each adaptation freeze: Θ̂ when telemetry was lost and when adaptation resumed.
    freezes: list[dict[str, Any]] = field(default_factory=list)
    loss_detect_s: list[float] = field(default_factory=list)  # last ATTITUDE -> detection
    lost_s: float = 0.0
    losses: int = 0
    dt_rejected: int = 0  # duplicate or reordered samples
    meas_rejected: int = 0  # samples with a non-finite field
    # Where the trace goes: kept in memory (virtual flights, tests) and/or streamed to a
    # writer with ``append`` (``fly --trace``: bounded memory).
    keep: bool = True
    sink: Any = None

    def event(self, t_s: float, kind: str, text: str) -> None:
        self.events.append({"t_s": round(t_s, 4), "kind": kind, "text": text})

    def sample(
        self,
        t: float,
        time_boot: float,
        meas: np.ndarray,
        r4: np.ndarray,
        u: np.ndarray,
        diag: np.ndarray,
        frozen: bool,
    ) -> np.ndarray:
        """One flown control step (``t`` into the flight, ``time_boot`` on the vehicle's
        clock): scored as the batch kernel scores it, and traced; returns its trace row
        (the columns the flight has no value for are NaN, for the caller to fill)."""
        past_sup = t >= self.sup_after_s - 1e-9
        accumulate_sample(self.metrics, diag, self.theta_ideal, r4[R_Z] - meas[M_Z], past_sup)
        track_theta_peak(self.metrics, diag)
        row = np.empty(N_TRACE)
        row[:] = np.nan
        trace_row(row, t, time_boot, meas, _NO_TRUTH, r4, u, diag, 1.0 if frozen else 0.0)
        if self.keep:
            self.trace.append(row)
        if self.sink is not None:
            self.sink.append(row)
        return row

    @property
    def samples(self) -> int:
        return int(self.metrics[MT_N])

    def axes_summary(self, theta_final: np.ndarray, sample_period_s: float) -> dict[str, Any]:
        """Per axis: the tables' norms, Θ̂ at the end and the bounds c1, c2."""
        norms = metrics_from_vector(self.metrics, self.theta_ideal, sample_period_s)
        out = {}
        for i, ax in enumerate(AXES):
            a = norms.axes[ax]
            out[ax] = {
                "e_rms": a.e_rms,
                "e_norm_discrete": a.e_norm_discrete,
                "e_sup": a.e_sup,
                "theta_err_norm_discrete": a.theta_err_norm_discrete,
                "theta_hat_final": float(theta_final[i]),
                "theta_hat_max_abs": a.theta_hat_max_abs,
                "theta_ideal": float(self.theta_ideal[i]),
                "c1": self.bounds[ax].c1,
                "c2": self.bounds[ax].c2,
            }
        return out

    def altitude_e_rms(self, sample_period_s: float) -> float:
        return metrics_from_vector(self.metrics, self.theta_ideal, sample_period_s).altitude_e_rms

    def trace_array(self) -> np.ndarray:
        return np.array(self.trace) if self.trace else np.zeros((0, N_TRACE))
