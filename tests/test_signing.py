"""MAVLink 2 signing: the hash is checked before the timestamp is recorded.

pymavlink 2.4.50's ``check_signature`` stores a frame's timestamp for its stream before it
compares the hash, so one forged frame carrying a huge timestamp makes every later genuine
frame look replayed. Our codec must not have that flaw (regression test), and the vehicle
must apply it over real sockets with ``--signing-key`` / ``--require-signing``."""

from __future__ import annotations

import hashlib
import struct
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from quadmrac_offboard.common.codec import MavCodec, Signing, signing_key
from tests.sim_process import SimProcess

KEY = signing_key("quadmrac test passphrase")


def forged(frame: bytes, timestamp: int) -> bytes:
    """``frame`` with its signature timestamp replaced and the hash left stale."""
    b = bytearray(frame)
    b[-12:-6] = struct.pack("<IH", timestamp & 0xFFFFFFFF, timestamp >> 32)
    return bytes(b)


def signed_sender(key: bytes = KEY) -> MavCodec:
    return MavCodec(255, 190, signing=Signing(key))


def test_signing_key_forms() -> None:
    assert signing_key("ab" * 32) == bytes([0xAB]) * 32
    assert signing_key("pass") != signing_key("pass2") and len(signing_key("pass")) == 32
    with pytest.raises(ValueError, match="--signing-key"):
        signing_key("  ")


def test_forged_huge_timestamp_does_not_lock_out_the_real_sender() -> None:
    tx = signed_sender()
    rx = MavCodec(1, 1, signing=Signing(KEY), require_signed=True)
    good1 = tx.pack(tx.mav.heartbeat_encode(6, 8, 0, 0, 4, 3))
    assert len(rx.feed(good1)) == 1
    # The attacker copies a frame and sets the timestamp to the largest 48-bit value.
    assert rx.feed(forged(good1, (1 << 48) - 1)) == []
    assert rx.rejects["bad signature"] == 1
    good2 = tx.pack(tx.mav.heartbeat_encode(6, 8, 0, 0, 4, 3))
    assert len(rx.feed(good2)) == 1, rx.rejects  # pymavlink 2.4.50 rejects this one
    # Replays and unsigned or wrongly keyed frames are still refused, each counted.
    assert rx.feed(good2) == [] and rx.rejects["replayed signature timestamp"] == 1
    plain = MavCodec(255, 190)
    assert rx.feed(plain.pack(plain.mav.heartbeat_encode(6, 8, 0, 0, 4, 3))) == []
    assert rx.rejects["unsigned frame"] == 1
    other = signed_sender(signing_key("another key"))
    assert rx.feed(other.pack(other.mav.heartbeat_encode(6, 8, 0, 0, 4, 3))) == []
    assert rx.rejects["bad signature"] == 2


def test_stale_new_stream_is_refused() -> None:
    tx = signed_sender()
    rx = MavCodec(1, 1, signing=Signing(KEY))
    old = Signing.now() - 10 * 60 * 100_000  # ten minutes behind: more than the 1 min window
    tx.mav.signing.timestamp = old
    frame = bytearray(tx.pack(tx.mav.heartbeat_encode(6, 8, 0, 0, 4, 3)))
    # pymavlink's packer moves a too-old timestamp up to now; rewrite and re-sign it.
    frame[-12:-6] = struct.pack("<IH", old & 0xFFFFFFFF, old >> 32)
    frame[-6:] = hashlib.sha256(KEY + bytes(frame[:-6])).digest()[:6]
    assert rx.feed(bytes(frame)) == [] and rx.rejects["stale signature timestamp"] == 1


@pytest.fixture
def signed_sim(tmp_path: Path) -> Iterator[SimProcess]:
    s = SimProcess(tmp_path, "--signing-key", "quadmrac test passphrase", "--require-signing")
    try:
        yield s
    finally:
        s.kill()


def ack(conn: Any, cmd: int, timeout: float = 2.0) -> Any:
    end = time.time() + timeout
    while time.time() < end:
        m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3)
        if m is not None and m.command == cmd:
            return m
    return None


def test_signed_vehicle_over_udp(signed_sim: SimProcess) -> None:
    conn: Any = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{signed_sim.client_port}", source_system=255, source_component=190
    )
    try:
        # mavutil swaps in its MAVLink 2 parser on the first v2 frame, dropping any signing
        # set up before it: so the key goes in after the first heartbeat.
        assert conn.wait_heartbeat(timeout=30) is not None
        conn.setup_signing(KEY, sign_outgoing=True)
        hb = conn.wait_heartbeat(timeout=5)
        assert hb is not None and hb.get_signed(), "the vehicle's heartbeats are signed"
        assert conn.mav.signing.badsig_count == 0
        # Unsigned: dropped and counted, no ACK.
        plain = MavCodec(255, 190)
        raw = plain.pack(plain.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        conn.port.sendto(raw, ("127.0.0.1", signed_sim.port))
        assert ack(conn, 400, 1.0) is None
        # A forged frame with a huge timestamp, then the genuine sender: still obeyed.
        mine = signed_sender()
        good = mine.pack(mine.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        conn.port.sendto(forged(good, (1 << 48) - 1), ("127.0.0.1", signed_sim.port))
        assert ack(conn, 400, 1.0) is None
        conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        m = ack(conn, 400)
        assert m is not None and m.result == 0
    finally:
        conn.close()
    rep = signed_sim.stop()
    assert rep["rejected"].get("unsigned frame", 0) >= 1
    assert rep["rejected"].get("bad signature", 0) == 1
    assert [e["kind"] for e in rep["events"]] == ["armed"]


@pytest.mark.slow
def test_a_ten_minute_signed_flight_with_the_controller_started_late(tmp_path: Path) -> None:
    """Signing that lasts: the vehicle up for 75 s (wall) before the controller starts, then
    a 10-minute flight (simulated, in lockstep: about a minute of wall time), both sides
    signing with the wall clock and refusing anything unsigned; the key from a file for the
    vehicle and from QUADMRAC_SIGNING_KEY for the controller. A signing clock that lagged
    the wall (the old vehicle's: 0.99 s per second) fails the late start; one that followed
    simulated time runs 9 minutes into the future by the end: both are refused."""
    import json
    import os
    import subprocess
    import sys

    key_file = tmp_path / "key"
    key_file.write_text("quadmrac test passphrase\n")
    sim = SimProcess(
        tmp_path,
        "--clock",
        "lockstep",
        "--signing-key-file",
        str(key_file),
        "--require-signing",
        "--gcs",
        "none",
    )
    try:
        time.sleep(75.0)
        env = {**os.environ, "QUADMRAC_SIGNING_KEY": "quadmrac test passphrase"}
        fly = subprocess.run(
            [sys.executable, "-m", "quadmrac_offboard.cli", "fly", "--require-signing"]
            + ["--connect", f"udpin:127.0.0.1:{sim.client_port}", "--duration", "600"]
            + ["--summary", str(tmp_path / "s.json"), "-q"],
            capture_output=True,
            text=True,
            env=env,
            timeout=900,
        )
    finally:
        rep = sim.stop()
    assert fly.returncode == 0, fly.stderr
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["error"] is None and s["duration_s"] >= 599.0
    signing = ("signature", "unsigned")
    assert not [k for k in s["link"]["rejected"] if any(w in k for w in signing)], s["link"]
    assert not [k for k in rep["rejected"] if any(w in k for w in signing)], rep["rejected"]
    assert "key" not in fly.stderr.lower() or "passphrase" not in fly.stderr
