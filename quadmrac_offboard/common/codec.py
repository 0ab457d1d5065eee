"""Bytes in -> decoded frames, messages -> bytes; no sockets, no clocks.

The framer is ours (a datagram or a tlog record is sliced into frames by their length
fields, so junk between frames costs one scan, not a per-byte state machine); decoding and
packing are pymavlink's generated ``common`` dialect. Every dropped byte run or frame is
counted under a reason in :attr:`MavCodec.rejects`, never raised.

Signing is verified here, hash first and timestamp second: pymavlink 2.4.50's
``check_signature`` records the timestamp before checking the hash, so one forged frame
with a huge timestamp locks the real sender out (docs/mavlink.md).
"""

from __future__ import annotations

import hashlib
import math
import struct
import time
from collections import Counter, namedtuple
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mavlink

STX_V1 = 0xFE
STX_V2 = 0xFD
IFLAG_SIGNED = 0x01
SIGNATURE_LEN = 13
HEADER_V1 = 6
HEADER_V2 = 10
# 10 µs units since 2015-01-01T00:00:00Z, as the signing spec defines the timestamp.
SIGNING_EPOCH_S = 1420070400.0

_CRC_EXTRA: dict[int, int] = {mid: cls.crc_extra for mid, cls in mavlink.mavlink_map.items()}


class Frame(NamedTuple):
    """One decoded frame: the message, who sent it and the raw bytes (for tlogs). A named
    tuple: immutable, and built at a quarter of a frozen dataclass's cost (one per frame of
    a 250 Hz stream)."""

    msg: Any
    raw: bytes
    sysid: int
    compid: int
    msgid: int
    version: int
    signed: bool


try:  # pymavlink's own accelerated CRC (a dependency of pymavlink 2.4.50)
    from fastcrc import crc16 as _fastcrc16

    _mcrf4xx: Any = _fastcrc16.mcrf4xx
except ImportError:  # pragma: no cover - pure-Python fallback
    _mcrf4xx = None


def x25(data: bytes | bytearray, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX (MAVLink's X.25 checksum)."""
    if _mcrf4xx is not None:
        return int(_mcrf4xx(bytes(data), crc))
    for b in data:
        tmp = b ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


def frame_crc(frame: bytes | bytearray, header_len: int, payload_len: int, msgid: int) -> int:
    """The checksum a frame should carry (CRC_EXTRA included); -1 if the id is unknown."""
    extra = _CRC_EXTRA.get(msgid)
    if extra is None:
        return -1
    crc = x25(frame[1 : header_len + payload_len])
    return x25(bytes((extra,)), crc)


_OFFSETS: dict[int, list[int]] = {}


def _offsets(cls: Any) -> list[int]:
    """Where each wire-order field starts in the payload's flat tuple (an array field
    takes one item per element, a char[] field one)."""
    off = _OFFSETS.get(cls.id)
    if off is None:
        off, acc = [], 0
        for n in cls.lengths:
            off.append(acc)
            acc += n
        _OFFSETS[cls.id] = off
    return off


def _light_class(cls: Any) -> Any:
    """A named tuple standing in for a pymavlink message class: the fields in wire order
    (an array field a list, as pymavlink has it), ``get_type()`` and the class's name and
    id. Built from the payload's tuple in one C call (a list per array field), where the
    pymavlink object costs about thirty attribute stores. ``heavy()`` gives the pymavlink
    object (what signing and clamping need). No char[] fields (they decode to bytes)."""
    if "char" in cls.fieldtypes:
        raise ValueError(f"{cls.msgname}: a light class has no char[] fields")
    name = cls.msgname

    def get_type(self: Any) -> str:
        return str(name)

    def get_msgId(self: Any) -> int:  # pymavlink's name
        return int(cls.id)

    def heavy(self: Any) -> Any:
        return cls(**self._asdict())

    # (offset, length) of each wire-order field in the payload's flat tuple; None: flat
    flat = sum(cls.lengths) == len(cls.lengths)
    groups = None if flat else list(zip(_offsets(cls), cls.lengths, strict=True))
    base = namedtuple(f"Light{cls.__name__}", cls.ordered_fieldnames)  # type: ignore[misc]
    ns = {"__slots__": (), "msgname": name, "id": cls.id, "get_type": get_type}
    ns |= {"get_msgId": get_msgId, "heavy": heavy, "groups": groups, "pymavlink_class": cls}
    return type(base.__name__, (base,), ns)


def _heavy(msg: Any) -> Any:
    """A light message's pymavlink object."""
    return msg.heavy()


def light_message(lcls: Any, flat: tuple[Any, ...]) -> Any:
    """A light message from its payload's flat tuple (what ``struct.unpack`` gives)."""
    g = lcls.groups
    if g is None:
        return lcls._make(flat)
    return lcls._make([flat[o] if n == 1 else list(flat[o : o + n]) for o, n in g])


LightSpec = tuple[struct.Struct, bytes, Any]  # payload struct, CRC_EXTRA as a byte, class


def _light_spec(cls: Any) -> LightSpec:
    return struct.Struct(cls.unpacker.format), bytes((cls.crc_extra,)), _light_class(cls)


# Messages a program reads every period, decoded without pymavlink (MavCodec's ``light``):
# msgid -> LightSpec. The telemetry a controller flies on; the setpoints a vehicle flies.
_LIGHT: dict[int, LightSpec] = {
    cls.id: _light_spec(cls)
    for cls in (
        mavlink.MAVLink_attitude_message,
        mavlink.MAVLink_local_position_ned_message,
        mavlink.MAVLink_highres_imu_message,
        mavlink.MAVLink_attitude_quaternion_message,
        mavlink.MAVLink_set_actuator_control_target_message,
        mavlink.MAVLink_set_attitude_target_message,
        mavlink.MAVLink_set_position_target_local_ned_message,
        mavlink.MAVLink_set_position_target_global_int_message,
    )
}
LIGHT_TELEMETRY = frozenset(
    {mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED}
)
LIGHT_SETPOINTS = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
        mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
        mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
        mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT,
    }
)


def light_class(msgid: int) -> Any:
    """The light class of ``msgid`` (one of _LIGHT's): a sender builds messages of it."""
    return _LIGHT[msgid][2]


def split_frames(data: bytes | bytearray, rejects: Counter[str]) -> list[tuple[int, int]]:
    """(start, end) of every length-consistent frame in ``data``; the bytes between frames
    and an incomplete frame at the end are counted in ``rejects``."""
    out: list[tuple[int, int]] = []
    i = 0
    n = len(data)
    while i < n:
        b = data[i]
        if b == STX_V2:
            if i + HEADER_V2 > n:
                rejects["truncated frame"] += 1
                break
            mlen = data[i + 1]
            sig = SIGNATURE_LEN if data[i + 2] & IFLAG_SIGNED else 0
            end = i + HEADER_V2 + mlen + 2 + sig
        elif b == STX_V1:
            if i + HEADER_V1 > n:
                rejects["truncated frame"] += 1
                break
            end = i + HEADER_V1 + data[i + 1] + 2
        else:
            j = i + 1
            while j < n and data[j] != STX_V2 and data[j] != STX_V1:
                j += 1
            rejects["junk bytes"] += 1
            i = j
            continue
        if end > n:
            rejects["truncated frame"] += 1
            break
        out.append((i, end))
        i = end
    return out


# A new stream's first timestamp may be this far from the local clock (10 µs units): the
# MAVLink signing spec's one minute behind; as far ahead, so that one signed frame from a
# fast clock cannot move the acceptance window past every other sender.
NEW_STREAM_WINDOW = 6_000_000
MAX_STREAMS = 1024  # (link, sysid, compid) streams remembered


class Signing:
    """A MAVLink 2 signing key with per-stream timestamps (link id, sysid, compid).

    The local clock is the wall clock in 10 µs units since 2015-01-01 (the spec's), kept
    monotonic for what we sign (:meth:`next_timestamp`). Incoming: hash first, then the
    stream's timestamp must increase; a stream never seen must start within
    NEW_STREAM_WINDOW of the local clock. The spec lets a received timestamp move the
    local clock forward; here it does not (a fast-clocked sender would otherwise shut out
    every sender not yet heard: docs/security.md)."""

    def __init__(self, key: bytes, link_id: int = 0) -> None:
        if len(key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
        self.key = key
        self.link_id = link_id
        self.streams: dict[tuple[int, int, int], int] = {}
        self.timestamp = 0  # the last timestamp we signed with

    @staticmethod
    def now() -> int:
        return int((time.time() - SIGNING_EPOCH_S) * 100_000)

    def next_timestamp(self) -> int:
        """The timestamp of the next frame we sign: the wall clock, and never the same
        twice (frames signed within one 10 µs tick get successive values)."""
        self.timestamp = max(self.timestamp + 1, self.now())
        return self.timestamp

    def verify(self, frame: bytes | bytearray, sysid: int, compid: int) -> str | None:
        """None if the signature is good and fresh, else the reason it is not."""
        h = hashlib.sha256()
        h.update(self.key)
        h.update(frame[:-6])
        if h.digest()[:6] != bytes(frame[-6:]):
            return "bad signature"
        link = frame[-13]
        lo, hi = struct.unpack("<IH", frame[-12:-6])
        ts = lo + (hi << 32)
        key = (link, sysid, compid)
        last = self.streams.get(key)
        if last is not None and ts <= last:
            return "replayed signature timestamp"
        if last is None:
            now = self.now()
            if ts + NEW_STREAM_WINDOW < now:
                return "stale signature timestamp"
            if ts > now + NEW_STREAM_WINDOW:
                return "future signature timestamp"
            if len(self.streams) >= MAX_STREAMS:
                self.streams.pop(next(iter(self.streams)))  # the oldest stream forgotten
        self.streams[key] = ts
        return None


def signing_key(text: str) -> bytes:
    """A 32-byte key from 64 hex digits, or else from a passphrase by SHA-256 (MAVProxy's
    ``signing setup PASSPHRASE`` derives its key the same way, so the two interoperate)."""
    t = text.strip()
    if not t:
        raise ValueError("--signing-key: empty key")
    if len(t) == 64:
        try:
            return bytes.fromhex(t)
        except ValueError:
            pass
    return hashlib.sha256(t.encode()).digest()


class MavCodec:
    """One end of a MAVLink link: decode what arrives, pack what goes out."""

    def __init__(
        self,
        sysid: int,
        compid: int,
        *,
        signing: Signing | None = None,
        require_signed: bool = False,
        light: bool | frozenset[int] = False,
    ) -> None:
        self.sysid = sysid
        self.compid = compid
        self._tx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.signing = signing
        self.require_signed = require_signed
        if signing is not None:
            self._tx.signing.secret_key = signing.key
            self._tx.signing.link_id = signing.link_id
            self._tx.signing.sign_outgoing = True
            self._tx.signing.timestamp = signing.next_timestamp()
        self.rejects: Counter[str] = Counter()
        self.clamped: Counter[str] = Counter()  # fields sent clamped to their wire type
        self.signed_senders: set[tuple[int, int]] = set()  # seen with a good signature
        self.last_unknown_id = -1
        self.skipped = 0  # frames left undecoded because their id was not wanted
        self.rx_frames = 0
        self.tx_frames = 0
        self.tx_bytes = 0
        # light: these ids (True: LIGHT_TELEMETRY), unsigned MAVLink 2 with a good CRC,
        # decode to named tuples of their fields instead of pymavlink objects (a program
        # reads only the fields); anything else, or anything amiss, takes the general
        # path, which counts it. Off for signed links: their frames need the signature
        # checked.
        ids = LIGHT_TELEMETRY if light is True else light or frozenset()
        self._light = {i: _LIGHT[i] for i in ids} if ids and signing is None else None

    @property
    def mav(self) -> Any:
        """The pymavlink object whose ``*_encode`` methods build messages."""
        return self._tx

    def feed(
        self,
        data: bytes | bytearray,
        wanted: frozenset[int] | None = None,
        spans: list[tuple[int, int]] | None = None,
    ) -> list[Frame]:
        """Decode every good frame in a datagram (or tlog record); count the rest. With
        ``wanted``, frames of other message ids are counted under "not wanted" and not
        decoded (a controller needs two of a PX4's dozen streams). ``spans``: the frames
        as :meth:`split` found them (a caller that logs them has split the data)."""
        out: list[Frame] = []
        light = self._light
        for start, end in self.split(data) if spans is None else spans:
            v2 = data[start] == STX_V2
            if wanted is not None:
                mid = (
                    data[start + 7] | (data[start + 8] << 8) | (data[start + 9] << 16)
                    if v2
                    else data[start + 5]
                )
                if mid not in wanted:
                    self.skipped += 1
                    continue
            if light is not None and v2 and data[start + 2] == 0:
                spec = light.get(data[start + 7] | (data[start + 8] << 8) | (data[start + 9] << 16))
                if spec is not None:
                    f = _light_frame(data[start:end], spec)
                    if f is not None:
                        self.rx_frames += 1
                        out.append(f)
                        continue
            f = self.decode_frame(data[start:end])
            if f is not None:
                out.append(f)
        return out

    @property
    def seq(self) -> int:
        """The sequence number of the next frame sent."""
        return int(self._tx.seq)

    def count_decoded(self, decoded: int, skipped: int) -> None:
        """Frames decoded and skipped elsewhere (the in-flight path's), counted here."""
        self.rx_frames += decoded
        self.skipped += skipped

    def count_sent(self, frame: bytes) -> None:
        """A frame packed elsewhere with :attr:`seq` (the in-flight path's) went out."""
        self.count_sent_many(1, len(frame))

    def count_sent_many(self, n: int, nbytes: int) -> None:
        """``n`` frames of ``nbytes`` in all, packed elsewhere with the sequence numbers
        from :attr:`seq` on, went out."""
        self._tx.seq = (self._tx.seq + n) % 256
        self.tx_frames += n
        self.tx_bytes += nbytes

    def split(self, data: bytes | bytearray) -> list[tuple[int, int]]:
        """The (start, end) of the frames in ``data``; what is not a frame is counted."""
        return split_frames(data, self.rejects)

    def decode_frame(self, raw: bytes | bytearray, crc_checked: bool = False) -> Frame | None:
        """One frame (already sliced by its length) -> Frame, or None with a counted reason.
        ``crc_checked``: a reader has checked this frame's CRC already (a tlog's)."""
        buf = bytearray(raw)
        v2 = buf[0] == STX_V2
        hl = HEADER_V2 if v2 else HEADER_V1
        mlen = buf[1]
        signed = v2 and bool(buf[2] & IFLAG_SIGNED)
        if v2:
            if buf[2] & ~IFLAG_SIGNED:
                self.rejects["unknown incompat flag"] += 1
                return None
            sysid, compid = buf[5], buf[6]
            msgid = buf[7] | (buf[8] << 8) | (buf[9] << 16)
        else:
            sysid, compid, msgid = buf[3], buf[4], buf[5]
        got = buf[hl + mlen] | (buf[hl + mlen + 1] << 8)
        if crc_checked and msgid in _CRC_EXTRA:
            crc = got
        else:
            crc = frame_crc(buf, hl, mlen, msgid)
            if crc < 0:
                self.rejects["unknown message id"] += 1
                self.last_unknown_id = msgid
                return None
            if got != crc:
                self.rejects["bad CRC"] += 1
                return None
        if self.signing is not None:
            if signed:
                why = self.signing.verify(buf, sysid, compid)
                if why is not None:
                    self.rejects[why] += 1
                    return None
                self.signed_senders.add((sysid, compid))
            elif self.require_signed:
                self.rejects["unsigned frame"] += 1
                return None
            elif (sysid, compid) in self.signed_senders:
                # a sender that signs does not stop: an unsigned frame in its name is forged
                self.rejects["unsigned frame from a signing sender"] += 1
                return None
        try:
            msg = _unpack(buf, msgid, hl, mlen, signed, crc)
        except Exception as exc:  # a payload pymavlink cannot turn into its message class
            self.rejects[f"undecodable: {type(exc).__name__}"] += 1
            return None
        self.rx_frames += 1
        return Frame(msg, bytes(raw), sysid, compid, msgid, 2 if v2 else 1, signed)

    def pack(self, msg: Any) -> bytes:
        """Serialise with our sysid/compid and the next sequence number. A field its wire
        type cannot hold (an int16 climb rate past 327 m/s, NaN in an integer, a float past
        float32's range) is clamped to the type's range and counted in ``clamped``: a
        value out of range must not stop the sender."""
        try:
            return self._pack(msg)
        except (struct.error, OverflowError, ValueError, TypeError):
            if isinstance(msg, tuple):  # a light message: clamped as its pymavlink object
                msg = _heavy(msg)
            for name in clamp_fields(msg):
                self.clamped[f"{type(msg).msgname}.{name}"] += 1
            return self._pack(msg)

    def _pack(self, msg: Any) -> bytes:
        """Unsigned MAVLink 2 frames of messages without char[] fields are built here (the
        same bytes as pymavlink's packer, tests/test_codec.py, at a fraction of its cost);
        the rest, and every signed frame, go through pymavlink."""
        plan = None
        if self.signing is None:
            plan = _PACK_PLANS.get(type(msg)) or _pack_plan(msg)
        if plan is None:
            if self.signing is not None:
                # pymavlink adds 1 (10 µs) per frame; the clock must follow the wall clock
                # or a peer started later finds our stream a minute stale.
                self._tx.signing.timestamp = self.signing.next_timestamp()
            heavy = _heavy(msg) if isinstance(msg, tuple) else msg
            buf = bytes(heavy.pack(self._tx))
        else:
            fields, payload_st, extra, mid = plan
            payload = payload_st.pack(*fields(msg)).rstrip(b"\0") or b"\0"
            head = _HEAD.pack(
                STX_V2,
                len(payload),
                0,
                0,
                self._tx.seq,
                self.sysid,
                self.compid,
                mid & 0xFFFF,
                mid >> 16,
            )
            body = head + payload
            buf = body + _CRC.pack(_crc(body[1:] + extra))
        self._tx.seq = (self._tx.seq + 1) % 256
        self.tx_frames += 1
        self.tx_bytes += len(buf)
        return buf


_HEAD = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


def _light_frame(raw: bytes | bytearray, spec: LightSpec) -> Frame | None:
    """An unsigned MAVLink 2 frame of a light class, or None if its CRC is wrong (the
    general path then counts it)."""
    st, extra, cls = spec
    raw = bytes(raw)
    end = HEADER_V2 + raw[1]
    if _crc(raw[1:end] + extra) != raw[end] | (raw[end + 1] << 8):
        return None
    if end - HEADER_V2 >= st.size:
        t = st.unpack_from(raw, HEADER_V2)
    else:  # MAVLink 2 truncates trailing zeros
        t = st.unpack(raw[HEADER_V2:end].ljust(st.size, b"\0"))
    return Frame(light_message(cls, t), raw, raw[5], raw[6], cls.id, 2, False)


def _crc(data: bytes) -> int:
    """x25 of bytes already holding CRC_EXTRA at their end (one call, no copies)."""
    return int(_mcrf4xx(data, 0xFFFF)) if _mcrf4xx is not None else x25(data)


_INT_RANGES = {
    f"{sign}int{bits}_t": (
        (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if sign == "" else (0, 2**bits - 1)
    )
    for sign in ("", "u")
    for bits in (8, 16, 32, 64)
}
_FLOAT32_MAX = 3.4028234663852886e38


def _clamped(v: Any, ftype: str) -> Any:
    if ftype in _INT_RANGES:
        lo, hi = _INT_RANGES[ftype]
        try:
            f = float(v)
        except (TypeError, ValueError):
            return 0
        if f != f:
            return 0
        return int(min(max(f, lo), hi)) if not lo <= f <= hi else int(v)
    if ftype == "float":
        try:
            f = float(v)
        except (TypeError, ValueError):  # not a real number (a complex, None): unknown
            return math.nan
        if f != f or abs(f) == math.inf:  # NaN and ±inf are float32 values
            return f
        return min(max(f, -_FLOAT32_MAX), _FLOAT32_MAX)
    return v


def clamp_fields(msg: Any) -> list[str]:
    """Clamp every numeric field of ``msg`` to its wire type, in place; the names changed."""
    cls = type(msg)
    changed = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        if ftype in ("char", "double"):
            continue
        v = getattr(msg, name)
        new = [_clamped(x, ftype) for x in v] if isinstance(v, list | tuple) else _clamped(v, ftype)
        if new != v and not (isinstance(v, float) and v != v and new != new):
            setattr(msg, name, new)
            changed.append(name)
    return changed


def _unpack(buf: bytearray, msgid: int, hl: int, mlen: int, signed: bool, crc: int) -> Any:
    """pymavlink's ``MAVLink.decode`` minus its second CRC pass and its signature check
    (both done above), so each frame is checksummed once; the per-class field plan is
    worked out once (this runs for every frame of a 250 Hz stream)."""
    plan = _PLANS.get(msgid)
    if plan is None:
        plan = _PLANS[msgid] = _plan(mavlink.mavlink_map[msgid])
    cls, size, flat_order, groups, str_idx = plan
    mbuf = bytes(buf[hl : hl + mlen])
    if len(mbuf) < size:
        mbuf = mbuf.ljust(size, b"\0")  # MAVLink 2 truncates trailing zeros
    t = cls.unpacker.unpack(mbuf[:size])
    if flat_order is not None:
        fields: list[Any] = [t[i] for i in flat_order]
    else:
        fields = [t[o] if n == 1 else list(t[o : o + n]) for o, n in groups]
    for i in str_idx:
        fields[i] = fields[i].rstrip(b"\0")
    m = cls(*fields)
    m._signed = signed
    if signed:
        m._link_id = buf[-13]
    m._msgbuf = buf
    m._payload = buf[6 : hl + mlen]
    m._crc = crc
    if hl == HEADER_V2:
        m._header = mavlink.MAVLink_header(msgid, buf[2], buf[3], mlen, buf[4], buf[5], buf[6])
    else:
        m._header = mavlink.MAVLink_header(msgid, 0, 0, mlen, buf[2], buf[3], buf[4])
    return m


_PLANS: dict[int, tuple[Any, int, list[int] | None, list[tuple[int, int]], list[int]]] = {}


def _plan(cls: Any) -> tuple[Any, int, list[int] | None, list[tuple[int, int]], list[int]]:
    """(class, payload size, field order when there are no arrays, (offset, length) per
    field in constructor order otherwise, indices of char[] fields)."""
    order, lengths = cls.orders, cls.lengths
    offsets = _offsets(cls)
    flat = [order[i] for i in range(len(order))] if sum(lengths) == len(lengths) else None
    groups = [(offsets[o], lengths[o]) for o in order]  # char[N] is one struct item
    str_idx = [i for i in range(len(order)) if cls.fieldtypes[i] == "char"]  # ctor order
    return cls, cls.unpacker.size, flat, groups, str_idx


# class -> (the wire-order field values of a message as one flat tuple, the payload's
# struct, CRC_EXTRA as a byte, msgid), or None for messages with char[] fields. Keyed by
# class: a light class (a tuple already in wire order) and pymavlink's share the id.
_PackPlan = tuple[Any, struct.Struct, bytes, int]
_PACK_PLANS: dict[type, _PackPlan | None] = {}


def _pack_plan(msg: Any) -> _PackPlan | None:
    """The pack plan of ``msg``'s class (worked out on its first message), or None for
    messages with char[] fields (pymavlink packs their raw byte strings its own way)."""
    cls = type(msg)
    try:
        return _PACK_PLANS[cls]
    except KeyError:
        pass
    heavy = getattr(cls, "pymavlink_class", cls)  # a light class's pymavlink class
    plan: _PackPlan | None = None
    if "char" not in heavy.fieldtypes:
        flat_light = heavy is not cls and cls.groups is None
        plan = (
            _as_is if flat_light else _field_getter(heavy),
            struct.Struct(heavy.unpacker.format),
            bytes((heavy.crc_extra,)),
            heavy.id,  # not msg.id: some messages have a field named id
        )
    _PACK_PLANS[cls] = plan
    return plan


def _as_is(m: Any) -> Any:
    """A flat light message is its payload's values in wire order already."""
    return m


def _field_getter(cls: Any) -> Any:
    """``lambda m: (m.a, *m.arr, m.b, ...)`` in wire order, compiled once per class: one
    call where a loop over the fields would take a getattr and an append each. The names
    are pymavlink's generated field names (identifiers, checked)."""
    parts = []
    for i, name in enumerate(cls.ordered_fieldnames):
        if not name.isidentifier():
            raise ValueError(f"{cls.msgname}: field name {name!r}")
        parts.append(f"*m.{name}" if cls.array_lengths[i] else f"m.{name}")
    return eval(f"lambda m: ({', '.join(parts)},)")  # generated from the checked names


def payload(frame: Frame) -> bytes:
    """The frame's payload with MAVLink 2's trailing-zero truncation undone (for fields
    pymavlink's dialect lacks, such as SET_ATTITUDE_TARGET.thrust_body)."""
    raw = frame.raw
    hl = HEADER_V2 if frame.version == 2 else HEADER_V1
    return raw[hl : hl + raw[1]]


def thrust_body(frame: Frame) -> tuple[float, float, float]:
    """SET_ATTITUDE_TARGET.thrust_body[3] (extension at payload offset 39)."""
    p = payload(frame).ljust(51, b"\0")
    x, y, z = struct.unpack_from("<3f", p, 39)
    return (x, y, z)
