"""Structure-aware fuzzing: frames with valid CRCs and random fields (every message of the
dialect, NaN, Inf, boundaries, truncated payloads), fed to the codec, the tlog reader and
both state machines (the controller's session and the vehicle's autopilot). Nothing may
raise, and nothing out of range may go on the wire. The default run tries a few hundred
cases per target (hypothesis); the slow run draws 255 000 cases in all from a seeded generator."""

from __future__ import annotations

import math
import re
import struct
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common.codec import MavCodec, x25
from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.logs.tlog_reader import read_tlog
from quadmrac_offboard.offboard.session import FlightSession
from sim_bridge.autopilot import Autopilot
from sim_bridge.plant_backend import PaperPlant

CLASSES = sorted(mavlink.mavlink_map.values(), key=lambda c: c.id)
READ_BY_SESSION = [
    mavlink.mavlink_map[i]
    for i in (0, 20, 21, 23, 30, 32, 77, 148, 253)  # what the session decodes
]
SPECIAL = [0.0, -0.0, math.nan, math.inf, -math.inf, 1e38, -1e38, 1e-45, 3.4e38]
FAST = settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))


def frame(cls: Any, payload: bytes, sysid: int, compid: int, seq: int = 0) -> bytes:
    """A MAVLink 2 frame of ``cls`` around ``payload`` with a valid CRC."""
    payload = payload[: cls.unpacker.size] or b"\0"
    head = struct.pack(
        "<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq, sysid, compid, cls.id & 0xFFFF, cls.id >> 16
    )
    crc = x25(bytes((cls.crc_extra,)), x25(head[1:] + payload))
    return head + payload + struct.pack("<H", crc)


@st.composite
def payloads(draw: st.DrawFn, cls: Any) -> bytes:
    """Random bytes, or the fields packed with extreme values (NaN, Inf, limits)."""
    size = cls.unpacker.size
    if draw(st.booleans()):
        return draw(st.binary(min_size=0, max_size=size))
    fmt = cls.unpacker.format
    parts = re.findall(r"(\d*)([a-zA-Z])", fmt[1:])
    vals: list[Any] = []
    for count, code in parts:
        n = int(count) if count else 1
        if code == "s":
            vals.append(draw(st.binary(min_size=0, max_size=n)))
            continue
        for _ in range(n):
            if code in "fd":
                vals.append(draw(st.sampled_from(SPECIAL) | st.floats(width=32)))
            else:
                bits = struct.calcsize(code) * 8
                lo, hi = (
                    (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
                    if code.islower()
                    else (0, 2**bits - 1)
                )
                vals.append(draw(st.sampled_from([lo, hi, 0, 1]) | st.integers(lo, hi)))
    return bytes(struct.pack(fmt, *vals))


@st.composite
def frames(draw: st.DrawFn, classes: list[Any], ids: tuple[int, int] | None = None) -> bytes:
    cls = draw(st.sampled_from(classes))
    sysid, compid = (
        ids if ids is not None else (draw(st.integers(0, 255)), draw(st.integers(0, 255)))
    )
    return frame(cls, draw(payloads(cls)), sysid, compid, draw(st.integers(0, 255)))


def _codec_case(data: list[bytes], cut: int) -> None:
    c = MavCodec(255, 190)
    blob = b"".join(data)
    for chunk in (blob, blob[:cut], blob[cut:]):
        for f in c.feed(chunk):
            assert f.msg is not None


@FAST
@given(st.lists(frames(CLASSES), min_size=1, max_size=8), st.integers(0, 400))
def test_codec_takes_anything(data: list[bytes], cut: int) -> None:
    _codec_case(data, cut)


def _tlog_case(tmp: Any, data: list[bytes], junk: bytes) -> None:
    recs = b"".join(
        struct.pack(">Q", 1_765_000_000_000_000 + 1000 * i) + d for i, d in enumerate(data)
    )
    p = tmp / "f.tlog"
    p.write_bytes(recs[: len(recs) // 2] + junk + recs[len(recs) // 2 :])
    buf, records, _ = read_tlog(p)
    for r in records:
        assert 0 <= r.start < r.end <= len(buf)


@FAST
@given(st.lists(frames(CLASSES), min_size=1, max_size=6), st.binary(max_size=64))
def test_tlog_reader_takes_anything(tmp_path_factory: Any, data: list[bytes], junk: bytes) -> None:
    _tlog_case(tmp_path_factory.mktemp("t"), data, junk)


_CFG = load_config(bundled_config_path("demo.toml"))


def _session_case(data: list[bytes], walls: list[float]) -> None:
    """A fresh session each case (the compiled kernels are loaded once per process)."""
    s = FlightSession(_CFG, 2.0)
    c = MavCodec(255, 190)
    out: list[Any] = []
    for d, w in zip(data, walls, strict=False):
        for f in c.feed(d):
            out += s.on_frame(f, w)
        out += s.on_timer(w)
    for m in out:
        t = m.get_type()
        if t == "SET_ACTUATOR_CONTROL_TARGET":
            assert all(math.isfinite(v) for v in m.controls)
            assert all(-1 <= v <= 1 for v in m.controls[:3]) and 0 <= m.controls[3] <= 1
        elif t == "SET_ATTITUDE_TARGET":
            vals = [*m.q, m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust]
            assert all(math.isfinite(v) for v in vals) and 0 <= m.thrust <= 1
    s.summary()


@FAST
@given(
    st.lists(frames(READ_BY_SESSION, (1, 1)) | frames(READ_BY_SESSION), min_size=1, max_size=40),
    st.lists(st.floats(0, 100), min_size=40, max_size=40).map(sorted),
)
def test_the_session_takes_anything(data: list[bytes], walls: list[float]) -> None:
    _session_case(data, walls)


_AP: list[Autopilot] = []


def _autopilot_case(data: list[bytes]) -> None:
    if not _AP:
        _AP.append(Autopilot(_CFG, PaperPlant(_CFG)))
    ap = _AP[0]
    c = MavCodec(1, 1)
    for d in data:
        for f in c.feed(d):
            ap.handle(f)
    ap.advance(4)
    ap.outbox.clear()
    crashed = {k: v for k, v in ap.rejects.items() if k.startswith("error handling")}
    assert not crashed, crashed


@FAST
@given(st.lists(frames(CLASSES, (255, 190)), min_size=1, max_size=10))
def test_the_vehicle_takes_anything(data: list[bytes]) -> None:
    _autopilot_case(data)


# ------------------------------------------------------------------ the long run
# Hypothesis costs ~15 ms a case; the long run draws the same kinds of frames from a
# seeded numpy generator instead, so 100 000 cases per target fit in minutes.
LONG_CASES = 100_000


def _np_payload(rng: np.random.Generator, cls: Any) -> bytes:
    size = cls.unpacker.size
    if rng.random() < 0.5:
        return rng.bytes(int(rng.integers(0, size + 1)))
    vals: list[Any] = []
    for count, code in re.findall(r"(\d*)([a-zA-Z])", cls.unpacker.format[1:]):
        n = int(count) if count else 1
        if code == "s":
            vals.append(rng.bytes(int(rng.integers(0, n + 1))))
            continue
        for _ in range(n):
            if code in "fd":
                vals.append(
                    SPECIAL[int(rng.integers(len(SPECIAL)))]
                    if rng.random() < 0.5
                    else float(np.float32(rng.standard_normal() * 10.0 ** rng.integers(-3, 6)))
                )
            else:
                bits = struct.calcsize(code) * 8
                lo, hi = (
                    (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
                    if code.islower()
                    else (0, 2**bits - 1)
                )
                r = rng.random()
                vals.append(
                    (lo, hi, 0, 1)[int(rng.integers(4))]
                    if r < 0.5
                    else int(rng.integers(lo, hi, endpoint=True, dtype=np.int64))
                    if bits < 64
                    else int(rng.integers(0, 2**62)) * (1 if code.isupper() else -1)
                )
    return bytes(struct.pack(cls.unpacker.format, *vals))


def _np_frames(
    rng: np.random.Generator, classes: list[Any], n: int, ids: tuple[int, int] | None = None
) -> list[bytes]:
    out = []
    for _ in range(n):
        cls = classes[int(rng.integers(len(classes)))]
        sysid, compid = ids if ids is not None else (int(rng.integers(256)), int(rng.integers(256)))
        out.append(frame(cls, _np_payload(rng, cls), sysid, compid, int(rng.integers(256))))
    return out


@pytest.mark.slow
def test_codec_takes_anything_long() -> None:
    rng = np.random.default_rng(19_001)
    for _ in range(LONG_CASES):
        _codec_case(_np_frames(rng, CLASSES, int(rng.integers(1, 9))), int(rng.integers(0, 401)))


@pytest.mark.slow
def test_tlog_reader_takes_anything_long(tmp_path: Any) -> None:
    """Fewer cases: each one is a file on disk."""
    rng = np.random.default_rng(19_002)
    for _ in range(LONG_CASES // 20):
        data = _np_frames(rng, CLASSES, int(rng.integers(1, 7)))
        _tlog_case(tmp_path, data, rng.bytes(int(rng.integers(0, 65))))


@pytest.mark.slow
def test_the_session_takes_anything_long() -> None:
    """Half as many: each case is a fresh session (most of its cost)."""
    rng = np.random.default_rng(19_003)
    for _ in range(LONG_CASES // 2):
        n = int(rng.integers(1, 41))
        data = [
            _np_frames(rng, READ_BY_SESSION, 1, (1, 1) if rng.random() < 0.5 else None)[0]
            for _ in range(n)
        ]
        _session_case(data, sorted(rng.uniform(0, 100, 40).tolist()))


@pytest.mark.slow
def test_the_vehicle_takes_anything_long() -> None:
    rng = np.random.default_rng(19_004)
    for _ in range(LONG_CASES):
        _autopilot_case(_np_frames(rng, CLASSES, int(rng.integers(1, 11)), (255, 190)))


def test_a_frame_of_every_message_decodes_or_is_counted() -> None:
    """Every message id of the dialect, zero payload and all-0xFF payload."""
    c = MavCodec(255, 190)
    for cls in CLASSES:
        for fill in (0x00, 0xFF):
            c.feed(frame(cls, bytes([fill]) * cls.unpacker.size, 1, 1))
    assert c.rx_frames + sum(c.rejects.values()) >= 2 * len(CLASSES)
    assert np.isfinite(c.rx_frames)
