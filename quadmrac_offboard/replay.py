"""``quadmrac replay``: a recorded flight through the MRAC, or re-sent as a live vehicle.

Offline (``--out``): any log a user has (a tlog, a PX4 ULog, an ArduPilot DataFlash log;
the format is told by the bytes, quadmrac_offboard/logs) is read into a
:class:`~quadmrac_offboard.logs.FlightLog`, and each of its sessions (stretches of the
vehicle's clock cut at reboots and at holes over ``GAP_S``) goes through the controller's
step function on its own: the controller is reset at the session's first sample, never
steps across a gap, and its time never runs backwards. The result is what the MRAC would
have commanded, one row per attitude sample in the trace schema every flight uses
(control/trace.py), with the recorded setpoints and actuator controls beside it. The
measurement is built, the rest state averaged and the flight scored by the flight's own
helpers (offboard/signals.py, offboard/flight_record.py) and ``controller_for(cfg)``.

References (``--reference``), per session:

- ``level``: roll and pitch 0, yaw the recorded heading, altitude the recorded altitude.
- ``recorded``: the log's own attitude setpoints where the session has them (ATTITUDE_TARGET
  / SET_ATTITUDE_TARGET, vehicle_attitude_setpoint, ATT.Des*), ``level`` elsewhere.
- ``auto`` (default): ``recorded`` for a session with attitude setpoints, else ``level``.
- ``config``: the configured command profile from the instant the vehicle armed, as
  ``quadmrac fly`` did, the reference models started at the pre-arm attitude averaged over
  the samples since the first setpoint sent to the vehicle: a log of our own flight replays
  to the commands the controller sent (tests/test_replay.py).

Yaw, wrapped everywhere: the step unwraps the measured yaw internally (a ±π crossing is no
2π step) and compares it with r_yaw as given, so a reference held at one heading on a
vehicle that turns many times is tens of radians off. Replay therefore feeds the step the
recorded heading unwrapped within the session (the wrapped value plus whole turns, so a
flight that never crosses ±π is stepped on its own numbers) and puts r_yaw on the same
unwrapped scale: ``level`` follows the heading, ``recorded`` is the heading plus the
wrapped difference setpoint - heading. The yaw error is then that wrapped difference.

Sample rates: a step integrates the reference models with RK4 and Θ̂ with explicit Euler.
A log at a few Hz (a telemetry radio) would make one Euler step span 100-500 ms, which
with Γ in the thousands is unstable, so each interval longer than the control period is
cut into equal sub-steps no longer than it, the measurement held (zero-order hold). The
adaptation then runs on held samples: below ``LOW_RATE_HZ`` Θ̂ is indicative only, and
replay warns (``--strict`` refuses). A vehicle that is not a multirotor is warned about
(or refused) the same way.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import socket
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.errors import QuadmracError
from quadmrac_offboard.common.links import LinkSpec
from quadmrac_offboard.common.sinks import open_sink
from quadmrac_offboard.control.build import axis_bounds, built_output, controller_for
from quadmrac_offboard.control.controller import MracController
from quadmrac_offboard.control.layout import AXES, M_PSI, M_Z, N_MEAS, S_THETA, U_TX
from quadmrac_offboard.control.reference import N_R
from quadmrac_offboard.control.scoring import (
    MT_MAX_THETA_ABS,
    MT_SUP_E,
    MT_SUP_TH,
    MT_THETA_FINAL,
    MT_Z_FINAL,
    N_MT,
)
from quadmrac_offboard.control.trace import (
    TR_REC_ACT,
    TR_REC_SP,
    TR_SUBSTEPS,
    TR_T,
    TR_U,
    TRACE_COLUMNS,
    column,
    empty_rows,
)
from quadmrac_offboard.logs import FlightLog, LogFormatError, Session, read_log
from quadmrac_offboard.logs.tlog import choose_vehicle, tlog_flightlog
from quadmrac_offboard.logs.tlog_reader import Records, TlogReport, read_tlog
from quadmrac_offboard.offboard import signals
from quadmrac_offboard.offboard.commands import CommandSource
from quadmrac_offboard.offboard.flight_record import FlightRecord
from quadmrac_offboard.offboard.plots import OUTPUT_LABELS, _save, theta_hat_figure
from quadmrac_offboard.results import table, write_trace_csv

LOG = logging.getLogger(__name__)
GAP_S = 1.0  # a longer hole in the attitude stream ends a session
LOW_RATE_HZ = 30.0  # below this Θ̂ is indicative only: warned (refused with --strict)
REFERENCES = ("auto", "level", "recorded", "config")
COLUMNS = TRACE_COLUMNS
_ATTITUDE_NAME = {"tlog": "ATTITUDE", "ulog": "vehicle_attitude", "dataflash": "ATT"}
_TWO_PI = 2.0 * math.pi


@dataclass
class ReplayResult:
    rows: np.ndarray  # (N, N_TRACE): control/trace.py's columns, the sessions one after another
    summary: dict[str, Any]

    def table(self) -> Any:
        """The rows with named columns (a pandas DataFrame, or a structured array)."""
        return table(self.rows)


# ---------------------------------------------------------------- what is stepped on
def unwrap_heading(yaw: np.ndarray) -> np.ndarray:
    """The heading made continuous: each sample plus the whole turns crossed since the
    first (wrapped differences, as the step takes them). Without a ±π crossing the values
    are the recorded ones, bit for bit."""
    if yaw.size < 2:
        return yaw.copy()
    turns = np.concatenate(([0.0], np.cumsum(np.round(-np.diff(yaw) / _TWO_PI))))
    return yaw + _TWO_PI * turns if turns.any() else yaw.copy()


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % _TWO_PI - math.pi


@dataclass
class SessionInputs:
    """A session as the step sees it: measurements (N x N_MEAS: Euler rates, the heading
    unwrapped, z up) and what the log recorded beside them; ``usable`` marks the samples
    whose measurement is finite (the others are skipped and counted)."""

    meas: np.ndarray
    usable: np.ndarray
    rec_sp: np.ndarray  # (N, 4): roll, pitch, yaw, thrust setpoints as recorded
    rec_act: np.ndarray  # (N, 4): the recorded actuator controls
    notes: list[str]


def session_inputs(s: Session) -> SessionInputs:
    """The measurements of one session: body rates to Euler rates at the recorded attitude
    (offboard/signals.py, as the flight converts them), or, where the log has no rates at
    all, the attitude differentiated; altitude held forward (and backward before its first
    sample), 0 where the log has none."""
    notes: list[str] = []
    psi = unwrap_heading(s.yaw)
    z = s.z_m.copy()
    vz = s.vz_mps.copy()
    if np.isfinite(z).any():
        ok = np.isfinite(z)
        idx = np.where(ok, np.arange(z.size), 0)
        np.maximum.accumulate(idx, out=idx)  # last finite sample at or before each
        first = int(np.argmax(ok))
        idx[:first] = first
        z = z[idx]
        vz = np.where(np.isfinite(vz), vz, 0.0)
    else:
        z = np.zeros_like(z)
        vz = np.zeros_like(vz)
        notes.append("no altitude: z taken as 0, the altitude PID holds it")
    if np.isfinite(s.p).any() or np.isfinite(s.q).any() or np.isfinite(s.r).any():
        meas = signals.measurements(s.roll, s.pitch, psi, s.p, s.q, s.r, z, vz)
    else:
        zero = np.zeros(len(s))
        meas = signals.measurements(s.roll, s.pitch, psi, zero, zero, zero, z, vz)
        t = s.t_s
        for k, ang in ((1, s.roll), (3, s.pitch), (5, psi)):
            meas[:, k] = np.gradient(ang, t)
        notes.append("no body rates in the log: Euler rates differentiated from the attitude")
    rec_sp = np.column_stack([s.sp_roll, s.sp_pitch, s.sp_yaw, s.sp_thrust])
    rec_act = np.column_stack([s.act_roll, s.act_pitch, s.act_yaw, s.act_thrust])
    return SessionInputs(meas, np.isfinite(meas).all(axis=1), rec_sp, rec_act, notes)


def session_offsets(sessions: list[Session]) -> list[float]:
    """Where each session starts on the replay's time axis (``t_s``): a hole on the same
    clock keeps its length; after a reboot the record stamps' gap (tlogs) if it is longer
    than a control period, else ``GAP_S`` (the vehicle's clock cannot tell). Never back."""
    out: list[float] = []
    for k, s in enumerate(sessions):
        if k == 0:
            out.append(0.0)
            continue
        prev = sessions[k - 1]
        end = out[-1] + prev.duration_s
        if s.t_s[0] > prev.t_s[-1]:  # the same clock: a hole in the stream
            out.append(out[-1] + float(s.t_s[0] - prev.t_s[0]))
            continue
        wall_gap = s.wall_t0_s - (prev.wall_t0_s + prev.duration_s)
        out.append(end + (wall_gap if math.isfinite(wall_gap) and wall_gap > 0 else GAP_S))
    return out


def log_rows(log: FlightLog) -> np.ndarray:
    """What replay steps on, in the trace schema without the controller (``quadmrac log
    convert``): time, the measurement, the recorded setpoints and actuators; NaN elsewhere."""
    parts = []
    for s, off in zip(log.sessions, session_offsets(log.sessions), strict=True):
        inp = session_inputs(s)
        rows = empty_rows(len(s))
        rows[:, TR_T] = off + (s.t_s - s.t_s[0])
        rows[:, column("time_boot_s")] = s.t_s
        rows[:, column("phi") : column("phi") + N_MEAS] = inp.meas
        rows[:, TR_REC_SP : TR_REC_SP + 4] = inp.rec_sp
        rows[:, TR_REC_ACT : TR_REC_ACT + 4] = inp.rec_act
        parts.append(rows)
    return np.concatenate(parts) if parts else empty_rows(0)


# ---------------------------------------------------------------- warnings
def vehicle_warning(log: FlightLog) -> str | None:
    """One line if the vehicle is not (known to be) a multirotor."""
    v = log.vehicle
    if v.vehicle_type == "multirotor":
        return None
    what = {
        "fixed_wing": "a fixed-wing aircraft",
        "rover": "a rover or boat",
        "submarine": "a submarine",
        "vtol": "a VTOL (multirotor and fixed wing in one)",
    }.get(v.vehicle_type, "of unknown type")
    detail = f" ({v.detail})" if v.detail else ""
    return (
        f"{log.path}: the vehicle is {what}{detail}, not a multirotor: the quadrotor MRAC's "
        "commands and Θ̂ mean little for it"
    )


def rate_warning(log: FlightLog, rates: list[float], period_s: float) -> str | None:
    """One line if a session's attitude rate is below LOW_RATE_HZ."""
    low = [(k, r) for k, r in enumerate(rates) if 0 < r < LOW_RATE_HZ]
    if not low:
        return None
    where = "" if len(rates) == 1 else f" in session(s) {', '.join(str(k) for k, _ in low)}"
    worst = min(r for _, r in low)
    return (
        f"{log.path}: attitude at {worst:.1f} Hz{where} (below {LOW_RATE_HZ:g} Hz): each "
        f"interval is cut into {period_s * 1000:g} ms sub-steps on a held sample; Θ̂ is "
        "indicative only"
    )


def _us(dt_s: float) -> float:
    """A time difference to the microsecond: every log's clock ticks in whole µs (ULog,
    DataFlash) or ms (MAVLink), so this undoes the rounding of seconds as floats (a 4 ms
    step is 0.004 exactly, and the step's cached transition for that dt stays valid)."""
    return round(dt_s * 1e6) / 1e6


def session_rate(s: Session) -> float:
    d = np.round(np.diff(s.t_s) * 1e6) / 1e6
    return 1.0 / float(np.median(d)) if d.size else 0.0


# ---------------------------------------------------------------- the replay
def _combine(vectors: list[np.ndarray]) -> np.ndarray:
    """Sessions' metric vectors as one run's: sums add, sup norms and peaks take the
    largest, the final values are the last session's."""
    out = np.zeros(N_MT)
    for v in vectors:
        sup = list(range(MT_SUP_E, MT_SUP_E + 3)) + list(range(MT_SUP_TH, MT_SUP_TH + 3))
        sup += list(range(MT_MAX_THETA_ABS, MT_MAX_THETA_ABS + 3))
        last = [*range(MT_THETA_FINAL, MT_THETA_FINAL + 3), MT_Z_FINAL]
        summed = [i for i in range(N_MT) if i not in sup and i not in last]
        out[summed] += v[summed]
        out[sup] = np.maximum(out[sup], v[sup])
        out[last] = v[last]
    return out


def _add_u_rms(axes: dict[str, Any], rows: np.ndarray) -> None:
    for j, ax in enumerate(AXES):
        u = rows[:, TR_U + U_TX + j]
        axes[ax]["u_rms"] = float(np.sqrt(np.mean(u**2))) if len(rows) else 0.0


def _reference_plan(
    s: Session, inp: SessionInputs, reference: str
) -> tuple[np.ndarray | None, str, str]:
    """r for every sample of a session (None for ``config``: from the command profile),
    the kind used and its description."""
    psi = inp.meas[:, M_PSI]
    r = np.zeros((len(s), N_R))
    r[:, 2] = psi
    r[:, 3] = inp.meas[:, M_Z]
    if reference == "config":
        return None, "config", ""
    sp = inp.rec_sp[:, :3]
    have = np.isfinite(sp).all(axis=1)
    kind = reference
    if reference == "auto":
        kind = "recorded" if have.any() else "level"
    if kind == "level":
        why = " (no attitude setpoints in the session)" if reference == "auto" else ""
        return r, "level", "level: roll and pitch 0, yaw the recorded heading" + why
    r[have, 0] = sp[have, 0]
    r[have, 1] = sp[have, 1]
    r[have, 2] = psi[have] + _wrap(sp[have, 2] - s.yaw[have])
    src = s.sources.get("attitude_setpoint", "attitude setpoints")
    if not have.any():
        return r, "recorded", f"recorded: {src} has no sample in the session; level throughout"
    if have.all():
        return r, "recorded", f"recorded: {src}, every sample"
    missing = int(np.count_nonzero(~have))
    return r, "recorded", f"recorded: {src}; level on the {missing} samples without one"


def replay_log(
    cfg: ExperimentConfig,
    log: FlightLog,
    progress: Callable[[int, int], None] | None = None,
    reference: str = "auto",
    strict: bool = False,
) -> ReplayResult:
    """Run every session of a log through the MRAC; pure (no files)."""
    if reference not in REFERENCES:
        raise QuadmracError(f"--reference: expected {', '.join(REFERENCES)}, got {reference!r}")
    if not log.sessions:
        what = _ATTITUDE_NAME.get(log.format, "attitude")
        asked = [n.split(":")[0] for n in log.notes if n.startswith("no ATTITUDE from system")]
        if log.format == "tlog" and asked:  # --sysid named a system that sent none
            raise QuadmracError(f"{log.path}: {asked[0]} in the log; nothing to replay")
        raise QuadmracError(f"{log.path}: no {what} at all in the log; nothing to replay")
    period = cfg.run.control_period_s
    rates = [session_rate(s) for s in log.sessions]
    warnings = [w for w in (vehicle_warning(log), rate_warning(log, rates, period)) if w]
    if strict and warnings:
        raise QuadmracError(f"{warnings[0]} (refused: --strict)")
    vectors = controller_for(cfg)
    bounds = axis_bounds(vectors, cfg.mrac.sigma, cfg.perturbation.zeta_max)
    cp = CommandSource(cfg) if reference == "config" else None
    offsets = session_offsets(log.sessions)
    total = sum(len(s) for s in log.sessions)
    done = 0
    parts: list[np.ndarray] = []
    metrics: list[np.ndarray] = []
    per_session: list[dict[str, Any]] = []
    dts: list[np.ndarray] = []
    rejected = 0
    notes = list(log.notes)
    ctrl = MracController(vectors)
    for k, (s, off) in enumerate(zip(log.sessions, offsets, strict=True)):
        inp = session_inputs(s)
        notes.extend(f"session {k}: {n}" for n in inp.notes)
        plan, kind, ref_text = _reference_plan(s, inp, reference)
        if cp is not None:
            ref_text = f"the configured commands from arming: {cp.description}"
        score = FlightRecord(vectors.theta_ideal, bounds, cfg.metrics.sup_after_s)
        ctrl = MracController(vectors)  # a session on its own: nothing carried over
        meas, usable = inp.meas, inp.usable
        n = len(s)
        t_s = s.t_s
        r4 = np.zeros(N_R)
        t0: float | None = None
        t_prev: float | None = None
        rest_sum, rest_n = np.zeros(N_MEAS), 0
        armed, streaming = s.armed, s.streaming
        times = t_s.tolist()  # Python floats: the loop below is per sample
        ok, on, live = usable.tolist(), armed.tolist(), streaming.tolist()
        used: list[int] = []  # the samples stepped on, and their sub-steps
        subs: list[int] = []
        for i in range(n):
            if not ok[i]:
                score.meas_rejected += 1
                continue
            m = meas[i]
            ti = times[i]
            if cp is not None:
                if not on[i]:
                    if live[i]:
                        rest_sum += m
                        rest_n += 1
                    continue  # before arming there is no flight to command
                if t0 is None:
                    t0 = ti
                    ctrl.reset(signals.rest_state(rest_sum, rest_n, m) if rest_n else m)
                cp.at(ti - t0, r4)
            else:
                if t0 is None:
                    t0 = ti
                    ctrl.reset(m)
                r4 = plan[i]  # type: ignore[index]
            sub = 1
            if t_prev is None:
                dt = period
            else:
                dt = _us(ti - t_prev)
                sub = max(1, math.ceil(dt / period - 1e-9))
            t_prev = ti
            for _ in range(sub):
                u = ctrl.step(m, r4, dt / sub)
            score.sample(_us(ti - t0), ti, m, r4, u, ctrl.diag, False)
            used.append(i)
            subs.append(sub)
            if progress is not None and len(used) % 2000 == 0:
                progress(done + len(used), total)
        done += len(used)
        rejected += score.meas_rejected
        arr = score.trace_array()
        if len(arr):  # what replay adds to the flight's row, for all samples at once
            at = np.asarray(used)
            if cp is None:  # on the replay's time axis (config: the flight's, from arming)
                arr[:, TR_T] = off + np.round((t_s[at] - t_s[0]) * 1e6) / 1e6
            else:
                arr[:, TR_T] += off
            arr[:, TR_SUBSTEPS] = subs
            arr[:, TR_REC_SP : TR_REC_SP + 4] = inp.rec_sp[at]
            arr[:, TR_REC_ACT : TR_REC_ACT + 4] = inp.rec_act[at]
        if cp is not None and not len(arr):
            notes.append(f"session {k}: never armed; nothing replayed with --reference config")
        score.metrics[MT_THETA_FINAL : MT_THETA_FINAL + 3] = ctrl.state[S_THETA : S_THETA + 3]
        score.metrics[MT_Z_FINAL] = arr[-1, column("z")] if len(arr) else math.nan
        metrics.append(score.metrics.copy())
        parts.append(arr)
        d = np.diff(s.t_s)
        dts.append(d)
        axes = score.axes_summary(ctrl.state[S_THETA : S_THETA + 3], period)
        _add_u_rms(axes, arr)
        starts = (
            "log start"
            if k == 0
            else (
                f"after a hole of {s.t_s[0] - log.sessions[k - 1].t_s[-1]:.3g} s"
                if s.t_s[0] > log.sessions[k - 1].t_s[-1]
                else "after a reboot (the vehicle's clock restarted)"
            )
        )
        per_session.append(
            {
                "index": k,
                "starts": starts,
                "t_start_s": float(arr[0, TR_T]) if len(arr) else off,
                "time_boot_start_s": float(s.t_s[0]),
                "duration_s": s.duration_s,
                "samples": len(arr),
                "attitude_rate_hz": rates[k],
                "reference": kind,
                "reference_detail": ref_text,
                "altitude_source": s.sources.get("altitude"),
                "modes": [[round(t, 3), name] for t, name in s.modes[:20]],
                "armed_s": float(np.sum(np.diff(s.t_s)[s.armed[:-1]])) if len(s) > 1 else 0.0,
                "axes": axes,
            }
        )
    if progress is not None:
        progress(total, total)
    rows = np.concatenate(parts) if parts else empty_rows(0)
    combined = _combine(metrics)
    score = FlightRecord(vectors.theta_ideal, bounds, cfg.metrics.sup_after_s)
    score.metrics[:] = combined
    axes = score.axes_summary(combined[MT_THETA_FINAL : MT_THETA_FINAL + 3], period)
    _add_u_rms(axes, rows)
    all_dt = np.round(np.concatenate(dts) * 1e6) / 1e6 if dts else np.zeros(0)
    rate = 1.0 / float(np.median(all_dt)) if all_dt.size else 0.0
    if rejected:
        notes.append(f"{rejected} samples without a finite measurement skipped")
    refs = list(dict.fromkeys(p["reference_detail"] for p in per_session))
    v = log.vehicle
    summary = {
        "file": log.path,
        "format": log.format,
        "vehicle": {"sysid": v.sysid, "compid": v.compid}
        if log.format == "tlog"
        else {"sysid": v.sysid},
        "vehicle_type": v.vehicle_type,
        "autopilot": v.autopilot,
        "vehicle_detail": v.detail,
        "samples": len(rows),
        "duration_s": float(sum(s.duration_s for s in log.sessions)),
        "attitude_rate_hz": rate,
        "reference": refs[0] if len(refs) == 1 else "; ".join(refs),
        "altitude_source": log.sessions[0].sources.get("altitude"),
        "sessions": per_session,
        "reboots": sum(1 for p in per_session if "reboot" in p["starts"]),
        "gaps": sum(1 for p in per_session if "hole" in p["starts"]),
        "axes": axes,
        "warnings": warnings,
        "damage": log.damage,
        "reader": log.reader,
        "notes": notes,
    }
    return ReplayResult(rows, summary)


def replay_records(
    cfg: ExperimentConfig,
    buf: bytes,
    recs: Records,
    report: TlogReport,
    sysid: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    reference: str = "auto",
    strict: bool = False,
) -> ReplayResult:
    """A tlog already read (:func:`~quadmrac_offboard.logs.tlog_reader.read_tlog`) through
    the MRAC: its vehicle's sessions (logs/tlog.py), then :func:`replay_log`."""
    log = tlog_flightlog(report.path, buf, recs, report, sysid, GAP_S)
    return replay_log(cfg, log, progress, reference, strict)


def read_any(path: str | Path, sysid: int | None = None) -> FlightLog:
    """A log of any format (told by its bytes), or a one-line error naming the file."""
    try:
        log = read_log(path, GAP_S, sysid)
    except LogFormatError as exc:
        raise QuadmracError(str(exc)) from None
    if sysid is not None and log.format != "tlog":
        log.notes.append(f"--sysid {sysid}: a {log.format} log is one vehicle's; ignored")
    return log


# ---------------------------------------------------------------- plots
def _broken(rows: np.ndarray, t_col: int, period: float) -> np.ndarray:
    """A NaN row wherever time jumps by more than a few periods (a session boundary or
    skipped samples), so that matplotlib breaks the line there instead of bridging it."""
    if len(rows) < 2:
        return rows
    jump = np.flatnonzero(np.diff(rows[:, t_col]) > max(5 * period, 0.5)) + 1
    if not jump.size:
        return rows
    return np.insert(rows, jump, np.nan, axis=0)


PLOT_WIDTH_IN = 10.0  # the replay figures' width


def _envelope(rows: np.ndarray, buckets: int) -> np.ndarray:
    """Long traces drawn as their envelope: each run of samples (``buckets`` of them, one
    per pixel column of the figure) becomes two rows, its minimum and maximum (NaN where
    the run has no value). At the figure's width this draws what every sample would
    (spikes kept); Agg's time goes with the vertices, so a 10-minute log plots in a
    fraction of the time. The NaN rows that break lines (:func:`_broken`) are kept: each
    stretch between them is reduced on its own."""
    n = len(rows)
    if n < 3 * buckets:
        return rows
    breaks = np.flatnonzero(np.isnan(rows[:, TR_T]))
    parts: list[np.ndarray] = []
    for lo, hi in itertools.pairwise([-1, *breaks.tolist(), n]):
        seg = rows[lo + 1 : hi]
        if len(seg):
            k = max(1, math.ceil(n / buckets))
            pad = (-len(seg)) % k
            b = np.concatenate((seg, np.full((pad, seg.shape[1]), np.nan))).reshape(
                -1, k, seg.shape[1]
            )
            # fmin/fmax skip NaN and give NaN for an all-NaN run without the warning
            # nanmin raises (warnings.catch_warnings is process-wide: it races with the
            # CSV thread beside the plots)
            two = np.stack((np.fmin.reduce(b, axis=1), np.fmax.reduce(b, axis=1)), axis=1)
            tt = b[:, :, TR_T]
            ok = ~np.isnan(tt)
            n_ok = ok.sum(axis=1)
            mean_t = np.where(ok, tt, 0.0).sum(axis=1) / np.maximum(n_ok, 1)
            two[:, :, TR_T] = np.where(n_ok > 0, mean_t, np.nan)[:, None]
            parts.append(two.reshape(-1, seg.shape[1]))
        if hi < n:
            parts.append(rows[hi : hi + 1])  # the break itself
    return np.concatenate(parts)


def replay_plots(
    rows: np.ndarray,
    out: Path,
    fmt: str = "png",
    dpi: float = 150,
    output: str = "actuator",
    session_starts: list[float] | None = None,
) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not len(rows):
        return []
    period = float(np.median(np.diff(rows[:, TR_T]))) if len(rows) > 1 else 0.0
    rows = _envelope(_broken(rows, TR_T, period), int(PLOT_WIDTH_IN * dpi))
    c = {name: rows[:, i] for i, name in enumerate(COLUMNS)}
    t = c["t_s"]
    xlabel = "replay time (s): the sessions one after another, breaks at gaps"
    starts = (session_starts or [])[1:]

    def mark(ax: Any) -> None:
        for x in starts:
            ax.axvline(x, color="0.6", lw=0.6, ls="-.")

    files = []
    fig, ax = plt.subplots(3, 1, figsize=(PLOT_WIDTH_IN, 8), sharex=True)
    for i, (name, ang) in enumerate((("roll", "phi"), ("pitch", "theta"), ("yaw", "psi"))):
        ax[i].plot(t, c[ang], lw=0.6, color="0.5", label="recorded attitude")
        ax[i].plot(t, c[f"xm_{name}"], lw=1.0, label=r"MRAC reference model $x_m$")
        ax[i].plot(t, c[f"r_{name}"], lw=1.0, ls="--", color="k", label="reference $r$")
        rec = c[f"rec_sp_{name}"]
        if np.isfinite(rec).any():
            if name == "yaw":  # on the unwrapped heading's scale, as r_yaw
                rec = c["psi"] + _wrap(rec - c["psi"])
            ax[i].plot(t, rec, lw=0.8, ls=":", label="recorded setpoint")
        ax[i].set_ylabel(f"$\\{ang}$ (rad)")
        ax[i].grid(alpha=0.3)
        mark(ax[i])
    ax[2].set_xlabel(xlabel)
    ax[0].legend(loc="upper center", bbox_to_anchor=(0.5, 1.3), ncol=4, fontsize=8)
    fig.suptitle("Replay: recorded attitude and the MRAC's reference (yaw unwrapped)")
    files.append(_save(fig, out / f"replay_attitude.{fmt}", dpi))

    fig, ax = plt.subplots(3, 1, figsize=(PLOT_WIDTH_IN, 8), sharex=True)
    for i in range(3):
        ax[i].plot(t, c[("u_tx", "u_ty", "u_tz")[i]], lw=0.8, label="MRAC command")
        rec = c[f"rec_act_{i}"]
        if np.isfinite(rec).any():
            ax2 = ax[i].twinx()
            ax2.plot(t, rec, lw=0.6, color="C1", label="recorded actuator (normalised)")
            ax2.set_ylabel("recorded [-1, 1]")
            ax2.legend(loc="lower right", fontsize=8)
        ax[i].set_ylabel(OUTPUT_LABELS[output][1 + i])
        ax[i].legend(loc="upper right", fontsize=8)
        ax[i].grid(alpha=0.3)
        mark(ax[i])
    ax[2].set_xlabel(xlabel)
    fig.suptitle("Replay: what the MRAC would have commanded")
    files.append(_save(fig, out / f"replay_commands.{fmt}", dpi))

    files.append(
        theta_hat_figure(
            t,
            c,
            xlabel,
            "Replay: adaptive parameter estimates",
            out / f"replay_theta_hat.{fmt}",
            dpi=dpi,
        )
    )
    return files


def run_replay(
    cfg: ExperimentConfig,
    path: str,
    out: Path,
    sysid: int | None,
    progress_bar: bool,
    reference: str = "auto",
    fmt: str = "png",
    dpi: float = 150,
    strict: bool = False,
) -> int:
    log = read_any(path, sysid)
    bar: Any = None
    if progress_bar:
        from tqdm import tqdm

        bar = tqdm(total=0, unit="sample", desc="replay", file=sys.stderr)

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.n = done
            bar.refresh()

    try:
        res = replay_log(cfg, log, progress, reference, strict)
    finally:
        if bar is not None:
            bar.close()
    s = res.summary
    for w in s["warnings"]:
        LOG.warning("%s", w)
    out.mkdir(parents=True, exist_ok=True)
    (out / "replay_summary.json").write_text(json.dumps(s, indent=2) + "\n")
    starts = [p["t_start_s"] for p in s["sessions"]]
    # The CSV's compiled formatter runs without the GIL: it is written beside the plots.
    with ThreadPoolExecutor(1) as pool:
        written = pool.submit(write_trace_csv, out / "replay.csv", res.rows)
        # the output the replay's controller was built for (px4.toml's "auto": rates)
        figs = replay_plots(res.rows, out, fmt, dpi, built_output(cfg.offboard.output), starts)
        written.result()
    v = s["vehicle"]
    who = f"system {v['sysid']}" if v.get("sysid") is not None else "the vehicle"
    print(
        f"replayed {s['samples']} attitude samples of {who} ({s['format']}, "
        f"{s['vehicle_type']}): {len(s['sessions'])} session(s), {s['duration_s']:.1f} s at "
        f"{s['attitude_rate_hz']:.1f} Hz; reference: {s['reference']}; altitude: "
        f"{s['altitude_source']}"
    )
    if len(s["sessions"]) > 1:
        for p in s["sessions"]:
            print(
                f"  session {p['index']} ({p['starts']}): {p['duration_s']:.1f} s, "
                f"{p['samples']} samples at {p['attitude_rate_hz']:.1f} Hz, {p['reference']}"
            )
    if log.damage:
        print(f"damage while reading (counted, skipped): {log.damage}")
    for n in s["notes"]:
        print(f"note: {n}")
    print(f"wrote {out / 'replay.csv'}, {out / 'replay_summary.json'} and {len(figs)} plots")
    return 0


# ---------------------------------------------------------------- --stream
def stream(
    path: str,
    target: LinkSpec | tuple[str, int],
    speed: float,
    sysid: int | None,
    quiet: bool,
    sock: socket.socket | None = None,
) -> dict[str, Any]:
    """Re-send the recorded vehicle's frames (its autopilot component's) to ``target`` (a
    link, or a UDP address) with their original spacing divided by ``speed``; a timestamp
    that goes backwards is sent at once, without waiting."""
    if not speed > 0:
        raise QuadmracError(f"--speed must be > 0, got {speed}")
    from quadmrac_offboard.logs.detect import detect_format

    kind = detect_format(path)
    if kind in ("ulog", "dataflash"):  # frames to re-send exist only in a tlog
        what = "a PX4 ULog" if kind == "ulog" else "an ArduPilot DataFlash log"
        raise QuadmracError(f"{path}: is {what}; --stream re-sends a tlog's MAVLink frames")
    buf, recs, report = read_tlog(path)
    vehicle = choose_vehicle(buf, recs, sysid)
    if vehicle is None:
        raise QuadmracError(f"{path}: no ATTITUDE in the log; no vehicle to stream")
    vs = vehicle[0]
    spec = (
        target
        if isinstance(target, LinkSpec)
        else LinkSpec("udpout", target[0], target[1], text=f"udpout:{target[0]}:{target[1]}")
    )
    # The autopilot component only: an onboard computer often shares the vehicle's system
    # id (PX4's companion convention), and its setpoints are not the vehicle's to send.
    mine = [r for r in recs if (r.sysid, r.compid) == vehicle]
    sink = open_sink(spec, sock)
    start = time.perf_counter()
    t_first = mine[0].t_us if mine else 0
    t_log = t_first
    late = 0.0
    try:
        for r in mine:
            if r.t_us > t_log:
                t_log = r.t_us
            due = start + (t_log - t_first) / 1e6 / speed
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            else:
                late = max(late, -delay)
            sink.send(buf[r.start : r.end])
    finally:
        sink.close()
    wall = time.perf_counter() - start
    doc = {
        "file": path,
        "vehicle": vs,
        "to": str(spec),
        **sink.stats(),
        "log_span_s": (t_log - t_first) / 1e6,
        "wall_s": wall,
        "speed": speed,
        "worst_lateness_s": late,
        "reader": report.as_dict(),
    }
    if not quiet:
        lost = doc.get("frames_dropped_offline", 0)
        down = f"; {lost} dropped while the link was down" if lost else ""
        print(
            f"streamed {sink.sent} frames of system {vs} to {spec}: "
            f"{doc['log_span_s']:.1f} s of log in {wall:.1f} s (x{speed:g}){down}"
        )
    return doc
