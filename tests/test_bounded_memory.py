"""A flight's memory does not grow with its length: the trace streams to disk in blocks
and the latency is a fixed histogram."""

from __future__ import annotations

import resource
from pathlib import Path

import numpy as np
import pytest

from quadmrac_offboard.common.codec import MavCodec
from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.offboard.latency import BIN_S, LatencyHistogram
from quadmrac_offboard.offboard.session import WANTED_MSGIDS, FlightSession, Phase
from quadmrac_offboard.results import TraceWriter, read_trace_csv
from sim_bridge.autopilot import Autopilot
from sim_bridge.plant_backend import PaperPlant, steps_of
from sim_bridge.server import batch_frames, warm_up


def test_latency_histogram_matches_the_percentiles() -> None:
    rng = np.random.default_rng(3)
    x = rng.lognormal(np.log(80e-6), 0.6, 50_000)
    h = LatencyHistogram()
    for v in x:
        h.add(float(v))
    for q in (50, 99):
        assert abs(h.percentile_us(q) - np.percentile(x, q) * 1e6) <= 1.0 + BIN_S * 1e6
    assert h.n == len(x) and h.max_s == x.max()
    assert LatencyHistogram().percentile_us(99) == 0.0


def max_rss_kb() -> int:
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


@pytest.mark.slow
def test_a_ten_minute_flight_holds_its_memory(tmp_path: Path) -> None:
    """The session and the vehicle on a virtual clock (no sockets: ~7x real time), the
    trace to a TraceWriter as `fly --trace` does. A trace kept in memory would be
    150 000 rows of the schema (tens of MB); the process's peak may not grow by 8 MB
    between minute 1 and minute 10."""
    cfg = load_config(bundled_config_path("px4.toml"))
    duration = 600.0
    plant = PaperPlant(cfg)
    warm_up(plant)
    ap = Autopilot(cfg, plant)
    s = FlightSession(cfg, duration)
    writer = TraceWriter(tmp_path / "trace.csv")
    s.trace_to(writer, keep=False)
    vc = MavCodec(cfg.vehicle.sysid, cfg.vehicle.compid)
    cc = MavCodec(cfg.offboard.sysid, cfg.offboard.compid)
    tick = steps_of(0.001, ap.dt)
    up: list[bytes] = []
    rss: dict[int, int] = {}
    k = 0
    while s.phase not in (Phase.DONE, Phase.FAILED) and ap.now < duration + 60:
        for d in up:
            for f in vc.feed(d):
                ap.handle(f)
        ap.advance(tick)
        msgs, ap.outbox = ap.outbox, []
        replies = []
        for d, _ in batch_frames([vc.pack(m) for m in msgs]):
            for f in cc.feed(d, WANTED_MSGIDS):
                replies += s.on_frame(f, ap.now)
        k += 1
        if k % 2 == 0:
            replies += s.on_timer(ap.now)
        s.gcs.outbox.clear()
        up = [d for d, _ in batch_frames([cc.pack(m) for m in replies])]
        if s.t0 is not None:
            for mark in (60, 590):
                if mark not in rss and s.flight_time() >= mark:
                    rss[mark] = max_rss_kb()
    writer.close()
    assert s.phase == Phase.DONE, s.summary()["error"]
    assert not s.trace  # nothing kept
    rows = read_trace_csv(tmp_path / "trace.csv")["t_s"]
    assert writer.rows == len(rows) > 140_000
    assert rss[590] - rss[60] < 8_000, rss
