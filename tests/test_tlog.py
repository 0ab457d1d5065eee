"""tlog writing: one record per frame even when a datagram carries several, and pymavlink
reads the file back (junk between frames is left out: it would desynchronise readers)."""

from __future__ import annotations

from pathlib import Path

import pytest
from pymavlink import mavutil

from quadmrac_offboard.common.codec import MavCodec
from quadmrac_offboard.common.tlog import TlogWriter


def test_multi_frame_datagram_becomes_one_record_per_frame(tmp_path: Path) -> None:
    c = MavCodec(1, 1)
    frames = [
        c.pack(c.mav.heartbeat_encode(2, 12, 81, 0, 3, 3)),
        c.pack(c.mav.attitude_encode(10, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)),
        c.pack(c.mav.local_position_ned_encode(10, 0, 0, -1.0, 0, 0, 0)),
    ]
    junk = b"\x01\x02\x03"
    data = frames[0] + junk + frames[1] + frames[2] + frames[0][:5]  # junk and a torn tail
    path = tmp_path / "t.tlog"
    with TlogWriter(path) as w:
        w.write_datagram(data, t_us=1_700_000_000_000_000)
    raw = path.read_bytes()
    assert len(raw) == sum(len(f) for f in frames) + 8 * 3  # the 3 frames, 3 records
    log = mavutil.mavlink_connection(str(path))
    got = []
    while (m := log.recv_match()) is not None:
        got.append(m.get_type())
    assert got == ["HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED"]


def test_anchored_clock_stamps_on_another_clock_and_never_back() -> None:
    """A lockstep run's stamps: wall time at the first reading plus the simulated clock;
    unknown clock: the wall clock; a restart (reboot) goes on from the last stamp."""
    from quadmrac_offboard.common.tlog import AnchoredClock, wall_us

    sim: list[float | None] = [None]
    clock = AnchoredClock(lambda: sim[0], "simulated time")
    before = wall_us()
    assert before <= clock() <= wall_us()  # not known yet: the wall clock
    sim[0] = 0.0
    start = clock()
    sim[0] = 55.0  # 55 simulated seconds, no wall time at all
    assert clock() - start == 55_000_000
    sim[0] = 0.5  # the clock restarted
    assert clock() == start + 55_000_000
    sim[0] = 1.5
    assert clock() == start + 56_000_000


def test_writer_with_a_clock_and_its_description(tmp_path: Path) -> None:
    from quadmrac_offboard.common.tlog import AnchoredClock

    c = MavCodec(1, 1)
    t = [0.0]
    path = tmp_path / "s.tlog"
    with TlogWriter(path, AnchoredClock(lambda: t[0], "simulated time")) as w:
        for k in range(11):
            t[0] = k * 0.5
            w.write(c.pack(c.mav.attitude_encode(k * 500, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)))
    d = w.describe()
    assert d["records"] == 11 and d["stamp_span_s"] == 5.0 and d["wall_s"] < 1.0
    assert d["stamps"] == "wall clock at start + simulated time"
    log = mavutil.mavlink_connection(str(path))
    stamps = []
    while (m := log.recv_match(type="ATTITUDE")) is not None:
        stamps.append(m._timestamp)
    assert stamps[-1] - stamps[0] == pytest.approx(5.0, abs=1e-6)  # what pymavlink shows


def test_records_reach_the_os_within_the_flush_interval(tmp_path: Path) -> None:
    """Blocks, not a write() per record: a record waits at most FLUSH_S (checked at the
    next record), and close() hands over the rest."""
    import time

    from quadmrac_offboard.common.tlog import FLUSH_S, TlogWriter

    p = tmp_path / "t.tlog"
    w = TlogWriter(p, clock=lambda: 1_000_000)
    frame = bytes.fromhex("fd0900000001010000000000000000000403031234")
    w.write(frame)
    assert p.stat().st_size == 0  # waiting in the block
    time.sleep(FLUSH_S * 1.5)
    w.write(frame)  # past the interval: both go out
    assert p.stat().st_size == 2 * (8 + len(frame))
    w.write(frame)
    w.close()
    assert p.stat().st_size == 3 * (8 + len(frame))
    assert w.records == 3
