"""The fault suite: closed-loop flights over real loopback sockets, the vehicle on its
real-time clock in its own process, one flight per bundled profile (configs/faults/),
the link faults injected on the controller's socket, the sensor and plant faults by the
simulator. Also: the standalone proxy between the two processes, and a long soak.

Marker ``faults`` (CI runs it). Every bound is explained where it is asserted; the
per-profile tracking bound and its reason live in the profile's [expect] table.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from quadmrac_offboard.common.config import ExperimentConfig, bundled_config_path, load_config
from quadmrac_offboard.common.fault_profile import FaultProfile, bundled_profiles, load_profile
from quadmrac_offboard.common.udp import free_udp_port
from quadmrac_offboard.control.layout import AXES
from quadmrac_offboard.control.trace import TRACE_COLUMNS, core_finite
from quadmrac_offboard.faults.runtime import FaultyEndpoint
from quadmrac_offboard.offboard.app import FlyApp
from tests.sim_process import SimProcess

pytestmark = pytest.mark.faults

SUITE_CFG = bundled_config_path("fault_suite.toml")
PROFILES = [p for p in bundled_profiles() if p.stem != "clean"]
COL = {c: i for i, c in enumerate(TRACE_COLUMNS)}
THETA_COLS = [COL[f"theta_hat_{ax}"] for ax in AXES]


@dataclass
class Flight:
    summary: dict[str, Any]
    vehicle: dict[str, Any]
    trace: np.ndarray
    link: dict[str, dict[str, float]] | None


def fly(
    tmp: Path,
    profile_path: Path,
    cfg: ExperimentConfig | None = None,
    duration_s: float | None = None,
    link_in_process: bool = True,
) -> Flight:
    """One real-time flight: ``quadmrac sim --faults`` in its own process, the controller
    here with the profile's link faults on its socket."""
    tmp.mkdir(parents=True, exist_ok=True)
    cfg = cfg or load_config(SUITE_CFG)
    profile = load_profile(profile_path)
    sim = SimProcess(tmp, "--config", str(SUITE_CFG), "--faults", str(profile_path))
    try:
        app = FlyApp(
            cfg,
            connect=f"udpin:127.0.0.1:{sim.client_port}",
            duration_s=duration_s,
            progress=False,
            link_faults=profile if link_in_process else None,
        )
        doc = asyncio.run(app.run())
        report = sim.stop()
    finally:
        sim.kill()
    ep = app.endpoint
    link = ep.stats() if isinstance(ep, FaultyEndpoint) else None
    trace = np.array(app.session.trace)
    np.save(tmp / "trace.npy", trace)  # for a post-mortem of a failed bound
    (tmp / "summary.json").write_text(json.dumps(doc, indent=2))
    return Flight(doc, report, trace, link)


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> Flight:
    f = fly(tmp_path_factory.mktemp("clean"), bundled_config_path("faults") / "clean.toml")
    check_healthy(f)
    return f


def check_healthy(f: Flight) -> None:
    """No crash, no NaN, the flight flown to its end."""
    s = f.summary
    assert s["error"] is None and s["phase"] == "DONE", (s["error"], s["events"])
    kinds = [e["kind"] for e in f.vehicle["events"]]
    assert "crash" not in kinds
    assert f.trace.size and core_finite(f.trace)
    # The trace runs to the flight's end (a failsafe and its recovery included).
    assert f.trace[-1, 0] > load_config(SUITE_CFG).run.duration_s - 0.1


# Regressor of each axis's MRAC, from the measured rates (step.py): θ̇ψ̇, φ̇ψ̇, φ̇θ̇.
REGRESSOR_COLS = [
    (COL["theta_d"], COL["psi_d"]),
    (COL["phi_d"], COL["psi_d"]),
    (COL["phi_d"], COL["theta_d"]),
]


def check_theta_bounded(f: Flight, cfg: ExperimentConfig) -> None:
    """Θ̂ stays in e-mod's invariant set: |Θ̂(t)| ≤ max over s ≤ t of |Φ(s)|/σ, per axis.

    Θ̂̇ = Γ(Φ eᵀPB − σ|eᵀPB|Θ̂) points inwards wherever |Θ̂| > |Φ|/σ, and the implicit
    leakage step keeps that exactly: |Θ̂ + hΓΦeᵀPB| / (1 + hΓσ|eᵀPB|) ≤ M when |Θ̂| ≤ M and
    |Φ| ≤ σM, for any h. So this is the law's own bound, at every sample; it fails for a law
    without leakage (plain MRAC at 250 Hz reaches 1e4), for explicit leakage once
    Γσ|eᵀPB|h > 2 (the NaN under the rotor failure), and for any drift. It is not
    Theorem 1's c2, which bounds where V̇ may be positive, not Θ̃ at every sample."""
    assert cfg.mrac.law == "emod" and cfg.mrac.leakage == "implicit"
    sigma = cfg.mrac.sigma
    assert np.all(np.isfinite(f.trace[:, THETA_COLS]))
    for i, ax in enumerate(AXES):
        a, b = REGRESSOR_COLS[i]
        bound = np.maximum.accumulate(np.abs(f.trace[:, a] * f.trace[:, b])) / sigma
        th = np.abs(f.trace[:, THETA_COLS[i]])
        worst = int(np.argmax(th - bound))
        assert th[worst] <= bound[worst] * (1 + 1e-9) + 1e-12, (ax, th[worst], bound[worst])


def check_tracking(f: Flight, clean: Flight, prof: FaultProfile) -> None:
    ex = prof.expect
    for ax in AXES:
        c = clean.summary["axes"][ax]["e_rms"]
        bound = max(ex.tracking_factor * c, c + ex.tracking_floor_rad)
        got = f.summary["axes"][ax]["e_rms"]
        assert got <= bound, f"{prof.name} {ax}: e_rms {got:.4f} > {bound:.4f} ({ex.why})"


def check_failsafe(f: Flight, prof: FaultProfile, cfg: ExperimentConfig) -> None:
    fs = f.vehicle["failsafes"]
    if not prof.expect.failsafe:
        assert fs == [], fs
        return
    assert len(fs) >= 1
    for e in fs:
        # The vehicle checks its setpoint age after every 1 ms physics tick, so it fires
        # in the first tick past COM_OF_LOSS_T (+ one physics step of rounding).
        age = e["t_s"] - e["last_setpoint_s"]
        assert cfg.vehicle.offboard_loss_s < age <= cfg.vehicle.offboard_loss_s + 0.0012, e


def check_outage(f: Flight, prof: FaultProfile, cfg: ExperimentConfig) -> None:
    s = f.summary
    assert s["link"]["losses"] == prof.expect.link_losses
    if not prof.expect.link_losses:
        return
    timeout, period = cfg.offboard.telemetry_timeout_s, cfg.run.control_period_s
    # The watchdog ticks every half control period: a loss is seen within its timeout
    # plus one period (the other half is for the event loop's timer slack).
    for d in s["link"]["loss_detect_s"]:
        assert timeout <= d <= timeout + period, d
    # Adaptation frozen: no sample in the gap; Θ̂ when adaptation resumed is Θ̂ when the
    # telemetry was lost, bit for bit; and the samples flown after the gap before the
    # vehicle's mode was known (if the first thing back was a sample, not a heartbeat
    # announcing the failsafe) kept it too.
    t = f.trace[:, 0]
    gap = int(np.argmax(np.diff(t))) + 1
    assert t[gap] - t[gap - 1] > prof.up.outages[0].duration_s * 0.9
    (fr,) = s["freezes"]
    assert fr["theta_at_resume"] == fr["theta_at_loss"]
    assert fr["resumed_t_s"] >= t[gap]
    frozen = np.flatnonzero(f.trace[:, COL["frozen"]] > 0)
    assert np.all(f.trace[frozen][:, THETA_COLS] == np.array(fr["theta_at_loss"]))
    # The configured recovery (fault_suite.toml: resume): OFFBOARD taken back once and
    # the flight flown to its end, adapting again.
    assert s["recoveries"] == 1
    modes = [e["text"] for e in f.vehicle["events"] if e["kind"] == "mode"]
    assert modes.count("Mode OFFBOARD") == 2, modes
    after = f.trace[t >= fr["resumed_t_s"]][:, THETA_COLS]
    assert after.shape[0] > 100 and not np.allclose(after[-1], after[0])


def check_corruption(f: Flight, prof: FaultProfile) -> None:
    assert f.link is not None
    up, down = f.link["send"], f.link["recv"]
    v = f.vehicle
    if prof.up.corrupt > 0:
        # The controller sends one frame per datagram, so the vehicle decodes exactly one
        # frame from each intact datagram and none from a damaged one: what it received
        # minus what it acted on is the number of damaged datagrams (CRC-16 catches every
        # single-bit error). The last one or two may still be in flight at the end.
        bad_seen = v["rx_datagrams"] - v["rx_frames"]
        assert up["corrupted"] - 2 <= bad_seen <= up["corrupted"], (bad_seen, up)
        assert sum(v["rejected"].values()) >= bad_seen > 0
    if prof.down.corrupt > 0:
        assert down["corrupted"] > 0
        rej = f.summary["link"]["rejected"]
        # Frames of unwanted ids are skipped undecoded, so not every damaged datagram
        # shows as a reject; the controller's wanted frames are most of the bytes.
        assert sum(v for k, v in rej.items() if k != "not wanted") >= 0.3 * down["corrupted"]


@pytest.mark.parametrize("path", PROFILES, ids=[p.stem for p in PROFILES])
def test_profile(path: Path, clean: Flight, tmp_path: Path) -> None:
    prof = load_profile(path)
    cfg = load_config(SUITE_CFG)
    f = fly(tmp_path, path)
    (tmp_path / "summary.json").write_text(json.dumps(f.summary, indent=2))
    check_healthy(f)
    check_theta_bounded(f, cfg)
    check_tracking(f, clean, prof)
    check_failsafe(f, prof, cfg)
    check_outage(f, prof, cfg)
    if prof.has_link_faults:
        check_corruption(f, prof)
        assert f.link is not None
        # The injector really did something: the configured stages show in its counters.
        up, down = f.link["send"], f.link["recv"]
        lost = sum(up[k] + down[k] for k in ("lost_random", "lost_burst", "lost_outage"))
        if prof.up.loss or prof.up.gilbert_elliott.p or prof.up.outages:
            assert lost > 0
        if prof.down.bandwidth_bps:
            assert down["delay_mean_s"] > 0.001
    if prof.sensor.faults:
        counts = f.vehicle["vehicle_faults"]["sensor_samples_faulted"]
        assert {x.kind for x in prof.sensor.faults} <= set(counts), counts
    if prof.plant.events:
        applied = f.vehicle["vehicle_faults"]["plant_events"]
        assert len(applied) == len(prof.plant.events)


def test_outage_through_the_proxy_process(clean: Flight, tmp_path: Path) -> None:
    """``quadmrac faults --profile`` as its own process between ``quadmrac sim`` and the
    controller (no in-process faults): the same outage behaviour, and its report."""
    path = bundled_config_path("faults") / "outage.toml"
    prof = load_profile(path)
    cfg = load_config(SUITE_CFG)
    sim = SimProcess(tmp_path, "--config", str(SUITE_CFG))  # sends to its client_port
    ctl = free_udp_port()
    rep = tmp_path / "proxy.json"
    proxy = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "quadmrac_offboard.cli",
            "faults",
            "--profile",
            str(path),
            "--listen",
            f"127.0.0.1:{sim.client_port}",
            "--controller",
            f"127.0.0.1:{ctl}",
            "--report",
            str(rep),
            "--quiet",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        app = FlyApp(cfg, connect=f"udpin:127.0.0.1:{ctl}", progress=False)
        doc = asyncio.run(app.run())
        vehicle = sim.stop()
    finally:
        sim.kill()
        proxy.terminate()
        err = proxy.communicate(timeout=20)[1]
    assert proxy.returncode == 0, err
    f = Flight(doc, vehicle, np.array(app.session.trace), None)
    check_healthy(f)
    check_theta_bounded(f, cfg)
    check_failsafe(f, prof, cfg)
    check_outage(f, prof, cfg)
    r = json.loads(rep.read_text())
    # The proxy cut both directions for the outage's 2 s: at 250 Hz about 500 datagrams
    # each way (telemetry down; setpoints up, fewer once the controller holds).
    assert r["down"]["lost_outage"] == pytest.approx(2.0 / cfg.run.control_period_s, rel=0.1)
    assert r["up"]["lost_outage"] > 50
    assert r["down"]["delivered"] > 4000 and r["up"]["delivered"] > 4000


def test_long_soak_noise_and_loss_no_drift(tmp_path: Path) -> None:
    """120 s of the paper's angle noise plus 5 % loss each way, e-mod: Θ̂ stays in the
    law's invariant set throughout and does not drift. Drift would show as Θ̂ still
    growing: the 99th percentile of |Θ̂ − Θ| over the last 40 s is held to 1.5 times that
    of the 40 s before, plus 0.02 (a noise-driven wander that settles stays within it, a
    drift does not; the percentile, not the maximum, so that one large excursion of the
    wander, up to the invariant bound, is not taken for a trend)."""
    path = tmp_path / "soak.toml"
    path.write_text(
        'seed = 31\n[link]\nloss = 0.05\n[[sensor.faults]]\nkind = "noise"\n'
        'channels = ["phi", "theta", "psi"]\nstd = 0.08\n'
    )
    cfg = load_config(SUITE_CFG).replace(run__duration_s=120.0)
    f = fly(tmp_path / "run", path, cfg=cfg)
    s = f.summary
    assert s["error"] is None and s["phase"] == "DONE"
    assert core_finite(f.trace) and f.trace[-1, 0] > 119.9
    check_theta_bounded(f, cfg)
    t = f.trace[:, 0]
    for i, ax in enumerate(AXES):
        err = np.abs(f.trace[:, THETA_COLS[i]] - s["axes"][ax]["theta_ideal"])
        mid = np.percentile(err[(t >= 40) & (t < 80)], 99)
        last = np.percentile(err[t >= 80], 99)
        assert last <= 1.5 * mid + 0.02, (ax, mid, last)
