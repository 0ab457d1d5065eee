"""Our MAVLink decoding (one CRC pass, cached field plans) gives exactly what pymavlink's
own decoder gives, for every message of the common dialect, with random field values."""

from __future__ import annotations

import random
from typing import Any

from pymavlink.dialects.v20 import common as mav

from quadmrac_offboard.common.codec import MavCodec


def random_args(cls: Any, rnd: random.Random) -> list[Any]:
    args: list[Any] = []
    for i, _name in enumerate(cls.fieldnames):
        t, n = cls.fieldtypes[i], cls.array_lengths[cls.orders[i]]  # lengths: wire order

        def one(t: str = t) -> Any:
            if t in ("float", "double"):
                return rnd.uniform(-10, 10)
            bits = int("".join(c for c in t if c.isdigit()) or 8)
            return rnd.randrange(0, 2 ** (bits - 1))

        if t == "char":
            args.append(bytes(rnd.choice(b"abcxyz") for _ in range(max(1, min(n or 1, 5)))))
        elif n:
            args.append([one() for _ in range(n)])
        else:
            args.append(one())
    return args


def test_decode_matches_pymavlink_for_every_message() -> None:
    rnd = random.Random(1)
    tx, rx, ref = MavCodec(1, 1), MavCodec(2, 2), mav.MAVLink(None)
    checked = set()
    for mid, cls in mav.mavlink_map.items():
        for _ in range(3):
            raw = tx.pack(cls(*random_args(cls, rnd)))
            frames = rx.feed(raw)
            assert len(frames) == 1, (cls.msgname, dict(rx.rejects))
            ours, theirs = frames[0].msg, ref.decode(bytearray(raw))
            assert repr(ours.to_dict()) == repr(theirs.to_dict()), cls.msgname
            assert (ours.get_srcSystem(), ours.get_seq()) == (1, theirs.get_seq())
            checked.add(mid)
    assert len(checked) == len(mav.mavlink_map)


def test_pack_is_byte_identical_to_pymavlink() -> None:
    rnd = random.Random(2)
    ours, ref = MavCodec(7, 9), mav.MAVLink(None, srcSystem=7, srcComponent=9)
    for _mid, cls in mav.mavlink_map.items():
        for _ in range(3):
            args = random_args(cls, rnd)
            got = ours.pack(cls(*args))
            want = bytes(cls(*args).pack(ref))
            ref.seq = (ref.seq + 1) % 256
            assert got == want, cls.msgname


def test_light_telemetry_gives_the_same_fields_and_counts() -> None:
    """A light codec decodes ATTITUDE and LOCAL_POSITION_NED to named tuples of the fields
    pymavlink decodes (trailing zeros truncated or not); a frame with a bad CRC, a signed
    one, or another message takes the general path and is counted the same way."""
    rnd = random.Random(3)
    tx, heavy, light = MavCodec(1, 1), MavCodec(2, 2), MavCodec(2, 2, light=True)
    for cls in (mav.MAVLink_attitude_message, mav.MAVLink_local_position_ned_message):
        for k in range(20):
            args = random_args(cls, rnd)
            if k % 4 == 0:
                args[1:] = [0.0] * (len(args) - 1)  # payload truncated to its first field
            raw = tx.pack(cls(*args))
            (a,), (b,) = heavy.feed(raw), light.feed(raw)
            assert b.msg.get_type() == a.msg.get_type() == cls.msgname
            assert b.msg._asdict() == {n: getattr(a.msg, n) for n in cls.fieldnames}
            assert (b.raw, b.sysid, b.compid, b.msgid, b.version, b.signed) == (
                a.raw,
                a.sysid,
                a.compid,
                a.msgid,
                a.version,
                a.signed,
            )
    bad = bytearray(tx.pack(mav.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)))
    bad[12] ^= 0xFF  # payload byte: the CRC no longer matches
    hb = tx.pack(mav.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
    for c in (heavy, light):
        c.rejects.clear()
        frames = c.feed(bytes(bad) + hb)
        assert [f.msg.get_type() for f in frames] == ["HEARTBEAT"]
    assert light.rejects == heavy.rejects == {"bad CRC": 1}
    assert light.rx_frames == heavy.rx_frames
