"""The in-flight path (offboard/fast_period.py, period_kernel.py) against the general path
in the scenarios tests/test_fast_period.py does not fly: a ground station tuning the MRAC
in flight (PARAM_SET, diagnostics), a telemetry gap the watchdog detects (the session's
wall-clock timer, driven here as the event loop would), the vehicle's clock leaping ahead
and back, non-finite telemetry, datagrams of LOCAL_POSITION_NED alone, ATTITUDE and
LOCAL_POSITION_NED split and reordered, a CSV of commands (no in-flight path), the trace
kept in memory across its blocks, the design rebuilt mid-flight, the vehicle failing safe
and the flight resumed, an interrupt, randomly mangled datagrams, the tlog's disk full.
Each flight is flown
both ways, in one process against sim_bridge's Autopilot and the paper's plant, on the
vehicle's clock and a wall clock of the test's own, and must send the same frames (to the
vehicle and to the ground station), log the same tlog records, write the same trace and
sum up the same."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import math
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common import tlog as tlog_module
from quadmrac_offboard.common.codec import MavCodec
from quadmrac_offboard.common.config import ExperimentConfig, bundled_config_path, load_config
from quadmrac_offboard.common.params import int_bits
from quadmrac_offboard.common.udp import Addr
from quadmrac_offboard.control.build import controller_for
from quadmrac_offboard.offboard import app as app_module
from quadmrac_offboard.offboard.app import FlyApp
from quadmrac_offboard.offboard.flight_record import BLOCK
from quadmrac_offboard.offboard.session import Phase
from sim_bridge.autopilot import Autopilot
from sim_bridge.plant_backend import PaperPlant
from sim_bridge.server import batch_frames, vehicle_codec, warm_up
from tests.mav_harness import tlog_frames, with_fields

M = mavlink
VEHICLE: Addr = ("127.0.0.1", 14580)
GCS: Addr = ("127.0.0.1", 14550)
WALL0 = 1000.0  # the test's wall clock at the vehicle's boot


class Clock:
    """The wall clock FlyApp, the session and the tlog's flushes see (time.monotonic in
    offboard/app.py and common/tlog.py)."""

    def __init__(self) -> None:
        self.now = WALL0

    def monotonic(self) -> float:
        return self.now


class Capture:
    local: Addr = ("127.0.0.1", 0)

    def __init__(self) -> None:
        self.sent: list[tuple[bytes, Addr | None]] = []

    async def open(self, on_data: Any) -> None:
        pass

    def send(self, data: bytes, peer: Addr | None = None) -> None:
        self.sent.append((data, peer))

    def close(self) -> None:
        pass


@dataclasses.dataclass
class Ctx:
    """What a scenario's hooks see."""

    app: FlyApp
    ap: Autopilot
    cfg: ExperimentConfig
    gcs: MavCodec
    gcs_rx: list[Any] = dataclasses.field(default_factory=list)  # what the GCS decoded
    marks: dict[str, Any] = dataclasses.field(default_factory=dict)


Frames = list[tuple[Any, bytes]]  # (message, packed frame) of one vehicle instant
Deliver = Callable[[Ctx, Frames], list[bytes]]


@dataclasses.dataclass
class Scenario:
    output: str = "actuator"
    seconds: float = 3.0
    keep_trace: bool = False
    trace_file: bool = True
    edit_cfg: Callable[[ExperimentConfig, Path], ExperimentConfig] | None = None
    # the vehicle's messages of an instant, as they will be packed (copy to change)
    edit_msgs: Callable[[Ctx, list[Any]], list[Any]] | None = None
    deliver: Deliver | None = None  # frames -> datagrams (default: batched as the server)
    each_period: Callable[[Ctx], None] | None = None  # before the instant's datagrams
    # an exception out of a datagram or timer callback is the event loop's to log (it
    # goes on): counted here, instead of ending the flight
    loop_catches: bool = False


def _cfg(sc: Scenario, tmp: Path) -> ExperimentConfig:
    cfg = load_config(bundled_config_path("demo.toml"))
    o = dataclasses.replace(cfg.offboard, output=sc.output)  # type: ignore[arg-type]
    cfg = dataclasses.replace(cfg, offboard=o)
    return sc.edit_cfg(cfg, tmp) if sc.edit_cfg is not None else cfg


def _call(ctx: Ctx, sc: Scenario, fn: Callable[..., None], *args: Any) -> None:
    """A callback as the event loop calls it."""
    if not sc.loop_catches:
        fn(*args)
        return
    try:
        fn(*args)
    except Exception as exc:  # asyncio logs it and goes on
        ctx.marks.setdefault("raised", []).append(f"{fn.__name__}: {exc}")


def _run_timers(ctx: Ctx, sc: Scenario, clock: Clock, until: float) -> None:
    """The event loop's part: the session's timer fires at its instant (FlyApp._rearm
    armed it at app._timer_at on the loop's clock, the wall clock here)."""
    app = ctx.app
    for _ in range(10_000):
        if app._timer is None or app._timer_at > until:
            break
        clock.now = max(clock.now, app._timer_at)
        app._timer.cancel()
        _call(ctx, sc, app._fire)
    else:  # pragma: no cover - a timer re-armed in the past, forever
        raise AssertionError("the timer does not advance")
    clock.now = until


def fly(tmp: Path, sc: Scenario, fast: bool, monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    clock = Clock()
    fake_time = types.SimpleNamespace(
        monotonic=clock.monotonic, perf_counter=time.perf_counter, time_ns=time.time_ns
    )
    monkeypatch.setattr(app_module, "time", fake_time)
    monkeypatch.setattr(tlog_module, "time", fake_time)  # its blocks' flushes too

    async def main() -> dict[str, Any]:
        cfg = _cfg(sc, tmp)
        plant = PaperPlant(cfg)
        warm_up(plant)
        ap = Autopilot(cfg, plant)
        vc = vehicle_codec(cfg)
        period = round(cfg.run.control_period_s / ap.dt)
        app = FlyApp(
            cfg,
            connect="udpout:127.0.0.1:14580",
            tlog=tmp / "c.tlog",
            duration_s=sc.seconds,
            progress=False,
            trace=tmp / "trace.csv" if sc.trace_file else None,
            keep_trace=sc.keep_trace,
            fast=fast,
        )
        cap = Capture()
        app.transport = cap
        ctx = Ctx(app, ap, cfg, MavCodec(255, 190))
        sent: list[tuple[bytes, Addr | None]] = []
        s = app.session
        s.start(clock.now)
        app._rearm()
        while not s.finished and ap.now < sc.seconds + 30.0:
            _run_timers(ctx, sc, clock, WALL0 + ap.now)
            if sc.each_period is not None:
                sc.each_period(ctx)
            msgs, ap.outbox = ap.outbox, []
            if sc.edit_msgs is not None:
                msgs = sc.edit_msgs(ctx, msgs)
            frames = [(m, vc.pack(m)) for m in msgs]
            if sc.deliver is not None:
                datagrams = sc.deliver(ctx, frames)
            else:
                datagrams = [d for d, _ in batch_frames([raw for _, raw in frames])]
            for d in datagrams:
                _call(ctx, sc, app._from_vehicle, d, VEHICLE)
            for raw, peer in cap.sent:
                if peer == GCS:
                    ctx.gcs_rx += [f.msg for f in ctx.gcs.feed(raw)]
                else:
                    for f in vc.feed(raw):
                        ap.handle(f)
            sent += cap.sent
            cap.sent.clear()
            ap.advance(period)
        if app._timer is not None:
            app._timer.cancel()
        app.session.record.flush()
        if app.trace_writer is not None:
            app.trace_writer.close()
        assert app.tlog is not None
        fh: Any = app.tlog._fh
        if isinstance(fh, _FullDisk):  # what could not be written is lost
            app.tlog._fh = fh.fh
            app.tlog._buf.clear()
        app.tlog.close()
        assert s.error is None, s.error
        return {
            "sent": sent,
            "summary": app.summary(),
            "fast": app.fast,
            "trace_array": s.record.trace_array(),
            "gcs_rx": ctx.gcs_rx,
            "marks": ctx.marks,
            "phase": s.phase,
        }

    got = asyncio.run(main())
    got["tlog"] = (tmp / "c.tlog").read_bytes()
    got["trace"] = (tmp / "trace.csv").read_text() if sc.trace_file else ""
    return got


def _tlog_records(raw: bytes) -> list[tuple[int, bytes]]:
    """(stamp, frame) per record; stamps from the first setpoint on less that one's (as in
    tests/test_fast_period.py), the earlier ones (the wall clock's) left out."""
    out = tlog_frames(raw)
    first = next(k for k, (_, f) in enumerate(out) if f[6] == 191 and f[7] in (139, 82))
    t0 = out[first][0]
    return [(ts - t0 if k >= first else 0, f) for k, (ts, f) in enumerate(out)]


_WALL_KEYS = ("latency_us", "flight_wall_s", "speed_vs_real_time", "tlogs")


def _comparable(summary: dict[str, Any]) -> dict[str, Any]:
    doc = {k: v for k, v in summary.items() if k not in _WALL_KEYS}
    doc["link"] = {k: v for k, v in doc["link"].items() if k != "in_flight_path"}
    out: dict[str, Any] = json.loads(json.dumps(doc, sort_keys=True, default=str))
    return out


def both_ways(
    tmp: Path, sc: Scenario, monkeypatch: pytest.MonkeyPatch
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The flight flown with the path and without; everything compared."""
    (tmp / "fast").mkdir()
    (tmp / "general").mkdir()
    fast = fly(tmp / "fast", sc, True, monkeypatch)
    general = fly(tmp / "general", sc, False, monkeypatch)
    assert general["fast"] is None
    fs, gs = fast["sent"], general["sent"]
    for k, (a, b) in enumerate(zip(fs, gs, strict=False)):
        assert a == b, f"frame {k} differs: {a[0].hex()} to {a[1]} vs {b[0].hex()} to {b[1]}"
    assert len(fs) == len(gs)
    ft, gt = _tlog_records(fast["tlog"]), _tlog_records(general["tlog"])
    for k, (a2, b2) in enumerate(zip(ft, gt, strict=False)):
        assert a2 == b2, f"tlog record {k} differs: {a2[0]} {a2[1].hex()} vs {b2[0]} {b2[1].hex()}"
    assert len(ft) == len(gt)
    if sc.trace_file:
        fl, gl = fast["trace"].splitlines(), general["trace"].splitlines()
        for k, (a3, b3) in enumerate(zip(fl, gl, strict=False)):
            assert a3 == b3, f"trace row {k} differs:\n{a3}\n{b3}"
        assert len(fl) == len(gl)
    np.testing.assert_array_equal(fast["trace_array"], general["trace_array"])
    fsum, gsum = _comparable(fast["summary"]), _comparable(general["summary"])
    for key in sorted(set(fsum) | set(gsum)):
        assert fsum.get(key) == gsum.get(key), f"summary[{key!r}] differs"
    assert fast["phase"] == general["phase"]
    return fast, general


def _kinds(summary: dict[str, Any]) -> list[str]:
    return [e["kind"] for e in summary["events"]]


def _flying(ctx: Ctx) -> bool:
    s = ctx.app.session
    return s.phase == Phase.FLY and s.t0 is not None


# ---------------------------------------------------------------- the scenarios


def test_ground_station_tunes_the_mrac_in_flight(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A GCS (another address) heard from before the flight, its heartbeat every second;
    in flight it sets Γ of roll, then the law and σ, reads the list; diagnostics at
    50 Hz go to it meanwhile."""

    def edit(cfg: ExperimentConfig, tmp: Path) -> ExperimentConfig:
        o = dataclasses.replace(cfg.offboard, diagnostics_hz=50.0)
        return dataclasses.replace(cfg, offboard=o)

    def gcs_send(ctx: Ctx, msg: Any) -> None:
        ctx.app._from_other(ctx.gcs.pack(msg), GCS)

    def each(ctx: Ctx) -> None:
        mav = ctx.gcs.mav
        now = ctx.ap.now
        k = round(now / ctx.ap.dt)
        if k % round(1.0 / ctx.ap.dt) == 0:
            gcs_send(ctx, mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4))
        if not _flying(ctx):
            return
        t = ctx.app.session.flight_time()
        done = ctx.marks.setdefault("done", set())
        plan: list[tuple[float, str, Any]] = [
            (0.5, "gamma", mav.param_set_encode(1, 191, b"MRAC_GAMMA_R", 4000.0, 9)),
            (1.0, "law", mav.param_set_encode(1, 191, b"MRAC_LAW", int_bits(1), 6)),
            (1.01, "sigma", mav.param_set_encode(1, 191, b"MRAC_SIGMA", 0.3, 9)),
            (1.5, "list", mav.param_request_list_encode(1, 191)),
            (2.0, "bad", mav.param_set_encode(1, 191, b"MRAC_SIGMA", math.nan, 9)),
        ]
        for at, name, msg in plan:
            if t >= at and name not in done:
                done.add(name)
                ctx.marks.setdefault("taken_at", {})[name] = (
                    ctx.app.fast.taken if ctx.app.fast else 0
                )
                gcs_send(ctx, msg)

    sc = Scenario(seconds=3.0, edit_cfg=edit, each_period=each)
    fast, _ = both_ways(tmp_path, sc, monkeypatch)
    assert fast["fast"].taken > 0.8 * 250 * sc.seconds
    # the path flew between the changes
    at = fast["marks"]["taken_at"]
    assert at["gamma"] < at["law"] < at["list"] < fast["fast"].taken
    assert _kinds(fast["summary"]).count("param") == 3
    names = [m.get_type() for m in fast["gcs_rx"]]
    assert names.count("NAMED_VALUE_FLOAT") > 50 and "DEBUG_FLOAT_ARRAY" in names
    assert names.count("PARAM_VALUE") >= 8


def test_design_rebuilt_in_flight(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The session's design rebuilt mid-flight (session._build: a new controller, ground
    station link and record, as identification does): the path takes the new arrays."""

    def each(ctx: Ctx) -> None:
        if _flying(ctx) and ctx.app.session.flight_time() >= 1.0 and "rebuilt" not in ctx.marks:
            s = ctx.app.session
            ctx.marks["rebuilt"] = ctx.app.fast.taken if ctx.app.fast else 0
            ctx.marks["old"] = (s.ctrl, s.record)
            s._build(controller_for(ctx.cfg, s.output))

    sc = Scenario(seconds=2.5, each_period=each, keep_trace=True)
    fast, _ = both_ways(tmp_path, sc, monkeypatch)
    assert 0 < fast["marks"]["rebuilt"] < fast["fast"].taken - 200
    old_ctrl, old_rec = fast["marks"]["old"]
    assert fast["fast"]._from[0] is not old_ctrl and fast["fast"]._from[1] is not old_rec


@pytest.mark.parametrize(
    ("policy", "gap_s"), [("hold_last", 0.5), ("level_hover", 0.5), ("hold_last", 0.12)]
)
def test_telemetry_gap(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, policy: str, gap_s: float
) -> None:
    """``gap_s`` of the vehicle's datagrams lost in flight. 0.5 s: the watchdog (the
    timer) declares the link lost, the loss policy streams, the telemetry comes back
    (resync, adaptation frozen until a heartbeat confirms OFFBOARD), and the path takes
    over again. 0.12 s (below telemetry_timeout_s): no loss declared, and the path steps
    over the gap (the interval capped at dt_max_s)."""

    def edit(cfg: ExperimentConfig, tmp: Path) -> ExperimentConfig:
        o = dataclasses.replace(cfg.offboard, loss_policy=policy)  # type: ignore[arg-type]
        return dataclasses.replace(cfg, offboard=o)

    def deliver(ctx: Ctx, frames: Frames) -> list[bytes]:
        s = ctx.app.session
        if _flying(ctx) and "lost_from" not in ctx.marks and s.flight_time() >= 1.0:
            ctx.marks["lost_from"] = ctx.ap.now
            ctx.marks["taken_before"] = ctx.app.fast.taken if ctx.app.fast else 0
        lf = ctx.marks.get("lost_from")
        if lf is not None and lf <= ctx.ap.now < lf + gap_s:
            return []
        if (
            lf is not None
            and ctx.app.fast is not None
            and len(ctx.marks.setdefault("after", [])) < 2
        ):
            ctx.marks["after"].append(ctx.app.fast.taken)  # before the 1st and 2nd after it
        return [d for d, _ in batch_frames([raw for _, raw in frames])]

    sc = Scenario(seconds=3.5, edit_cfg=edit, deliver=deliver)
    fast, _ = both_ways(tmp_path, sc, monkeypatch)
    kinds = _kinds(fast["summary"])
    before = fast["marks"]["taken_before"]
    assert before > 200 and fast["fast"].taken > before + 200
    if gap_s > 0.2:
        assert "link_lost" in kinds and "link_recovered" in kinds and "offboard_confirmed" in kinds
        assert fast["summary"]["link"]["losses"] == 1
        assert "theta_at_resume" in fast["summary"]["freezes"][0]
    else:
        assert "link_lost" not in kinds
        # the first datagram after the gap was the path's (its interval > dt_max_s)
        a, b = fast["marks"]["after"]
        assert b == a + 1


def _retimed(shift_ms: Callable[[Ctx, int], int]) -> Callable[[Ctx, list[Any]], list[Any]]:
    def edit(ctx: Ctx, msgs: list[Any]) -> list[Any]:
        out = []
        for m in msgs:
            if m.get_type() == "ATTITUDE":
                d = shift_ms(ctx, int(m.time_boot_ms))
                if d:
                    m = with_fields(m, time_boot_ms=max(0, int(m.time_boot_ms) + d))
            out.append(m)
        return out

    return edit


@pytest.mark.parametrize(
    ("name", "shift_s", "once"),
    [
        ("ahead", 15.0, False),  # the clock leaps ahead and goes on from there
        ("back", -2.0, False),  # ... back (a reboot's clock)
        ("stray", 20.0, True),  # one stray sample far ahead, then the clock as it was
        ("small", 0.5, False),  # ahead, but less than the time-jump limit
    ],
)
def test_vehicle_clock_jumps(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, name: str, shift_s: float, once: bool
) -> None:
    def shift(ctx: Ctx, t_ms: int) -> int:
        s = ctx.app.session
        if "from" not in ctx.marks:
            if not (_flying(ctx) and s.flight_time() >= 1.0):
                return 0
            ctx.marks["from"] = t_ms
            ctx.marks["taken_before"] = ctx.app.fast.taken if ctx.app.fast else 0
        if once and t_ms != ctx.marks["from"]:
            return 0
        return round(shift_s * 1000)

    sc = Scenario(seconds=3.0, edit_msgs=_retimed(shift))
    fast, _ = both_ways(tmp_path, sc, monkeypatch)
    kinds = _kinds(fast["summary"])
    if name in ("ahead", "stray"):
        assert "time_jump" in kinds
    if name in ("back", "stray"):
        assert "time_reset" in kinds
    before = fast["marks"]["taken_before"]
    assert before > 200 and fast["fast"].taken > before + 200
    if name == "stray":  # the stray's shift of the flight's time undone: 3 s, not 23
        assert fast["summary"]["samples"] <= 3.0 * 250 + 2
        hb = [d for d, p in fast["sent"] if p != GCS and d[7] == 0]  # our HEARTBEATs
        assert len(hb) >= 3


def test_non_finite_telemetry(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """NaN and inf in ATTITUDE's angles and rates and in LOCAL_POSITION_NED's z and vz,
    one field at a time, now and then in flight."""
    bad: list[tuple[str, str, float]] = [
        ("ATTITUDE", "roll", math.nan),
        ("ATTITUDE", "pitchspeed", math.inf),
        ("LOCAL_POSITION_NED", "z", math.nan),
        ("LOCAL_POSITION_NED", "vz", -math.inf),
        ("ATTITUDE", "yaw", -math.inf),
        ("LOCAL_POSITION_NED", "x", math.nan),  # a field the controller does not read
    ]

    def edit(ctx: Ctx, msgs: list[Any]) -> list[Any]:
        if not _flying(ctx):
            return msgs
        k = ctx.marks["n"] = ctx.marks.get("n", 0) + 1
        if k % 37:
            return msgs
        typ, field, value = bad[(k // 37) % len(bad)]
        out = []
        for m in msgs:
            if m.get_type() == typ:
                m = with_fields(m, **{field: value})
            out.append(m)
        return out

    sc = Scenario(seconds=3.0, edit_msgs=edit)
    fast, _ = both_ways(tmp_path, sc, monkeypatch)
    assert fast["summary"]["measurements_rejected"] > 5
    assert fast["fast"].taken > 0.8 * 250 * sc.seconds


def _split(order: str) -> Deliver:
    """ATTITUDE and LOCAL_POSITION_NED in datagrams of their own (the other frames in a
    third), in ``order``; or ("reverse") in one datagram, ATTITUDE first."""

    def deliver(ctx: Ctx, frames: Frames) -> list[bytes]:
        att = [raw for m, raw in frames if m.get_type() == "ATTITUDE"]
        lpn = [raw for m, raw in frames if m.get_type() == "LOCAL_POSITION_NED"]
        rest = [raw for m, raw in frames if m.get_type() not in ("ATTITUDE", "LOCAL_POSITION_NED")]
        if order == "reverse":
            return [b"".join(att + lpn + rest)] if att or lpn or rest else []
        parts = {"att": b"".join(att), "lpn": b"".join(lpn), "rest": b"".join(rest)}
        return [parts[p] for p in order.split(",") if parts[p]]

    return deliver


@pytest.mark.parametrize("order", ["lpn,att,rest", "att,lpn,rest", "rest,att,lpn", "reverse"])
def test_attitude_and_position_apart_and_reordered(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, order: str
) -> None:
    sc = Scenario(seconds=2.5, deliver=_split(order))
    fast, _ = both_ways(tmp_path, sc, monkeypatch)
    # every period's datagrams (LOCAL_POSITION_NED's alone too) went through the path
    per_period = 1 if order == "reverse" else 2
    assert fast["fast"].taken > (per_period - 0.4) * 250 * sc.seconds


def test_position_only_datagrams(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every 7th instant's ATTITUDE lost: its datagram holds LOCAL_POSITION_NED alone."""

    def edit(ctx: Ctx, msgs: list[Any]) -> list[Any]:
        if not _flying(ctx):
            return msgs
        k = ctx.marks["n"] = ctx.marks.get("n", 0) + 1
        if k % 7:
            return msgs
        ctx.marks["dropped"] = ctx.marks.get("dropped", 0) + 1
        return [m for m in msgs if m.get_type() != "ATTITUDE"]

    sc = Scenario(seconds=3.0, edit_msgs=edit, output="rates")
    fast, _ = both_ways(tmp_path, sc, monkeypatch)
    assert fast["marks"]["dropped"] > 50
    assert fast["fast"].taken > 0.8 * 250 * sc.seconds


def test_command_csv_flies_without_the_path(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def edit(cfg: ExperimentConfig, tmp: Path) -> ExperimentConfig:
        p = tmp / "commands.csv"
        p.write_text("t_s,roll,pitch,yaw,altitude\n0,0,0,0,1\n1,0.1,-0.05,0.02,1.2\n5,0,0,0,1\n")
        c = dataclasses.replace(cfg.command, csv=str(p))
        return dataclasses.replace(cfg, command=c)

    sc = Scenario(seconds=2.0, edit_cfg=edit)
    fast, _ = both_ways(tmp_path, sc, monkeypatch)
    assert fast["fast"].taken == 0
    assert fast["summary"]["samples"] > 400


@pytest.mark.parametrize("trace_file", [True, False])
def test_trace_kept_across_blocks(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, trace_file: bool
) -> None:
    """The trace kept in memory (FlyApp's default), with and without a file: every block
    of BLOCK rows is a new array, which the path must write into."""
    sc = Scenario(seconds=5.0, keep_trace=True, trace_file=trace_file, output="attitude")
    fast, _ = both_ways(tmp_path, sc, monkeypatch)
    assert len(fast["trace_array"]) > 2 * BLOCK
    assert not np.isnan(fast["trace_array"][:, 0]).any()
    assert fast["fast"].taken > 0.8 * 250 * sc.seconds
    # heartbeats on the vehicle's clock: one a second, sent by the general path
    hb = [d for d, p in fast["sent"] if p is None and d[7] == 0 and d[6] == 191]
    assert len(hb) >= 5


def test_auto_output_rebuilds_before_the_flight(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """output = auto: identification rebuilds the design (session._build) after the path's
    arrays were taken at start-up."""
    sc = Scenario(seconds=2.0, output="auto", keep_trace=True)
    fast, _ = both_ways(tmp_path, sc, monkeypatch)
    assert fast["summary"]["output"] != "auto"
    assert fast["fast"].taken > 0.8 * 250 * sc.seconds


def test_failsafe_and_resume(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """1.5 s without telemetry and nothing sent meanwhile (loss_policy = stop): the
    vehicle fails safe out of OFFBOARD; the controller recovers it (failsafe_recovery =
    resume: level hover, OFFBOARD again, the reference models resynchronised) and the
    path flies on."""

    def edit(cfg: ExperimentConfig, tmp: Path) -> ExperimentConfig:
        o = dataclasses.replace(cfg.offboard, loss_policy="stop", failsafe_recovery="resume")
        return dataclasses.replace(cfg, offboard=o)

    def deliver(ctx: Ctx, frames: Frames) -> list[bytes]:
        s = ctx.app.session
        if _flying(ctx) and "lost_from" not in ctx.marks and s.flight_time() >= 1.0:
            ctx.marks["lost_from"] = ctx.ap.now
            ctx.marks["taken_before"] = ctx.app.fast.taken if ctx.app.fast else 0
        lf = ctx.marks.get("lost_from")
        if lf is not None and lf <= ctx.ap.now < lf + 1.5:
            return []
        return [d for d, _ in batch_frames([raw for _, raw in frames])]

    sc = Scenario(seconds=6.0, edit_cfg=edit, deliver=deliver)
    fast, _ = both_ways(tmp_path, sc, monkeypatch)
    kinds = _kinds(fast["summary"])
    assert "left_offboard" in kinds and "offboard_resumed" in kinds, kinds
    assert fast["summary"]["recoveries"] == 1
    before = fast["marks"]["taken_before"]
    assert before > 200 and fast["fast"].taken > before + 200


def test_interrupted_in_flight(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C in steady flight: the hand over (LAND), flown by the general path."""

    def each(ctx: Ctx) -> None:
        s = ctx.app.session
        if _flying(ctx) and s.flight_time() >= 1.5 and "at" not in ctx.marks:
            ctx.marks["at"] = ctx.app.fast.taken if ctx.app.fast else 0
            ctx.app.interrupt()

    sc = Scenario(seconds=4.0, each_period=each)
    fast, _ = both_ways(tmp_path, sc, monkeypatch)
    assert fast["summary"]["interrupted"]
    assert fast["marks"]["at"] > 200 and fast["fast"].taken == fast["marks"]["at"]


def test_zeros_trimmed_from_the_telemetry(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Rates of exactly 0 (and -0.0), a climb rate of 0: MAVLink 2 trims the payloads'
    trailing zeros, which the path must put back."""

    def edit(ctx: Ctx, msgs: list[Any]) -> list[Any]:
        if not _flying(ctx):
            return msgs
        k = ctx.marks["n"] = ctx.marks.get("n", 0) + 1
        out = []
        for m in msgs:
            if m.get_type() == "ATTITUDE" and k % 3 == 0:
                m = with_fields(m, yawspeed=0.0, pitchspeed=0.0 if k % 2 else -0.0)
            elif m.get_type() == "LOCAL_POSITION_NED" and k % 5 == 0:
                m = with_fields(m, vz=0.0, vy=0.0)
            out.append(m)
        return out

    sc = Scenario(seconds=2.5, edit_msgs=edit, output="rates")
    fast, _ = both_ways(tmp_path, sc, monkeypatch)
    trimmed = [f for _, f in _tlog_records(fast["tlog"]) if f[7] == 30 and f[1] < 28]
    assert len(trimmed) > 100  # ATTITUDEs with their trailing zeros trimmed
    assert fast["fast"].taken > 0.8 * 250 * sc.seconds


def _foreign_frames() -> list[bytes]:
    """Frames a router may mix into the vehicle's stream: a GCS's heartbeat and
    PARAM_REQUEST_READ, another vehicle's ATTITUDE, the vehicle's STATUSTEXT and
    COMMAND_ACK, a frame of the vehicle's camera (compid 100), a MAVLink 1 frame."""
    gcs = MavCodec(255, 190)
    other = MavCodec(2, 1)
    veh = MavCodec(1, 1)
    cam = MavCodec(1, 100)
    v1 = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    hb = gcs.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4)
    return [
        gcs.pack(hb),
        gcs.pack(gcs.mav.param_request_read_encode(1, 191, b"MRAC_SIGMA", -1)),
        other.pack(other.mav.attitude_encode(5000, 0.1, 0.1, 0.1, 0.0, 0.0, 0.0)),
        veh.pack(veh.mav.statustext_encode(6, b"hello")),
        veh.pack(veh.mav.command_ack_encode(M.MAV_CMD_REQUEST_MESSAGE, 0)),
        cam.pack(cam.mav.attitude_encode(5000, 0.2, 0.2, 0.2, 0.0, 0.0, 0.0)),
        cam.pack(cam.mav.system_time_encode(0, 5000)),
        bytes(mavlink.MAVLink_system_time_message(0, 5000).pack(v1)),
    ]


def test_random_datagram_mangling(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Seeded, per instant in flight: the frames split, shuffled, duplicated, held back,
    mixed with foreign frames, junk, a flipped byte, ATTITUDE dropped."""
    foreign = _foreign_frames()

    def deliver(ctx: Ctx, frames: Frames) -> list[bytes]:
        raws = [raw for _, raw in frames]
        if not _flying(ctx):
            return [d for d, _ in batch_frames(raws)]
        rng = ctx.marks.setdefault("rng", np.random.default_rng(11))
        op = int(rng.integers(0, 16))
        held: list[bytes] = ctx.marks.setdefault("held", [])
        out: list[bytes]
        if op == 0:
            out = raws[:]  # every frame its own datagram
        elif op == 1:
            order = rng.permutation(len(raws))
            out = [b"".join(raws[i] for i in order)]
        elif op == 2:
            out = [b"".join(raws)] * 2
        elif op == 3:
            held.append(b"".join(raws))
            out = []
        elif op == 4:
            f = foreign[int(rng.integers(0, len(foreign)))]
            at = int(rng.integers(0, len(raws) + 1))
            out = [b"".join(raws[:at] + [f] + raws[at:])]
        elif op == 5:
            out = [b"".join(raws) + b"\x00\x01junk"]
        elif op == 6:
            d = bytearray(b"".join(raws))
            d[int(rng.integers(0, len(d)))] ^= 0x10
            out = [bytes(d)]
        elif op == 7:
            keep = [raw for m, raw in frames if m.get_type() != "ATTITUDE"]
            out = [b"".join(keep)] if keep else []
        else:
            out = [d for d, _ in batch_frames(raws)]
        if op != 3 and held:
            out += held
            held.clear()
        ctx.marks["ops"] = ctx.marks.get("ops", 0) + (op < 8)
        return out

    sc = Scenario(seconds=4.0, deliver=deliver)
    fast, _ = both_ways(tmp_path, sc, monkeypatch)
    assert fast["marks"]["ops"] > 300
    rej = fast["summary"]["link"]["rejected"]
    assert rej.get("bad CRC", 0) > 0 and rej.get("junk bytes", 0) > 0
    assert fast["fast"].taken > 0.5 * 250 * sc.seconds


@pytest.mark.parametrize("variant", ["extended", "actuator_model", "angle_filter"])
def test_controller_variants_tuned_in_flight(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, variant: str
) -> None:
    """The extended law (its gains set by a GCS in flight), the actuator model identified
    in flight, the gyro-aided angle estimate: the path runs the same compiled step."""

    def edit(cfg: ExperimentConfig, tmp: Path) -> ExperimentConfig:
        m = cfg.mrac
        if variant == "extended":
            m = dataclasses.replace(m, structure=("extended", "paper", "extended"))
        elif variant == "actuator_model":
            act = dataclasses.replace(m.actuator, identify=(True, True, False))
            m = dataclasses.replace(m, actuator=act, structure=("extended", "extended", "paper"))
        else:
            m = dataclasses.replace(m, angle_filter_k=(20.0, 20.0, 10.0))
        return dataclasses.replace(cfg, mrac=m)

    def each(ctx: Ctx) -> None:
        if not (_flying(ctx) and ctx.app.session.flight_time() >= 1.0) or "set" in ctx.marks:
            return
        ctx.marks["set"] = ctx.app.fast.taken if ctx.app.fast else 0
        mav = ctx.gcs.mav
        hb = mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4)
        ctx.app._from_other(ctx.gcs.pack(hb), GCS)
        name = b"MRAC_XKV_R" if variant == "extended" else b"MRAC_GAMMA_P"
        ctx.app._from_other(ctx.gcs.pack(mav.param_set_encode(1, 191, name, 80.0, 9)), GCS)

    sc = Scenario(seconds=2.5, edit_cfg=edit, each_period=each)
    fast, _ = both_ways(tmp_path, sc, monkeypatch)
    assert "param" in _kinds(fast["summary"])
    assert 200 < fast["marks"]["set"] < fast["fast"].taken - 200
    if variant == "actuator_model":
        assert fast["summary"]["actuators"] is not None


class _FullDisk:
    """The tlog's file once its disk is full: every write() fails."""

    def __init__(self, fh: Any) -> None:
        self.fh = fh

    def write(self, data: bytes) -> int:
        raise OSError(28, "No space left on device")

    def close(self) -> None:
        self.fh.close()


def test_tlog_disk_full_in_flight(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The tlog's disk fills up 1 s into the flight (every write() raises OSError); a GCS
    listens to the diagnostics. The tlog ends with its error in the summary, nothing
    raises into the flight, the watchdog stays armed, and what goes to the vehicle and the
    GCS does not depend on the path."""

    def each(ctx: Ctx) -> None:
        app = ctx.app
        k = round(ctx.ap.now / ctx.ap.dt)
        if k % round(1.0 / ctx.ap.dt) == 0:
            hb = ctx.gcs.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4)
            _call(ctx, sc, app._from_other, ctx.gcs.pack(hb), GCS)
        if _flying(ctx):  # the watchdog: armed whenever a datagram is awaited
            ctx.marks.setdefault("unarmed", []).append(app._timer is None)
        if _flying(ctx) and app.session.flight_time() >= 1.0 and "full" not in ctx.marks:
            assert app.tlog is not None and app.tlog._fh is not None
            ctx.marks["full"] = app.fast.taken if app.fast else 0
            app.tlog.flush()
            app.tlog._fh = _FullDisk(app.tlog._fh)  # type: ignore[assignment]

    sc = Scenario(seconds=2.5, each_period=each, loop_catches=True)
    (tmp_path / "fast").mkdir()
    (tmp_path / "general").mkdir()
    fast = fly(tmp_path / "fast", sc, True, monkeypatch)
    general = fly(tmp_path / "general", sc, False, monkeypatch)
    assert "raised" not in fast["marks"] and "raised" not in general["marks"]
    for run in (fast, general):
        assert "No space left on device" in run["summary"]["tlog_error"]
    assert fast["fast"].taken > fast["marks"]["full"] + 200
    assert not any(general["marks"]["unarmed"])
    assert sum(fast["marks"]["unarmed"]) == 0, "periods in flight with no watchdog timer armed"
    to_gcs = [d for d, p in fast["sent"] if p == GCS]
    assert len(to_gcs) == len([d for d, p in general["sent"] if p == GCS])
    for k, (a, b) in enumerate(zip(fast["sent"], general["sent"], strict=False)):
        assert a == b, f"frame {k} differs: {a[0].hex()} to {a[1]} vs {b[0].hex()} to {b[1]}"
    assert len(fast["sent"]) == len(general["sent"])
