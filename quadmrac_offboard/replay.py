"""``quadmrac replay``: a recorded flight through the MRAC, or re-sent as a live vehicle.

Offline (``--out``): the chosen vehicle's ATTITUDE samples, with its altitude (the latest
LOCAL_POSITION_NED, else GLOBAL_POSITION_INT's relative altitude, else ALTITUDE), go
through the controller's step function (the same one ``fly`` and the batch simulator
call) as fast as the file can be read. The result is what the MRAC would have commanded,
one row per attitude sample in the trace schema every flight uses (control/trace.py),
with the recorded setpoints beside it. The frames are decoded by the flight's codec, the
vehicle recognised, the measurement built, the rest state averaged and the flight scored
by the flight's own helpers.

Reference (``--reference``): ``auto`` takes the vehicle's own ATTITUDE_TARGET (what its
pilot or offboard program asked for) when the log has it, else ``level``: level attitude
with the first sample's yaw, altitude held at the first sample's; the reference models
start at the first sample. ``config`` flies the configured command profile from the
instant the vehicle armed (its heartbeat's armed bit), as ``quadmrac fly`` did, with the
reference models started at the pre-arm attitude averaged over the samples since the
first setpoint in the log (``fly`` averages the same stream): a log of our own flight then
replays to the commands the controller sent (tests/test_replay.py).

Sample rates: a step integrates the reference models with RK4 and Θ̂ with explicit Euler.
A log at a few Hz (a telemetry radio) would make one Euler step span 100-500 ms, which
with Γ in the thousands is unstable, so each interval longer than the control period is
cut into equal sub-steps no longer than it, the measurement held (zero-order hold). The
adaptation then runs on held samples: Θ̂ is indicative only below a few tens of Hz, and
the summary says so. A gap longer than ``GAP_S`` (or a time_boot_ms reset, a reboot)
resynchronises the reference models to the measured state instead of integrating across it.
"""

from __future__ import annotations

import json
import math
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common import px4
from quadmrac_offboard.common.codec import MavCodec
from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.errors import QuadmracError
from quadmrac_offboard.common.kinematics import quaternion_to_euler
from quadmrac_offboard.common.links import LinkSpec
from quadmrac_offboard.control.build import axis_bounds, controller_for
from quadmrac_offboard.control.controller import MracController
from quadmrac_offboard.control.layout import AXES, N_MEAS, S_THETA, U_TX
from quadmrac_offboard.control.reference import N_R
from quadmrac_offboard.control.trace import (
    TR_REC_ACT,
    TR_REC_SP,
    TR_SUBSTEPS,
    TR_U,
    TRACE_COLUMNS,
)
from quadmrac_offboard.logs.tlog_reader import Records, TlogReport, read_tlog
from quadmrac_offboard.offboard import signals
from quadmrac_offboard.offboard.commands import CommandSource
from quadmrac_offboard.offboard.flight_record import FlightRecord
from quadmrac_offboard.offboard.plots import OUTPUT_LABELS, _save, theta_hat_figure
from quadmrac_offboard.results import table, write_trace_csv

M = mavlink
GAP_S = 1.0  # a longer hole in the attitude stream resynchronises the reference models
LOW_RATE_HZ = 30.0  # below this the summary warns that Θ̂ is indicative only
COLUMNS = TRACE_COLUMNS
_ID = {
    "hb": M.MAVLINK_MSG_ID_HEARTBEAT,
    "att": M.MAVLINK_MSG_ID_ATTITUDE,
    "lpn": M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    "gpi": M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    "alt": M.MAVLINK_MSG_ID_ALTITUDE,
    "att_target": M.MAVLINK_MSG_ID_ATTITUDE_TARGET,
    "set_att": M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
    "act_target": M.MAVLINK_MSG_ID_ACTUATOR_CONTROL_TARGET,
    "set_act": M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
}
_WANTED = frozenset(_ID.values())


def choose_vehicle(
    codec: MavCodec, buf: bytes, recs: Records, sysid: int | None
) -> tuple[int, int] | None:
    """(sysid, compid) of the vehicle to replay: ``sysid``'s attitude source, else the
    first autopilot heartbeat's system (as the flight recognises one), else whoever sent
    the first ATTITUDE."""
    att_sources = list(dict.fromkeys((r.sysid, r.compid) for r in recs.of({_ID["att"]})))
    if not att_sources:
        return None
    if sysid is not None:
        for s in att_sources:
            if s[0] == sysid:
                return s
        return None
    for r in recs.of({_ID["hb"]}):
        if (r.sysid, r.compid) in att_sources:
            f = codec.decode_frame(buf[r.start : r.end], crc_checked=True)
            if f is not None and px4.is_autopilot(f.msg):
                return (r.sysid, r.compid)
    return att_sources[0]


@dataclass
class ReplayResult:
    rows: np.ndarray  # (N, N_TRACE): control/trace.py's columns
    summary: dict[str, Any]

    def table(self) -> Any:
        """The rows with named columns (a pandas DataFrame, or a structured array)."""
        return table(self.rows)


def _nan4() -> list[float]:
    return [math.nan] * 4


@dataclass
class _Recorded:
    """What the log says at the current instant (zero-order hold of each stream)."""

    z: float = math.nan
    vz: float = math.nan
    alt_src: str = ""
    armed: bool = False
    streaming: bool = False  # a setpoint has been seen: fly's pre-arm averaging has begun
    target: list[float] = field(default_factory=_nan4)  # roll, pitch, yaw, thrust
    actuator: list[float] = field(default_factory=_nan4)


def _record_message(rec: _Recorded, msg: Any, mid: int, vs: int) -> None:
    """Update the held values from one decoded frame."""
    if mid == _ID["set_act"]:  # setpoints sent *to* the vehicle: any sender, addressed to it
        rec.streaming = True
        if msg.target_system in (0, vs):
            rec.actuator = [float(v) for v in msg.controls[:4]]
    elif mid == _ID["set_att"]:
        rec.streaming = True
        if msg.target_system in (0, vs):
            rec.target = [*quaternion_to_euler(*(float(v) for v in msg.q)), float(msg.thrust)]
    elif mid == _ID["lpn"]:
        rec.z, rec.vz, rec.alt_src = -float(msg.z), -float(msg.vz), "LOCAL_POSITION_NED"
    elif mid == _ID["gpi"] and rec.alt_src != "LOCAL_POSITION_NED":
        rec.z, rec.vz = msg.relative_alt / 1000.0, -msg.vz / 100.0
        rec.alt_src = "GLOBAL_POSITION_INT"
    elif mid == _ID["alt"] and rec.alt_src == "":
        rec.z, rec.vz, rec.alt_src = float(msg.altitude_relative), 0.0, "ALTITUDE"
    elif mid == _ID["att_target"]:
        rec.target = [*quaternion_to_euler(*(float(v) for v in msg.q)), float(msg.thrust)]
    elif mid == _ID["act_target"]:
        rec.actuator = [float(v) for v in msg.controls[:4]]


def replay_records(
    cfg: ExperimentConfig,
    buf: bytes,
    recs: Records,
    report: TlogReport,
    sysid: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    reference: str = "auto",
) -> ReplayResult:
    """Run the recorded telemetry through the MRAC; pure (no files)."""
    if reference not in ("auto", "level", "config"):
        raise QuadmracError(f"--reference: expected auto, level or config, got {reference!r}")
    codec = MavCodec(255, 190)  # decodes only: the ids are never sent
    vehicle = choose_vehicle(codec, buf, recs, sysid)
    if vehicle is None:
        what = f"from system {sysid}" if sysid is not None else "at all"
        raise QuadmracError(f"{report.path}: no ATTITUDE {what} in the log; nothing to replay")
    vs, vc = vehicle
    vectors = controller_for(cfg)
    ctrl = MracController(vectors)
    bounds = axis_bounds(vectors, cfg.mrac.sigma, cfg.perturbation.zeta_max)
    score = FlightRecord(vectors.theta_ideal, bounds, cfg.metrics.sup_after_s)
    period = cfg.run.control_period_s
    held = _Recorded()
    ref_src = "level (no ATTITUDE_TARGET in the log)"
    has_target = reference == "auto" and any(r.sysid == vs for r in recs.of({_ID["att_target"]}))
    if has_target:
        ref_src = "ATTITUDE_TARGET of the vehicle"
    cp = CommandSource(cfg) if reference == "config" else None
    if cp is not None:
        ref_src = f"the configured commands from arming: {cp.description}"
    t_arm_ms: int | None = None
    rest_sum, rest_n = np.zeros(N_MEAS), 0
    t_prev_ms: int | None = None
    t0_ms: int | None = None
    r4 = np.zeros(N_R)
    resets = gaps = 0
    dts: list[float] = []
    yaw0 = z0 = 0.0
    n_att = sum(1 for r in recs.of({_ID["att"]}) if r.sysid == vs)
    done = 0
    for rec in recs.of(_WANTED):
        mid = rec.msgid
        ours = (rec.sysid, rec.compid) == vehicle
        if mid == _ID["hb"]:
            if ours:
                f = codec.decode_frame(buf[rec.start : rec.end], crc_checked=True)
                if f is not None:
                    held.armed = px4.is_armed(f.msg)
            continue
        sent_to = mid in (_ID["set_act"], _ID["set_att"])
        if not (sent_to or ours or (mid == _ID["att_target"] and rec.sysid == vs)):
            continue
        f = codec.decode_frame(buf[rec.start : rec.end], crc_checked=True)
        if f is None:
            continue
        if mid != _ID["att"]:
            _record_message(held, f.msg, mid, vs)
            continue
        done += 1
        m = f.msg
        t_ms = int(m.time_boot_ms)
        zz = held.z if math.isfinite(held.z) else 0.0
        vzz = held.vz if math.isfinite(held.vz) else 0.0
        meas = signals.measurement(m, zz, vzz)
        if not np.all(np.isfinite(meas)):
            score.meas_rejected += 1
            continue
        if t0_ms is None:
            yaw0, z0 = float(m.yaw), zz
            t0_ms = t_ms
        if cp is not None:
            if not held.armed:
                if held.streaming:
                    rest_sum += meas
                    rest_n += 1
                continue  # before arming there is no flight to command
            if t_arm_ms is None:
                t_arm_ms = t0_ms = t_ms
                if rest_n:
                    ctrl.reset(signals.rest_state(rest_sum, rest_n, meas))
                    t_prev_ms = None
            cp.at((t_ms - t_arm_ms) / 1000.0, r4)
        elif has_target and math.isfinite(held.target[0]):
            r4[:] = (held.target[0], held.target[1], held.target[2], z0)
        else:
            r4[:] = (0.0, 0.0, yaw0, z0)
        sub = 1
        if t_prev_ms is None:
            if not (cp is not None and rest_n):
                ctrl.reset(meas)
            dt = period
        elif t_ms < t_prev_ms:  # time_boot_ms went back: the vehicle rebooted
            resets += 1
            ctrl.reset(meas)
            dt = period
        else:
            dt = (t_ms - t_prev_ms) / 1000.0
            if dt <= 0.0:
                score.dt_rejected += 1
                continue  # a duplicate sample
            dts.append(dt)
            if dt > GAP_S:
                gaps += 1
                ctrl.resync(meas)
                dt = period
            else:
                sub = max(1, math.ceil(dt / period - 1e-9))
        t_prev_ms = t_ms
        for _ in range(sub):
            u = ctrl.step(meas, r4, dt / sub)
        t = (t_ms - t0_ms) / 1000.0
        row = score.sample(t, t_ms / 1000.0, meas, r4, u, ctrl.diag, False)
        row[TR_SUBSTEPS] = sub
        row[TR_REC_SP : TR_REC_SP + 4] = held.target
        row[TR_REC_ACT : TR_REC_ACT + 4] = held.actuator
        if progress is not None and done % 2000 == 0:
            progress(done, n_att)
    if progress is not None:
        progress(n_att, n_att)
    rate = 1.0 / float(np.median(dts)) if dts else 0.0
    arr = score.trace_array()
    axes = score.axes_summary(ctrl.state[S_THETA : S_THETA + 3], period)
    for i, ax in enumerate(AXES):
        u_col = arr[:, TR_U + U_TX + i] if len(arr) else np.zeros(1)
        axes[ax]["u_rms"] = float(np.sqrt(np.mean(u_col**2)))
    notes = []
    if rate and rate < LOW_RATE_HZ:
        notes.append(
            f"attitude at {rate:.1f} Hz: each interval is cut into sub-steps of "
            f"{period * 1000:g} ms on a held sample; Θ̂ is indicative only"
        )
    if not held.alt_src:
        notes.append("no altitude in the log: z taken as 0, the altitude PID holds it")
    summary = {
        "file": report.path,
        "vehicle": {"sysid": vs, "compid": vc},
        "samples": len(arr),
        "duration_s": float(arr[-1, 0]) if len(arr) else 0.0,
        "attitude_rate_hz": rate,
        "reference": ref_src,
        "altitude_source": held.alt_src or None,
        "reboots": resets,
        "gaps_resynced": gaps,
        "axes": axes,
        "reader": report.as_dict(),
        "notes": notes,
    }
    return ReplayResult(arr, summary)


def replay_plots(
    rows: np.ndarray, out: Path, fmt: str = "png", dpi: float = 150, output: str = "actuator"
) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not len(rows):
        return []
    c = {name: rows[:, i] for i, name in enumerate(COLUMNS)}
    t = c["t_s"]
    files = []
    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for i, (name, ang) in enumerate((("roll", "phi"), ("pitch", "theta"), ("yaw", "psi"))):
        ax[i].plot(t, c[ang], lw=0.6, color="0.5", label="recorded attitude")
        ax[i].plot(t, c[f"xm_{name}"], lw=1.0, label=r"MRAC reference model $x_m$")
        ax[i].plot(t, c[f"r_{name}"], lw=1.0, ls="--", color="k", label="reference $r$")
        if np.isfinite(c[f"rec_sp_{name}"]).any():
            ax[i].plot(t, c[f"rec_sp_{name}"], lw=0.8, ls=":", label="recorded target")
        ax[i].set_ylabel(f"$\\{ang}$ (rad)")
        ax[i].grid(alpha=0.3)
    ax[2].set_xlabel("time since the first attitude sample (s)")
    ax[0].legend(loc="upper center", bbox_to_anchor=(0.5, 1.3), ncol=4, fontsize=8)
    fig.suptitle("Replay: recorded attitude and the MRAC's reference")
    files.append(_save(fig, out / f"replay_attitude.{fmt}", dpi))

    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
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
    ax[2].set_xlabel("time since the first attitude sample (s)")
    fig.suptitle("Replay: what the MRAC would have commanded")
    files.append(_save(fig, out / f"replay_commands.{fmt}", dpi))

    files.append(
        theta_hat_figure(
            t,
            c,
            "time since the first attitude sample (s)",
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
) -> int:
    buf, recs, report = read_tlog(path)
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
        res = replay_records(cfg, buf, recs, report, sysid, progress, reference)
    finally:
        if bar is not None:
            bar.close()
    out.mkdir(parents=True, exist_ok=True)
    write_trace_csv(out / "replay.csv", res.rows)
    (out / "replay_summary.json").write_text(json.dumps(res.summary, indent=2) + "\n")
    figs = replay_plots(res.rows, out, fmt, dpi, cfg.offboard.output)
    s = res.summary
    print(
        f"replayed {s['samples']} attitude samples of system {s['vehicle']['sysid']} "
        f"({s['duration_s']:.1f} s at {s['attitude_rate_hz']:.1f} Hz; reference: "
        f"{s['reference']}; altitude: {s['altitude_source']})"
    )
    skipped = report.as_dict()["skipped"]
    if skipped:
        print(f"skipped while reading: {skipped} ({report.skipped_bytes} bytes)")
    for n in s["notes"]:
        print(f"note: {n}")
    print(f"wrote {out / 'replay.csv'}, {out / 'replay_summary.json'} and {len(figs)} plots")
    return 0


# ---------------------------------------------------------------- --stream
def _sink(spec: LinkSpec) -> tuple[Callable[[bytes], Any], Callable[[], None]]:
    """(send, close) writing raw frames to a link: a UDP address, a TCP server, a serial
    port (blocking writes: --stream paces itself with sleeps)."""
    if spec.kind == "udpout":
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        addr = (spec.host, spec.port)
        return (lambda d: s.sendto(d, addr)), s.close
    if spec.kind == "tcp":
        c = socket.create_connection((spec.host, spec.port), timeout=10)
        return c.sendall, c.close
    if spec.kind == "serial":
        import serial

        port = serial.Serial(spec.device, spec.baud)
        return port.write, port.close
    raise QuadmracError(
        f"--connect {spec.text}: --stream sends, so use udpout:HOST:PORT, tcp:HOST:PORT or a "
        f"serial port, not {spec.kind}"
    )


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
    buf, recs, report = read_tlog(path)
    vehicle = choose_vehicle(MavCodec(255, 190), buf, recs, sysid)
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
    send: Callable[[bytes], Any]
    close: Callable[[], None]
    if sock is not None:
        addr = (spec.host, spec.port)
        send, close = (lambda d: sock.sendto(d, addr)), (lambda: None)  # the caller's socket
    else:
        try:
            send, close = _sink(spec)
        except OSError as exc:
            raise QuadmracError(f"--connect {spec.text}: {exc.strerror or exc}") from None
    sent = 0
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
            send(buf[r.start : r.end])
            sent += 1
    finally:
        close()
    wall = time.perf_counter() - start
    doc = {
        "file": path,
        "vehicle": vs,
        "to": str(spec),
        "frames_sent": sent,
        "log_span_s": (t_log - t_first) / 1e6,
        "wall_s": wall,
        "speed": speed,
        "worst_lateness_s": late,
        "reader": report.as_dict(),
    }
    if not quiet:
        print(
            f"streamed {sent} frames of system {vs} to {spec}: "
            f"{doc['log_span_s']:.1f} s of log in {wall:.1f} s (x{speed:g})"
        )
    return doc
