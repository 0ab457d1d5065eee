"""The notebook face of the package: one import, results with named columns.

    from quadmrac_offboard import load_config, simulate, fly_virtual, replay

    cfg = load_config("demo", run__duration_s=20)     # a bundled name, a file, or None
    run = simulate(cfg)                               # the batch model, with its trace
    run.metrics.axes["roll"].e_rms
    run.table()                                       # a DataFrame (pandas) or records
    flight = fly_virtual(cfg, "motor_loss")           # a MAVLink flight, virtual clock
    rep = replay("flight.tlog")                       # a log through the controller

Every trace has the columns of ``TRACE_COLUMNS`` (control/trace.py), whichever of the
three produced it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from quadmrac_offboard.common.config import ExperimentConfig, resolve_config
from quadmrac_offboard.common.config import load_config as _load_config
from quadmrac_offboard.common.fault_profile import FaultProfile, load_profile, resolve_profile
from quadmrac_offboard.control.scoring import RunMetrics
from quadmrac_offboard.control.trace import TRACE_COLUMNS
from quadmrac_offboard.experiments.simulate import RunResult
from quadmrac_offboard.faults.virtual_flight import VirtualFlightResult
from quadmrac_offboard.replay import ReplayResult
from quadmrac_offboard.results import table


def load_config(path: str | Path | None = None, **overrides: Any) -> ExperimentConfig:
    """A configuration: a TOML file, a bundled name (``"paper"``, ``"demo"``,
    ``"fault_suite"``...) or, with no argument, the paper's calibrated set-up; keyword
    overrides are dotted fields with ``__`` (``mrac__sigma=0.01``)."""
    cfg = _load_config(resolve_config(path) if path is not None else None)
    return cfg.replace(**overrides) if overrides else cfg


def _cfg(cfg: ExperimentConfig | str | Path | None) -> ExperimentConfig:
    return cfg if isinstance(cfg, ExperimentConfig) else load_config(cfg)


def simulate(cfg: ExperimentConfig | str | Path | None = None, record: bool = True) -> RunResult:
    """One run of the batch model (the compiled closed loop); ``.table()`` for its trace."""
    from quadmrac_offboard.experiments.simulate import simulate as _simulate

    return _simulate(_cfg(cfg), record=record)


def simulate_batch(cfgs: Sequence[ExperimentConfig]) -> list[RunMetrics]:
    """Many runs in parallel (norms only, no traces)."""
    from quadmrac_offboard.experiments.simulate import simulate_batch as _batch

    return _batch(cfgs)


def fly_virtual(
    cfg: ExperimentConfig | str | Path | None = "demo",
    profile: FaultProfile | str | Path | None = None,
    duration_s: float | None = None,
) -> VirtualFlightResult:
    """A flight of the controller against the simulated vehicle over MAVLink frames, on a
    virtual clock (reproducible, faster than real time), with a fault profile (a
    FaultProfile, a file or a bundled name such as ``"motor_loss"``; None: no faults)."""
    from quadmrac_offboard.faults.virtual_flight import fly_virtual as _fly

    if profile is None:
        profile = "clean"
    if not isinstance(profile, FaultProfile):
        profile = load_profile(resolve_profile(profile))
    return _fly(_cfg(cfg), profile, duration_s)


def replay(
    path: str | Path,
    cfg: ExperimentConfig | str | Path | None = "demo",
    reference: str = "auto",
    sysid: int | None = None,
) -> ReplayResult:
    """A recorded flight log (tlog, PX4 ULog or ArduPilot DataFlash, told by its bytes)
    through the controller: what it would have commanded, session by session."""
    from quadmrac_offboard.replay import read_any, replay_log

    return replay_log(_cfg(cfg), read_any(path, sysid), None, reference)


__all__ = [
    "TRACE_COLUMNS",
    "fly_virtual",
    "load_config",
    "replay",
    "simulate",
    "simulate_batch",
    "table",
]
