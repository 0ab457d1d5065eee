"""A faulted flight on a virtual clock: the simulator's vehicle logic and plant, the
controller's session, and the two link pipelines, in one process without sockets.

The same code as ``quadmrac demo`` on each side (every message is packed and decoded; the
fault pipelines are the proxy's), but time is the vehicle's, advanced 1 ms at a time, so
a flight is exactly reproducible from its config, profile and seed and runs faster than
real time. ``quadmrac faults report`` runs its matrix this way; the fault suite flies the
same profiles over real sockets in real time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadmrac_offboard.common.codec import MavCodec
from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.fault_profile import FaultProfile
from quadmrac_offboard.control.trace import TR_THETA, TR_TRUE, TR_XM, core_finite
from quadmrac_offboard.faults.link import FaultPipe, Origin
from quadmrac_offboard.offboard.session import WANTED_MSGIDS, FlightSession, Phase
from quadmrac_offboard.results import table
from sim_bridge.autopilot import Autopilot
from sim_bridge.plant_backend import PaperPlant, steps_of
from sim_bridge.server import batch_frames, vehicle_codec, warm_up
from sim_bridge.vehicle_faults import VehicleFaults

TICK_S = 0.001  # resolution of the virtual clock (link delays, the watchdog)
SETUP_LIMIT_S = 30.0  # vehicle time allowed before the flight starts
XM_COLS = [TR_XM + 2 * i for i in range(3)]  # the reference models' angles
THETA_COLS = [TR_THETA + i for i in range(3)]
TRUE_ANGLE_COLS = [TR_TRUE + 2 * i for i in range(3)]  # true φ, θ, ψ


@dataclass
class VirtualFlightResult:
    summary: dict[str, Any]
    trace: np.ndarray  # the session's trace rows (control/trace.py), true angles filled
    vehicle_events: list[dict[str, Any]]
    failsafes: list[dict[str, Any]]
    link: dict[str, dict[str, float]]
    vehicle_rejects: dict[str, int]
    crashed: bool
    # Per trace row: the vehicle's true φ, θ, ψ at the sample's instant, and the true
    # tracking error against the reference model (what a sensor fault hides from e).
    truth: np.ndarray
    true_e_rms: dict[str, float]

    def table(self) -> Any:
        """The trace with named columns (a pandas DataFrame, or a structured array)."""
        return table(self.trace)


def _datagrams(codec: MavCodec, msgs: list[Any]) -> list[bytes]:
    """Messages packed several to a datagram, as the simulator's server sends them."""
    return [d for d, _ in batch_frames([codec.pack(m) for m in msgs])]


def fly_virtual(
    cfg: ExperimentConfig, profile: FaultProfile, duration_s: float | None = None
) -> VirtualFlightResult:
    """One flight of ``cfg`` under ``profile`` (link, sensor and plant faults)."""
    duration = cfg.run.duration_s if duration_s is None else duration_s
    plant = PaperPlant(cfg)
    warm_up(plant)
    faults = VehicleFaults(profile.sensor, profile.plant, profile.seed)
    ap = Autopilot(cfg, plant, faults)
    session = FlightSession(cfg, duration)
    vc = vehicle_codec(cfg)
    # light as the controller's (offboard/app.py)
    cc = MavCodec(cfg.offboard.sysid, cfg.offboard.compid, light=True)
    origin = Origin()
    up = FaultPipe(profile.up, profile.seed, "up", origin=origin)
    down = FaultPipe(profile.down, profile.seed, "down", origin=origin)
    tick = steps_of(TICK_S, ap.dt)
    h = tick * ap.dt
    # The session's timer runs every half control period (at most 10 ms) of virtual time:
    # the cadence the fault report's results were measured with.
    watchdog_every = max(1, round(min(0.01, cfg.run.control_period_s / 2) / h))
    limit = SETUP_LIMIT_S + duration + 20.0
    crashed = False
    k = 0
    truth_at: dict[int, np.ndarray] = {}  # vehicle time (ms) -> true φ, θ, ψ
    while session.phase not in (Phase.DONE, Phase.FAILED):
        now = ap.now
        for data, _ in up.pop_due(now):
            for f in vc.feed(data):
                if (f.sysid, f.compid) != (ap.sysid, ap.compid):
                    ap.handle(f)
        if not ap.advance(tick):
            crashed = True
        now = ap.now
        if session.t0 is not None or session.phase == Phase.ARM:
            truth_at[ap.t_ms()] = ap.plant.truth()[[0, 2, 4]]
        msgs, ap.outbox = ap.outbox, []
        for d in _datagrams(vc, msgs):
            down.push(now, d)
        replies: list[Any] = []
        for data, _ in down.pop_due(now):
            for f in cc.feed(data, WANTED_MSGIDS):
                replies += session.on_frame(f, now)
        k += 1
        if k % watchdog_every == 0:
            replies += session.on_timer(now)
        session.gcs.outbox.clear()  # no ground station on this link
        for d in _datagrams(cc, replies):
            up.push(now, d)
        if now > limit or (session.phase == Phase.WAIT_VEHICLE and now > SETUP_LIMIT_S):
            session.abort(f"virtual flight did not finish in {limit:g} s of vehicle time")
    trace = session.record.trace_array()
    events = [{"t_s": round(e.t_s, 4), "kind": e.kind, "text": e.text} for e in ap.events]
    rejects = dict(vc.rejects)
    rejects.update(ap.rejects)
    summary = session.summary()
    rec = session.record
    summary["link"] = {
        "losses": rec.losses,
        "lost_s": rec.lost_s,
        "rejected": dict(cc.rejects),
        "loss_detect_s": rec.loss_detect_s,
    }
    crashed = crashed or any(e["kind"] == "crash" for e in events)
    if not core_finite(trace):
        crashed = True
    truth = np.full((len(session.trace), 3), np.nan)
    true_e: dict[str, float] = {ax: float("nan") for ax in ("roll", "pitch", "yaw")}
    if session.trace and session.t0 is not None:
        t0_ms = round(session.t0 * 1000)
        for i, row in enumerate(session.trace):
            x = truth_at.get(t0_ms + round(row[0] * 1000))
            if x is not None:
                truth[i] = x
        trace[:, TRUE_ANGLE_COLS] = truth
        xm = trace[:, [XM_COLS[0], XM_COLS[1], XM_COLS[2]]]
        ok = np.all(np.isfinite(truth), axis=1)
        for j, ax in enumerate(("roll", "pitch", "yaw")):
            d = truth[ok, j] - xm[ok, j]
            if j == 2:
                d = (d + np.pi) % (2 * np.pi) - np.pi  # yaw wraps
            true_e[ax] = float(np.sqrt(np.mean(d * d))) if d.size else float("nan")
    return VirtualFlightResult(
        summary=summary,
        trace=trace,
        vehicle_events=events,
        failsafes=ap.failsafes,
        link={"up": up.stats.as_dict(), "down": down.stats.as_dict()},
        vehicle_rejects=rejects,
        crashed=crashed or not all(math.isfinite(v) for v in _e_rms(summary)),
        truth=truth,
        true_e_rms=true_e,
    )


def _e_rms(summary: dict[str, Any]) -> list[float]:
    return [float(a["e_rms"]) for a in summary["axes"].values()]
