"""tlog writing: one record per frame even when a datagram carries several, and pymavlink
reads the file back (junk between frames is left out: it would desynchronise readers)."""

from __future__ import annotations

from pathlib import Path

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
