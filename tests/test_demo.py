"""`quadmrac demo` end to end: two processes on loopback, lockstep, compared with the batch
simulation of the same config and seed; two runs give the same message sequence."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from quadmrac_offboard.cli import main


def messages(tlog: Path) -> list[tuple[str, Any]]:
    """(type, fields) of every frame the controller received or sent, in order."""
    log = mavutil.mavlink_connection(str(tlog))
    out = []
    while (m := log.recv_match()) is not None:
        out.append((m.get_type(), repr(sorted(m.to_dict().items()))))  # repr: NaN == NaN
    return out


def test_demo_agrees_with_batch_and_is_deterministic(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["demo", "--out", str(a), "--duration", "6", "--quiet"]) == 0
    s = json.loads((a / "summary.json").read_text())
    for key in (
        "duration_s",
        "control_rate_hz",
        "output",
        "clock",
        "axes",
        "altitude",
        "link",
        "latency_us",
        "failsafes",
        "tlogs",
    ):
        assert key in s
    assert s["clock"] == "lockstep" and s["output"] == "actuator"
    assert s["control_rate_hz"] == 250.0 and s["samples"] == 1500
    # The only difference from the batch run is MAVLink's float32 fields: well under 1 %.
    assert s["agreement"]["max_rel_diff"] < 0.01, s["agreement"]
    for ax in ("roll", "pitch", "yaw"):
        assert 0.0 < s["axes"][ax]["e_rms"] < 1.0
    assert abs(s["altitude"]["final_m"] - 1.0) < 0.3
    for f in (
        "demo_tracking.png",
        "demo_errors.png",
        "demo_theta_hat.png",
        "demo_outputs.png",
        "vehicle.tlog",
        "controller.tlog",
        "trace.csv",
    ):
        assert (a / f).stat().st_size > 0, f
    kinds = [e["kind"] for e in s["vehicle_report"]["events"]]
    assert "armed" in kinds and "offboard_lost" not in kinds

    assert main(["demo", "--out", str(b), "--duration", "6", "--quiet", "--no-compare"]) == 0
    ma, mb = messages(a / "controller.tlog"), messages(b / "controller.tlog")
    sa_ev = json.loads((a / "summary.json").read_text())["events"]
    sb_ev = json.loads((b / "summary.json").read_text())["events"]
    # The first frames differ only by how many boot heartbeats the vehicle repeated before
    # the controller was up; from the controller's first setpoint on, all must be equal.
    start_a = next(i for i, m in enumerate(ma) if m[0] == "SET_ACTUATOR_CONTROL_TARGET")
    start_b = next(i for i, m in enumerate(mb) if m[0] == "SET_ACTUATOR_CONTROL_TARGET")
    assert len(ma) - start_a > 3000
    sa, sb = ma[start_a:], mb[start_b:]
    if sa != sb:  # say where and what, not just that they differ
        i = next((k for k, (x, y) in enumerate(zip(sa, sb, strict=False)) if x != y), None)
        i = min(len(sa), len(sb)) if i is None else i
        ctx_a = [t for t, _ in sa[max(0, i - 3) : i + 3]]
        ctx_b = [t for t, _ in sb[max(0, i - 3) : i + 3]]
        raise AssertionError(
            f"sequences differ at {i} of {len(sa)}/{len(sb)}: {ctx_a} vs {ctx_b}; "
            f"a: {sa[i] if i < len(sa) else None}; b: {sb[i] if i < len(sb) else None}; "
            f"events a {sa_ev}, b {sb_ev}"
        )


def test_demo_on_jsbsim_f450_stays_bounded(tmp_path: Path) -> None:
    """The same controller against JSBSim's F450 (another mass, inertia, motors): the MRAC
    must keep it flying and bounded. Tracking is much worse than on the paper's plant
    (e_rms about 0.1 rad, docs/performance.md), so the bounds only say "did not diverge":
    errors below 0.6 rad (6 × the 0.1 rad command) and Θ̂ below 10 (|Θ| ≤ 0.05 here)."""
    out = tmp_path / "j"
    rc = main(["demo", "--backend", "jsbsim", "--out", str(out), "--duration", "8", "--quiet"])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["backend"] == "jsbsim" and "agreement" not in s and s["samples"] == 2000
    for ax in ("roll", "pitch", "yaw"):
        a = s["axes"][ax]
        assert a["e_sup"] < 0.6 and abs(a["theta_hat_final"]) < 10.0, (ax, a)
    assert abs(s["altitude"]["final_m"] - 1.0) < 0.5
    assert not s["vehicle_report"]["rejected"], s["vehicle_report"]["rejected"]


def test_demo_in_real_time(tmp_path: Path) -> None:
    """--realtime: the vehicle on the wall clock; the summary says so and reports the
    controller's telemetry-to-setpoint latency (its size is a benchmark, not a test)."""
    out = tmp_path / "rt"
    assert main(["demo", "--realtime", "--out", str(out), "--duration", "3", "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["clock"] == "realtime" and abs(s["samples"] - 750) <= 2 and "agreement" not in s
    assert 0 < s["latency_us"]["p50"] <= s["latency_us"]["p99"]
    assert 2.5 < s["flight_wall_s"] < 4.0  # 3 s of flight took about 3 s of wall time
    for ax in ("roll", "pitch", "yaw"):
        assert s["axes"][ax]["e_rms"] < 0.3
