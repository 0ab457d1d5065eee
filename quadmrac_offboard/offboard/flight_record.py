"""What a flight did, kept as it happens: its score (the batch kernel's accumulators,
control/scoring.py), its trace (control/trace.py's schema), its events and its link
losses. No I/O; the session writes into it, the summary and ``fly --trace`` read it.

The trace is written in blocks of BLOCK rows, scored and traced by one compiled call per
sample into the block's next row: no array per sample. A full block goes to the sink (and
is kept, if asked); :meth:`FlightRecord.flush` hands over a block not yet full.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadmrac_offboard.common.jit import hot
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
BLOCK = 512  # trace rows per block (results.TraceWriter writes the same number at a time)


@hot
def _sample_into(
    metrics: np.ndarray,
    theta_ideal: np.ndarray,
    past_sup: bool,
    block: np.ndarray,
    i: int,
    t: float,
    time_boot: float,
    meas: np.ndarray,
    r4: np.ndarray,
    u: np.ndarray,
    diag: np.ndarray,
    frozen: float,
) -> None:
    """The score and the trace row ``i`` of ``block`` of one sample: what
    accumulate_sample, track_theta_peak and trace_row do, in one call from Python (each
    call costs more than its work)."""
    accumulate_sample(metrics, diag, theta_ideal, r4[R_Z] - meas[M_Z], past_sup)
    track_theta_peak(metrics, diag)
    trace_row(block[i], t, time_boot, meas, _NO_TRUTH, r4, u, diag, frozen)


def _new_block() -> np.ndarray:
    return np.full((BLOCK, N_TRACE), np.nan)  # the columns a flight has no value for


@dataclass
class FlightRecord:
    theta_ideal: np.ndarray
    bounds: dict[str, Bounds]
    sup_after_s: float
    metrics: np.ndarray = field(default_factory=lambda: np.zeros(N_MT))
    events: list[dict[str, Any]] = field(default_factory=list)
    # Each adaptation freeze: Θ̂ when telemetry was lost and when adaptation resumed.
    freezes: list[dict[str, Any]] = field(default_factory=list)
    loss_detect_s: list[float] = field(default_factory=list)  # last ATTITUDE -> detection
    lost_s: float = 0.0
    losses: int = 0
    dt_rejected: int = 0  # duplicate or reordered samples
    meas_rejected: int = 0  # samples with a non-finite field
    # Where the trace goes: kept in memory (virtual flights, tests) and/or streamed to a
    # writer with ``append_block(rows)`` (``fly --trace``: bounded memory), or else
    # ``append(row)`` per row.
    keep: bool = True
    sink: Any = None
    _kept: list[np.ndarray] = field(default_factory=list, init=False, repr=False)  # full blocks
    _block: np.ndarray = field(default_factory=_new_block, init=False, repr=False)
    _n: int = field(default=0, init=False)  # rows of _block filled
    _sunk: int = field(default=0, init=False)  # rows of _block given to a block sink
    sink_error: str | None = field(default=None, init=False)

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
    ) -> None:
        """One flown control step (``t`` into the flight, ``time_boot`` on the vehicle's
        clock): scored as the batch kernel scores it, and traced (the columns the flight
        has no value for are NaN)."""
        i = self._n
        block = self._block
        if i >= len(block):  # the compiled row write does not check its bounds
            raise IndexError(f"trace row {i} of a {len(block)}-row block")
        past_sup = t >= self.sup_after_s - 1e-9
        fz = 1.0 if frozen else 0.0
        _sample_into(
            self.metrics, self.theta_ideal, past_sup, block, i, t, time_boot, meas, r4, u, diag, fz
        )
        self.row_written()

    @property
    def next_row(self) -> tuple[np.ndarray, int]:
        """The block and the row the next sample goes into (the in-flight path writes it
        itself, with the same compiled call, then calls :meth:`row_written`)."""
        return self._block, self._n

    def row_written(self) -> None:
        """The block's next row holds a sample now."""
        i = self._n
        self._n = i + 1
        sink = self.sink
        if sink is not None and not hasattr(sink, "append_block"):
            try:
                sink.append(self._block[i])
            except OSError as exc:
                self._sink_failed(exc)
        if self._n == BLOCK:
            self._next_block()

    def _next_block(self) -> None:
        block_sink = self.sink is not None and hasattr(self.sink, "append_block")
        self.flush()
        if self.keep:
            self._kept.append(self._block)
        if self.keep or not block_sink:  # its rows are still referenced: a fresh block
            self._block = _new_block()
        # else the block is reused: every row is written whole again, by trace_row
        self._n = self._sunk = 0

    def flush(self) -> None:
        """Give a block sink the rows it has not had yet."""
        sink = self.sink
        if sink is not None and self._n > self._sunk and hasattr(sink, "append_block"):
            try:
                sink.append_block(self._block[self._sunk : self._n])
            except OSError as exc:
                self._sink_failed(exc)
            self._sunk = self._n

    def _sink_failed(self, exc: OSError) -> None:
        """The trace's file refused rows (a full disk): the trace stops there, the flight
        and its score do not (the rows kept in memory, if any, stay)."""
        self.sink_error = f"{getattr(self.sink, 'path', 'trace')}: {exc.strerror or exc}"
        self.sink = None
        t = float(self._block[max(self._n - 1, 0), 0])  # the latest row's t_s
        self.event(t, "trace_error", f"trace: {self.sink_error}; no more rows written")

    @property
    def trace(self) -> list[np.ndarray]:
        """The rows kept, one array each (empty unless ``keep``)."""
        return list(self.trace_array()) if self.keep else []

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
        """The rows kept, as one new array."""
        if not self.keep:
            return np.zeros((0, N_TRACE))
        return np.concatenate([*self._kept, self._block[: self._n]])
