"""tlog reading as real files come (damage counted, never raised), `quadmrac replay`
through the controller's step function, and `--stream` re-sending a recorded vehicle."""

from __future__ import annotations

import hashlib
import json
import socket
import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20.common import MAVLink_attitude_message

from quadmrac_offboard.cli import main
from quadmrac_offboard.common.codec import MavCodec, frame_crc
from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.common.errors import QuadmracError
from quadmrac_offboard.common.links import parse_link
from quadmrac_offboard.control.trace import core_finite
from quadmrac_offboard.logs.tlog_reader import messages, read_tlog
from quadmrac_offboard.logs.tlog_scan import SC_SYSID, SC_T_US
from quadmrac_offboard.replay import COLUMNS, replay_records, stream
from quadmrac_offboard.results import read_trace_csv as read_trace

T0 = 1_765_000_000_000_000  # a 2025 timestamp (µs)


def read_attitude(path: Path, sysid: int = 1) -> np.ndarray:
    """(t_us, time_boot_ms, roll, pitch, yaw) of a system's ATTITUDE, decoded one frame at
    a time by the flight's codec and, checked against it, all at once by Records.fields."""
    buf, recs, _ = read_tlog(path)
    rows = [
        (r.t_us, m.time_boot_ms, m.roll, m.pitch, m.yaw)
        for r, m in messages(buf, recs, frozenset({30}))
        if r.sysid == sysid
    ]
    one = np.array(rows, dtype=float)
    head, att = recs.fields(buf, MAVLink_attitude_message)
    mine = head[:, SC_SYSID] == sysid
    table = np.column_stack(
        [head[mine, SC_T_US]] + [att[k][mine] for k in ("time_boot_ms", "roll", "pitch", "yaw")]
    ).astype(float)
    assert np.array_equal(one.reshape(-1, 5), table.reshape(-1, 5))
    return one


def rec(frame: bytes, t_us: int) -> bytes:
    return struct.pack(">Q", t_us) + frame


def att(c: MavCodec, ms: int, roll: float = 0.01) -> bytes:
    return c.pack(c.mav.attitude_encode(ms, roll, -0.02, 0.5, 0.0, 0.0, 0.0))


def test_reader_survives_what_real_files_contain(tmp_path: Path) -> None:
    v, other, gcs = MavCodec(1, 1), MavCodec(7, 1), MavCodec(255, 190)
    hb = v.pack(v.mav.heartbeat_encode(2, 12, 81, 0, 3, 3))
    bad_crc = bytearray(att(v, 30))
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(att(v, 40))  # a well-formed frame whose id this dialect lacks
    unknown[7:10] = bytes((0x01, 0xFF, 0x00))
    signed = bytearray(att(v, 50))
    signed[2] |= 1  # the flag is under the CRC: recompute it
    mlen = signed[1]
    signed[10 + mlen : 12 + mlen] = struct.pack("<H", frame_crc(signed, 10, mlen, 30))
    signed += bytes(13)  # signature block (no key: passed on, counted as unverified)
    v1 = bytes([0xFE, 9, 0, 1, 1, 0]) + struct.pack("<IBBBBB", 0, 2, 12, 81, 3, 3)
    v1 += struct.pack("<H", frame_crc(v1 + b"\0\0", 6, 9, 0))
    data = b"".join(
        [
            rec(hb, T0),
            rec(att(v, 10), T0 + 4000),
            b"\x13\x37junk",  # junk between records
            rec(att(v, 20), T0 + 8000),
            bytes(64),  # a zero-filled gap
            rec(bytes(bad_crc), T0 + 12000),
            rec(bytes(unknown), T0 + 16000),
            rec(bytes(signed), T0 + 20000),
            rec(att(other, 5), T0 + 21000),  # another system
            rec(gcs.pack(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4, 3)), T0 + 22000),
            rec(v1, T0 + 23000),  # a MAVLink 1 heartbeat
            rec(att(v, 60) + att(v, 64), T0 - 5_000_000),  # clock jumped back; 2 frames, 1 record
            rec(att(v, 70), T0 + 30000)[:-7],  # torn last record
        ]
    )
    path = tmp_path / "hostile.tlog"
    path.write_bytes(data)
    _, recs, rep = read_tlog(path)
    ids = [(r.sysid, r.msgid) for r in recs]
    assert ids == [(1, 0), (1, 30), (1, 30), (1, 30), (7, 30), (255, 0), (1, 0), (1, 30), (1, 30)]
    assert rep.skipped == {
        "junk between records": 1,
        "zero-filled gap": 1,
        "bad CRC": 1,
        "unknown message id 65281": 1,
        "truncated record at end": 1,
    }
    assert rep.time_backwards == 1 and rep.signed_unverified == 1 and rep.shared_timestamp == 1
    a = read_attitude(path)
    assert list(a[:, 1]) == [10, 20, 50, 60, 64]  # system 1 only; damaged ones left out


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("flight")
    assert main(["demo", "--out", str(out), "--duration", "6", "--quiet", "--no-compare"]) == 0
    return out


def test_lockstep_tlogs_carry_the_simulated_clock(flight: Path) -> None:
    """The demo flies in lockstep, many times faster than real time: both tlogs' record
    stamps span the vehicle's time (what QGroundControl and pymavlink's tools show), the
    wall time is in the vehicle's report."""
    for name in ("vehicle.tlog", "controller.tlog"):
        a = read_attitude(flight / name)
        stamps = (a[:, 0] - a[0, 0]) / 1e6
        boot = (a[:, 1] - a[0, 1]) / 1e3
        assert np.all(np.diff(stamps) >= 0), name
        assert np.max(np.abs(stamps - boot)) < 0.01, name  # the controller's lags by < 10 ms
    rep = json.loads((flight / "vehicle_report.json").read_text())
    assert rep["tlog"]["stamps"] == "wall clock at start + simulated time since boot"
    assert rep["tlog"]["stamp_span_s"] == pytest.approx(rep["sim_time_s"], abs=0.01)
    assert rep["tlog"]["wall_s"] > 0  # the wall time beside (lockstep speed varies with load)


def test_the_fullest_dialect_agrees_with_common() -> None:
    from pymavlink.dialects.v20 import common

    from quadmrac_offboard.logs.tlog_reader import CRC_EXTRA

    assert all(CRC_EXTRA[m] == c.crc_extra for m, c in common.mavlink_map.items())
    assert len(CRC_EXTRA) > len(common.mavlink_map) + 100  # ardupilotmega and the others


def test_reader_agrees_with_pymavlink(flight: Path) -> None:
    ours = read_attitude(flight / "vehicle.tlog")
    _, _, rep = read_tlog(flight / "vehicle.tlog")
    log = mavutil.mavlink_connection(str(flight / "vehicle.tlog"))
    theirs = []
    while (m := log.recv_match(type="ATTITUDE")) is not None:
        theirs.append((m.time_boot_ms, m.roll, m.pitch, m.yaw))
    assert not rep.skipped and len(ours) == len(theirs) > 1500
    assert np.array_equal(ours[:, 1:5], np.array(theirs))


def test_replay_of_our_flight_reproduces_its_commands(flight: Path, tmp_path: Path) -> None:
    """The vehicle's tlog holds the telemetry the controller flew on; replayed through the
    same step function with the same command profile, the MRAC must command what it did.
    The only differences: the controller averaged the pre-arm attitude over the samples it
    received in its pre-stream phases, replay over those since the first setpoint in the
    log, and the reference-model start differs by a few mrad; the bound is 1 % of the peak
    command (measured: 0.06 %)."""
    out = tmp_path / "r"
    rc = main(
        ["replay", str(flight / "vehicle.tlog"), "--out", str(out), "--reference", "config"]
        + ["--quiet"]
    )
    assert rc == 0
    got = read_trace(out / "replay.csv")
    flown = read_trace(flight / "trace.csv")
    n = len(flown["t_s"])
    assert len(got["t_s"]) >= n
    assert np.allclose(got["t_s"][:n], flown["t_s"], atol=1e-9)
    for k in ("u_tx", "u_ty", "u_tz"):
        peak = np.max(np.abs(flown[k]))
        assert np.max(np.abs(got[k][:n] - flown[k])) < 0.01 * peak, k
    # The recorded setpoints (the controller's SET_ACTUATOR_CONTROL_TARGET) sit beside.
    assert np.isfinite(got["rec_act_0"][10:]).all()
    s = json.loads((out / "replay_summary.json").read_text())
    assert s["vehicle"] == {"sysid": 1, "compid": 1} and s["attitude_rate_hz"] == 250.0
    for f in ("replay_attitude.png", "replay_commands.png", "replay_theta_hat.png"):
        assert (out / f).stat().st_size > 0


def test_low_rate_log_is_sub_stepped_and_reboot_resets(flight: Path, tmp_path: Path) -> None:
    """A 4 Hz telemetry-radio log (every 62nd ATTITUDE kept), then the same flight again
    with time_boot_ms starting over (a reboot)."""
    buf, recs, _ = read_tlog(flight / "vehicle.tlog")
    keep = []
    k = 0
    for r in recs:
        if r.msgid == 30:
            k += 1
            if k % 62:
                continue
        keep.append(rec(buf[r.start : r.end], r.t_us))
    low = tmp_path / "low.tlog"
    low.write_bytes(b"".join(keep) * 2)
    cfg = load_config(bundled_config_path("demo.toml"))
    b2, r2, rep2 = read_tlog(low)
    res = replay_records(cfg, b2, r2, rep2)
    s = res.summary
    assert 3.5 < s["attitude_rate_hz"] < 4.5 and s["reboots"] == 1
    assert len(s["sessions"]) == 2 and np.all(np.diff(res.rows[:, 0]) > 0)  # never back
    assert any("indicative only" in w for w in s["warnings"])
    a = np.array(res.rows)
    col = {name: i for i, name in enumerate(COLUMNS)}
    assert a[:, col["substeps"]].max() >= 60  # 250 ms cut into 4 ms steps
    assert core_finite(a)  # the rec_* columns are NaN until a setpoint is seen
    theta = a[:, col["theta_hat_roll"] : col["theta_hat_yaw"] + 1]
    # Θ̂ does not diverge: the sub-steps keep explicit Euler stable. Within a 250 ms hold
    # one sample's regressor is integrated 62 times, so Θ̂ may swing far (17 on yaw in the
    # landing's samples) before the leakage pulls it back; each session ends near the ideal
    # (10 is 200x the ideal |Θ| = 0.05).
    assert np.all(np.isfinite(theta))
    ends = [len(a) // 2 - 1, len(a) - 1]  # the log twice over: each copy's last sample
    assert np.max(np.abs(theta[ends])) < 10.0
    assert np.max(np.abs(theta)) < 1e3


def test_log_without_attitude_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    c = MavCodec(1, 1)
    p = tmp_path / "hb.tlog"
    p.write_bytes(rec(c.pack(c.mav.heartbeat_encode(2, 12, 81, 0, 3, 3)), T0))
    assert main(["replay", str(p), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "no ATTITUDE" in capsys.readouterr().err


def test_stream_resends_the_vehicle_with_its_timing(flight: Path) -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    # The listener shares this process's GIL with the sender: a deep buffer, so a slow
    # turn of the listener thread drops nothing (~3000 frames/s at x10).
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    got: list[tuple[float, bytes]] = []

    def listen() -> None:
        try:
            while True:
                d = rx.recv(65535)
                got.append((time.perf_counter(), d))
        except OSError:
            pass

    th = threading.Thread(target=listen, daemon=True)
    th.start()
    doc = stream(str(flight / "vehicle.tlog"), rx.getsockname(), 10.0, None, True)
    time.sleep(0.3)
    rx.close()
    th.join(timeout=5)
    buf, recs, _ = read_tlog(flight / "vehicle.tlog")
    mine = [buf[r.start : r.end] for r in recs if r.sysid == 1 and r.compid == 1]
    assert [d for _, d in got] == mine  # every frame of the vehicle, in order
    # Timing: the log spans ~10 s; at x10 that is ~1 s of wall time (the lower bound is
    # the schedule itself; the upper allows 1.5 s of scheduling delay on a loaded machine).
    span = doc["log_span_s"] / 10
    assert 0.95 * span < doc["wall_s"] < span + 1.5
    assert (
        hashlib.sha256(b"".join(mine)).digest()
        == hashlib.sha256(b"".join(d for _, d in got)).digest()
    )


def _frames_in(data: bytes) -> list[bytes]:
    """The whole MAVLink 2 frames of a byte stream, in order (a cut frame at the end of a
    connection is left out)."""
    out, i = [], 0
    while i + 12 <= len(data):
        assert data[i] == 0xFD, f"not a frame start at byte {i}"
        n = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        if i + n > len(data):
            break
        out.append(data[i : i + n])
        i += n
    return out


def test_stream_over_tcp_rides_out_its_peer_restarting(
    flight: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """A TCP peer (a ground station) that goes away mid-stream and comes back on the same
    port: the stream reconnects, drops and counts what fell due while it was down, and
    ends normally; what arrives is the vehicle's frames, in order."""
    buf, recs, _ = read_tlog(flight / "vehicle.tlog")
    mine = [buf[r.start : r.end] for r in recs if r.sysid == 1 and r.compid == 1]
    srv = socket.create_server(("127.0.0.1", 0))
    port = srv.getsockname()[1]
    got: list[bytes] = [b"", b""]

    def peer() -> None:
        nonlocal srv
        c, _ = srv.accept()
        while len(got[0]) < 20_000:  # the first ~600 frames, then the peer quits
            got[0] += c.recv(65536)
        c.close()
        srv.close()
        time.sleep(0.4)  # down: connections refused
        srv = socket.create_server(("127.0.0.1", port))
        c, _ = srv.accept()
        c.settimeout(3.0)
        try:
            while d := c.recv(65536):
                got[1] += d
        except OSError:
            pass
        c.close()
        srv.close()

    th = threading.Thread(target=peer, daemon=True)
    th.start()
    spec = parse_link(f"tcp:127.0.0.1:{port}", "--connect")
    with caplog.at_level("WARNING", logger="quadmrac.replay"):
        doc = stream(str(flight / "vehicle.tlog"), spec, 5.0, None, True)
    th.join(timeout=10)
    assert doc["reconnects"] == 1
    assert doc["frames_dropped_offline"] > 0  # 0.4 s down at x5: about 2 s of log
    assert doc["frames_sent"] + doc["frames_dropped_offline"] == len(mine)
    arrived = _frames_in(got[0]) + _frames_in(got[1])
    it = iter(mine)
    assert all(f in it for f in arrived)  # an in-order subsequence of the vehicle's frames
    # all that was written arrived, but for what the first peer left unread when it quit
    assert len(_frames_in(got[1])) > 0
    assert doc["frames_sent"] - len(arrived) < 200
    assert any("link lost" in r.message for r in caplog.records)
    assert any("reconnected" in r.message for r in caplog.records)


def test_stream_to_nobody_is_one_line(flight: Path) -> None:
    free = socket.socket()
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()  # nothing listens there
    spec = parse_link(f"tcp:127.0.0.1:{port}", "--connect")
    with pytest.raises(QuadmracError, match=rf"--connect tcp:127.0.0.1:{port}: .*refused"):
        stream(str(flight / "vehicle.tlog"), spec, 5.0, None, True)


def test_mavlogdump_reads_our_tlogs(flight: Path) -> None:
    """pymavlink's mavlogdump.py (what MAVProxy users dump logs with) reads both tlogs."""
    import shutil
    import subprocess
    import sys

    tool = shutil.which("mavlogdump.py") or str(Path(sys.executable).parent / "mavlogdump.py")
    for name in ("vehicle.tlog", "controller.tlog"):
        out = subprocess.run(
            [sys.executable, tool, "--types", "ATTITUDE", str(flight / name)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert out.returncode == 0, out.stderr
        n = sum(1 for line in out.stdout.splitlines() if "ATTITUDE" in line)
        ours = read_attitude(flight / name)
        assert n == len(ours) > 1000, (name, n, len(ours))


def test_trace_csv_text_is_nine_significant_digits(tmp_path: Path) -> None:
    """write_trace_csv's one format per row writes what f"{v:.9g}" per value wrote."""
    import csv

    from quadmrac_offboard.results import write_trace_csv

    rng = np.random.default_rng(5)
    rows = rng.normal(0, 1e3, (50, 6)) * 10.0 ** rng.integers(-9, 9, (50, 6))
    rows[0] = [np.nan, np.inf, -np.inf, -0.0, 0.0, 123456789.5]
    cols = [f"c{i}" for i in range(6)]
    write_trace_csv(tmp_path / "new.csv", rows, cols)
    with (tmp_path / "old.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for row in rows:
            w.writerow([f"{v:.9g}" for v in row])
    assert (tmp_path / "new.csv").read_bytes() == (tmp_path / "old.csv").read_bytes()
