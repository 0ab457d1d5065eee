"""``quadmrac replay``: a recorded flight through the MRAC, or re-sent as a live vehicle.

Offline (``--out``): the chosen vehicle's ATTITUDE samples, with its altitude (the latest
LOCAL_POSITION_NED, else GLOBAL_POSITION_INT's relative altitude, else ALTITUDE), go
through the controller's step function (the same one ``fly`` and the batch simulator
call) as fast as the file can be read. The result is what the MRAC would have commanded,
one CSV row per attitude sample, with the recorded setpoints beside it.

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
the summary says so. A gap longer than ``replay_gap_s`` (or a time_boot_ms reset, a
reboot) resynchronises the reference models to the measured state instead of integrating
across it.
"""

from __future__ import annotations

import csv
import json
import math
import socket
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadmrac_offboard.commands import CommandSource
from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.errors import QuadmracError
from quadmrac_offboard.common.kinematics import body_to_euler_rates, quaternion_to_euler
from quadmrac_offboard.control.build import build_controller
from quadmrac_offboard.control.controller import MracController
from quadmrac_offboard.control.layout import D_XM0, N_DA
from quadmrac_offboard.logs.tlog_reader import (
    ATTITUDE_ID,
    Record,
    TlogReport,
    payload_of,
    read_tlog,
)
from quadmrac_offboard.offboard.plots import _save, theta_hat_figure

GAP_S = 1.0  # a longer hole in the attitude stream resynchronises the reference models
LOW_RATE_HZ = 30.0  # below this the summary warns that Θ̂ is indicative only

_S_ATT = (ATTITUDE_ID, "<Iffffff")
_S_LPN = (32, "<Iffffff")  # time_boot_ms, x, y, z, vx, vy, vz
_S_GPI = (33, "<IiiiihhhH")  # time_boot_ms, lat, lon, alt, relative_alt (mm), vx, vy, vz
_S_ALT = (141, "<Qffffff")  # time_usec, monotonic, amsl, local, relative, terrain, bottom
_S_ATT_TARGET = (83, "<I4fffffB")  # time_boot_ms, q[4], body rates, thrust, type_mask
_S_SET_ATT = (82, "<I4fffffBBB")  # SET_ATTITUDE_TARGET
_S_ACT_TARGET = (140, "<Q8fB")  # ACTUATOR_CONTROL_TARGET
_S_SET_ACT = (139, "<Q8fBBB")  # SET_ACTUATOR_CONTROL_TARGET
_STRUCTS = {
    mid: struct.Struct(fmt)
    for mid, fmt in (
        _S_ATT,
        _S_LPN,
        _S_GPI,
        _S_ALT,
        _S_ATT_TARGET,
        _S_SET_ATT,
        _S_ACT_TARGET,
        _S_SET_ACT,
    )
}

COLUMNS = (
    "t_s",
    "time_boot_ms",
    "phi",
    "theta",
    "psi",
    "phi_d",
    "theta_d",
    "psi_d",
    "z",
    "r_roll",
    "r_pitch",
    "r_yaw",
    "r_z",
    "u_f",
    "u_tx",
    "u_ty",
    "u_tz",
    "xm_roll",
    "xm_pitch",
    "xm_yaw",
    "theta_hat_roll",
    "theta_hat_pitch",
    "theta_hat_yaw",
    "e_norm_roll",
    "e_norm_pitch",
    "e_norm_yaw",
    "substeps",
    "rec_target_roll",
    "rec_target_pitch",
    "rec_target_yaw",
    "rec_target_thrust",
    "rec_actuator_0",
    "rec_actuator_1",
    "rec_actuator_2",
    "rec_actuator_3",
)


def choose_vehicle(buf: bytes, recs: list[Record], sysid: int | None) -> tuple[int, int] | None:
    """(sysid, compid) of the vehicle to replay: ``sysid``'s attitude source, else the
    first autopilot heartbeat's system (type not GCS/companion, autopilot not INVALID),
    else whoever sent the first ATTITUDE."""
    att_sources = [(r.sysid, r.compid) for r in recs if r.msgid == ATTITUDE_ID]
    if not att_sources:
        return None
    if sysid is not None:
        for s in att_sources:
            if s[0] == sysid:
                return s
        return None
    for r in recs:
        if r.msgid == 0:
            p = payload_of(buf, r, 9)
            mav_type, autopilot = p[4], p[5]
            if autopilot != 8 and mav_type not in (6, 18) and (r.sysid, r.compid) in att_sources:
                return (r.sysid, r.compid)
    return att_sources[0]


@dataclass
class ReplayResult:
    rows: list[list[float]]
    summary: dict[str, Any]


def replay_records(
    cfg: ExperimentConfig,
    buf: bytes,
    recs: list[Record],
    report: TlogReport,
    sysid: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    reference: str = "auto",
) -> ReplayResult:
    """Run the recorded telemetry through the MRAC; pure (no files)."""
    if reference not in ("auto", "level", "config"):
        raise QuadmracError(f"--reference: expected auto, level or config, got {reference!r}")
    vehicle = choose_vehicle(buf, recs, sysid)
    if vehicle is None:
        what = f"from system {sysid}" if sysid is not None else "at all"
        raise QuadmracError(f"{report.path}: no ATTITUDE {what} in the log; nothing to replay")
    vs, vc = vehicle
    ctrl = MracController(build_controller(cfg.plant, cfg.reference, cfg.mrac, cfg.altitude))
    period = cfg.run.control_period_s
    z = vz = math.nan
    alt_src = ""
    target = [math.nan] * 4
    actuator = [math.nan] * 4
    ref_src = "level (no ATTITUDE_TARGET in the log)"
    has_target = reference == "auto" and any(r.msgid == 83 and r.sysid == vs for r in recs)
    if has_target:
        ref_src = "ATTITUDE_TARGET of the vehicle"
    cp = CommandSource(cfg) if reference == "config" else None
    if cp is not None:
        ref_src = f"the configured commands from arming: {cp.description}"
    armed = False
    t_arm_ms: int | None = None
    streaming = False  # a setpoint has been seen: fly's pre-arm averaging has begun
    rest_sum, rest_n = np.zeros(8), 0
    rows: list[list[float]] = []
    t_prev_ms: int | None = None
    t0_ms: int | None = None
    r4 = np.zeros(4)
    resets = gaps = 0
    dts: list[float] = []
    yaw0 = z0 = None
    n_att = sum(1 for r in recs if r.msgid == ATTITUDE_ID and r.sysid == vs)
    done = 0
    for rec in recs:
        mid = rec.msgid
        if mid == 0 and (rec.sysid, rec.compid) == vehicle:
            armed = bool(payload_of(buf, rec, 9)[6] & 128)
            continue
        st = _STRUCTS.get(mid)
        if st is None:
            continue
        if mid in (139, 82):  # setpoints sent *to* the vehicle: any sender, addressed to it
            streaming = True
            vals = st.unpack(payload_of(buf, rec, st.size))
            if mid == 139 and vals[10] in (0, vs):
                actuator = list(vals[1:5])
            elif mid == 82 and vals[9] in (0, vs):
                target = [*quaternion_to_euler(*vals[1:5]), vals[8]]
            continue
        if (rec.sysid, rec.compid) != vehicle and not (mid == 83 and rec.sysid == vs):
            continue
        vals = st.unpack(payload_of(buf, rec, st.size))
        if mid == 32:
            z, vz, alt_src = -vals[3], -vals[6], "LOCAL_POSITION_NED"
        elif mid == 33 and alt_src != "LOCAL_POSITION_NED":
            z, vz, alt_src = vals[4] / 1000.0, -vals[7] / 100.0, "GLOBAL_POSITION_INT"
        elif mid == 141 and alt_src == "":
            z, vz, alt_src = vals[4], 0.0, "ALTITUDE"
        elif mid == 83:
            target = [*quaternion_to_euler(*vals[1:5]), vals[8]]
        elif mid == 140:
            actuator = list(vals[1:5])
        elif mid == ATTITUDE_ID:
            done += 1
            t_ms, roll, pitch, yaw, p, q, r = vals
            if not all(math.isfinite(v) for v in (roll, pitch, yaw, p, q, r)):
                continue  # counted below as a rejected measurement
            dphi, dth, dpsi = body_to_euler_rates(roll, pitch, p, q, r)
            zz = z if math.isfinite(z) else 0.0
            vzz = vz if math.isfinite(vz) else 0.0
            meas = np.array([roll, dphi, pitch, dth, yaw, dpsi, zz, vzz])
            if yaw0 is None:
                yaw0, z0 = yaw, zz
                t0_ms = t_ms
            if cp is not None:
                if not armed:
                    if streaming:
                        rest_sum += meas
                        rest_n += 1
                    continue  # before arming there is no flight to command
                if t_arm_ms is None:
                    t_arm_ms = t0_ms = t_ms
                    if rest_n:
                        rest = rest_sum / rest_n
                        rest[1::2] = 0.0
                        rest[6] = meas[6]
                        ctrl.reset(rest)
                        t_prev_ms = None
                cp.at((t_ms - t_arm_ms) / 1000.0, r4)
            elif has_target and math.isfinite(target[0]):
                r4[:] = (target[0], target[1], target[2], z0)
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
            d = ctrl.diag
            th = ctrl.theta_hat
            en = ctrl.e_norm()
            assert t0_ms is not None
            rows.append(
                [
                    (t_ms - t0_ms) / 1000.0,
                    t_ms,
                    roll,
                    pitch,
                    yaw,
                    dphi,
                    dth,
                    dpsi,
                    zz,
                    *r4,
                    *u,
                    *(float(d[i * N_DA + D_XM0]) for i in range(3)),
                    *th,
                    *en,
                    sub,
                    *target,
                    *actuator,
                ]
            )
            if progress is not None and done % 2000 == 0:
                progress(done, n_att)
    if progress is not None:
        progress(n_att, n_att)
    rate = 1.0 / float(np.median(dts)) if dts else 0.0
    arr = np.array(rows) if rows else np.zeros((0, len(COLUMNS)))
    axes = {}
    for i, ax in enumerate(("roll", "pitch", "yaw")):
        col = COLUMNS.index(f"e_norm_{ax}")
        e = arr[:, col] if len(arr) else np.zeros(1)
        axes[ax] = {
            "e_rms": float(np.sqrt(np.mean(e**2))),
            "e_sup": float(np.max(np.abs(e))),
            "theta_hat_final": float(arr[-1, COLUMNS.index(f"theta_hat_{ax}")])
            if len(arr)
            else 0.0,
            "u_rms": float(np.sqrt(np.mean(arr[:, COLUMNS.index("u_tx") + i] ** 2)))
            if len(arr)
            else 0.0,
        }
    notes = []
    if rate and rate < LOW_RATE_HZ:
        notes.append(
            f"attitude at {rate:.1f} Hz: each interval is cut into sub-steps of "
            f"{period * 1000:g} ms on a held sample; Θ̂ is indicative only"
        )
    if not alt_src:
        notes.append("no altitude in the log: z taken as 0, the altitude PID holds it")
    summary = {
        "file": report.path,
        "vehicle": {"sysid": vs, "compid": vc},
        "samples": len(rows),
        "duration_s": float(arr[-1, 0]) if len(arr) else 0.0,
        "attitude_rate_hz": rate,
        "reference": ref_src,
        "altitude_source": alt_src or None,
        "reboots": resets,
        "gaps_resynced": gaps,
        "axes": axes,
        "reader": report.as_dict(),
        "notes": notes,
    }
    return ReplayResult(rows, summary)


def write_csv(rows: list[list[float]], path: Path) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for row in rows:
            w.writerow([f"{v:.9g}" for v in row])


def replay_plots(rows: list[list[float]], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not rows:
        return []
    a = np.array(rows)
    c = {name: a[:, i] for i, name in enumerate(COLUMNS)}
    t = c["t_s"]
    files = []
    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for i, (name, ang) in enumerate((("roll", "phi"), ("pitch", "theta"), ("yaw", "psi"))):
        ax[i].plot(t, c[ang], lw=0.6, color="0.5", label="recorded attitude")
        ax[i].plot(t, c[f"xm_{name}"], lw=1.0, label="MRAC reference model")
        ax[i].plot(t, c[f"r_{name}"], lw=1.0, ls="--", color="k", label="reference r")
        if np.isfinite(c[f"rec_target_{name}"]).any():
            ax[i].plot(t, c[f"rec_target_{name}"], lw=0.8, ls=":", label="recorded target")
        ax[i].set_ylabel(f"{name} (rad)")
    ax[2].set_xlabel("time since the first attitude sample (s)")
    ax[0].legend(loc="upper center", bbox_to_anchor=(0.5, 1.3), ncol=4, fontsize=8)
    fig.suptitle("Replay: recorded attitude and the MRAC's reference")
    files.append(_save(fig, out / "replay_attitude.png"))

    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for i, name in enumerate(("roll", "pitch", "yaw")):
        ax[i].plot(t, c[("u_tx", "u_ty", "u_tz")[i]], lw=0.8, label="MRAC command")
        rec = c[f"rec_actuator_{i}"]
        if np.isfinite(rec).any():
            ax2 = ax[i].twinx()
            ax2.plot(t, rec, lw=0.6, color="C1", label="recorded actuator (normalised)")
            ax2.set_ylabel("recorded [-1, 1]")
            ax2.legend(loc="lower right", fontsize=8)
        ax[i].set_ylabel(f"u {name}")
        ax[i].legend(loc="upper right", fontsize=8)
    ax[2].set_xlabel("time since the first attitude sample (s)")
    fig.suptitle("Replay: what the MRAC would have commanded")
    files.append(_save(fig, out / "replay_commands.png"))

    files.append(
        theta_hat_figure(
            t,
            c,
            "time since the first attitude sample (s)",
            "Replay: adaptive parameter estimates",
            out / "replay_theta_hat.png",
        )
    )
    return files


def run_replay(
    cfg: ExperimentConfig,
    path: str,
    out: Path,
    sysid: int | None,
    quiet: bool,
    reference: str = "auto",
) -> int:
    buf, recs, report = read_tlog(path)
    bar: Any = None
    if not quiet:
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
    write_csv(res.rows, out / "replay.csv")
    (out / "replay_summary.json").write_text(json.dumps(res.summary, indent=2) + "\n")
    figs = replay_plots(res.rows, out)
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
def stream(
    path: str,
    target: tuple[str, int],
    speed: float,
    sysid: int | None,
    quiet: bool,
    sock: socket.socket | None = None,
) -> dict[str, Any]:
    """Re-send the recorded vehicle's frames (its autopilot component's) to ``target`` with
    their original spacing divided by ``speed``; a timestamp that goes backwards is sent at
    once, without waiting."""
    if not speed > 0:
        raise QuadmracError(f"--speed must be > 0, got {speed}")
    buf, recs, report = read_tlog(path)
    vehicle = choose_vehicle(buf, recs, sysid)
    if vehicle is None:
        raise QuadmracError(f"{path}: no ATTITUDE in the log; no vehicle to stream")
    vs = vehicle[0]
    # The autopilot component only: an onboard computer often shares the vehicle's system
    # id (PX4's companion convention), and its setpoints are not the vehicle's to send.
    mine = [r for r in recs if (r.sysid, r.compid) == vehicle]
    own = sock is None
    s = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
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
            s.sendto(buf[r.start : r.end], target)
            sent += 1
    finally:
        if own:
            s.close()
    wall = time.perf_counter() - start
    doc = {
        "file": path,
        "vehicle": vs,
        "frames_sent": sent,
        "log_span_s": (t_log - t_first) / 1e6,
        "wall_s": wall,
        "speed": speed,
        "worst_lateness_s": late,
        "reader": report.as_dict(),
    }
    if not quiet:
        print(
            f"streamed {sent} frames of system {vs} to {target[0]}:{target[1]}: "
            f"{doc['log_span_s']:.1f} s of log in {wall:.1f} s (x{speed:g})"
        )
    return doc
