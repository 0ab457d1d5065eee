"""Writers of PX4 ULog and ArduPilot DataFlash files, for the log readers' tests.

Neither pyulog nor pymavlink writes these formats from arrays, so the bytes are laid down
here from the specifications: ULog as in PX4's docs/en/dev_log/ulog_file_format.md
(header, then 'B' flag bits, 'F' formats, 'I' info, 'P' parameters; then 'A'
subscriptions, 'D' data, 'L' logged strings, 'S' sync, 'O' dropouts) and DataFlash as
ArduPilot's AP_Logger writes it (A3 95 head, type byte, packed little-endian body; FMT
messages, type 128, describe every type, their own first).

Both writers return where each message starts (``Written.starts``), so that a test can
tell a cut between two messages from a cut through one.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

ULOG_MAGIC = b"ULog\x01\x12\x35"
ULOG_SYNC = b"\x2f\x73\x13\x20\x25\x0c\xbb\x12"
_NP_TYPES = {
    "int8_t": "i1",
    "uint8_t": "u1",
    "int16_t": "<i2",
    "uint16_t": "<u2",
    "int32_t": "<i4",
    "uint32_t": "<u4",
    "int64_t": "<i8",
    "uint64_t": "<u8",
    "float": "<f4",
    "double": "<f8",
    "bool": "u1",
    "char": "i1",
}


@dataclass
class Written:
    """A written file: its path and the offset of every message (and the file's end)."""

    path: Path
    starts: NDArray[np.int64]

    @property
    def size(self) -> int:
        return int(self.starts[-1])


# ---------------------------------------------------------------------------------------
# ULog


@dataclass
class UlogTopic:
    """One topic instance: fields as ULog declares them (``("float[4]", "q")``; the first
    must be ``("uint64_t", "timestamp")``) and one array per field (``(n,)``, or ``(n, k)``
    for an array field; absent fields and inner ``_padding`` ones are written as zeros).

    ``write_us`` is when the logger wrote each sample, the key that interleaves topics in
    the file (default: the timestamp). A test of a clock reset gives it a monotonic one.
    """

    name: str
    fields: list[tuple[str, str]]
    data: dict[str, Any]
    multi_id: int = 0
    write_us: NDArray[np.int64] | None = None

    @property
    def n(self) -> int:
        return int(np.asarray(self.data["timestamp"]).shape[0])

    def dtype(self) -> np.dtype[Any]:
        """The record as written: PX4's logger leaves out the trailing padding fields
        (and pyulog takes a record with them for a corrupt one)."""
        fields = list(self.fields)
        while fields and fields[-1][1].startswith("_padding"):
            fields.pop()
        items: list[tuple[str, str] | tuple[str, str, tuple[int]]] = []
        for typ, name in fields:
            base, _, count = typ.partition("[")
            if count:
                items.append((name, _NP_TYPES[base], (int(count[:-1]),)))
            else:
                items.append((name, _NP_TYPES[base]))
        return np.dtype(items)

    def format_text(self) -> str:
        return self.name + ":" + "".join(f"{typ} {name};" for typ, name in self.fields)


def _ulog_msg(typ: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(typ)) + payload


def _ulog_info(key_type: str, key: str, value: bytes) -> bytes:
    k = f"{key_type} {key}".encode()
    return _ulog_msg("I", bytes([len(k)]) + k + value)


def _ulog_param(name: str, value: int | float) -> bytes:
    if isinstance(value, int):
        k, v = f"int32_t {name}".encode(), struct.pack("<i", value)
    else:
        k, v = f"float {name}".encode(), struct.pack("<f", value)
    return _ulog_msg("P", bytes([len(k)]) + k + v)


def write_ulog(
    path: str | Path,
    topics: Sequence[UlogTopic],
    *,
    info: Mapping[str, str] | None = None,
    params: Mapping[str, int | float] | None = None,
    logging: Sequence[tuple[int, int, str]] = (),
    dropouts: Sequence[tuple[int, int]] = (),
    sync_every: int = 0,
    start_us: int | None = None,
) -> Written:
    """Write a ULog file: the topics' samples interleaved by ``write_us``.

    ``logging`` are (timestamp µs, level, text) 'L' messages and ``dropouts`` (timestamp
    µs, duration ms) 'O' messages, placed among the data by time; ``sync_every`` > 0 puts
    a sync message after every that many data messages, as PX4 does for recovery.
    """
    info = {"sys_name": "PX4", "ver_hw": "SITL", **(info or {})}
    params = dict(params or {})
    t_all = [np.asarray(t.data["timestamp"], dtype=np.int64) for t in topics]
    if start_us is None:
        start_us = int(min((int(t.min()) for t in t_all if t.size), default=0))

    definitions: list[bytes] = [ULOG_MAGIC + b"\x01" + struct.pack("<Q", start_us)]
    definitions.append(_ulog_msg("B", bytes(16) + bytes(24)))  # no flags, no appended data
    seen: set[str] = set()
    for t in topics:
        if t.name not in seen:
            seen.add(t.name)
            definitions.append(_ulog_msg("F", t.format_text().encode()))
    for key, value in info.items():
        v = value.encode()
        definitions.append(_ulog_info(f"char[{len(v)}]", key, v))
    definitions.extend(_ulog_param(k, v) for k, v in params.items())
    for msg_id, t in enumerate(topics):
        definitions.append(_ulog_msg("A", struct.pack("<BH", t.multi_id, msg_id) + t.name.encode()))

    # data records: one fixed-length block per topic, interleaved by write time
    blocks, keys, lengths = [], [], []
    for msg_id, t in enumerate(topics):
        body = np.zeros(t.n, dtype=t.dtype())
        for name in body.dtype.names or ():
            if name in t.data:
                body[name] = np.asarray(t.data[name]).reshape(body[name].shape)
        head = np.zeros(t.n, dtype=np.dtype([("size", "<u2"), ("type", "u1"), ("msg_id", "<u2")]))
        head["size"] = 2 + body.dtype.itemsize
        head["type"] = ord("D")
        head["msg_id"] = msg_id
        rec = np.frombuffer(head.tobytes(), np.uint8).reshape(t.n, 5)
        rec = np.hstack([rec, np.frombuffer(body.tobytes(), np.uint8).reshape(t.n, -1)])
        blocks.append(rec)
        keys.append(t.write_us if t.write_us is not None else t_all[msg_id])
        lengths.append(rec.shape[1])
    owner = np.concatenate([np.full(b.shape[0], k) for k, b in enumerate(blocks)])
    write_key = np.concatenate(keys) if keys else np.zeros(0, np.int64)
    order = np.argsort(write_key, kind="stable")
    rec_len = np.asarray(lengths, dtype=np.int64)[owner[order]]
    offs = np.concatenate(([0], np.cumsum(rec_len)))
    data = np.zeros(int(offs[-1]), dtype=np.uint8)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    first = 0
    for b in blocks:
        dest = offs[rank[first : first + b.shape[0]]]
        data[dest[:, None] + np.arange(b.shape[1])] = b
        first += b.shape[0]

    # the few other messages, inserted between records
    extras: list[tuple[int, bytes]] = []
    sorted_keys = write_key[order]
    for ts, level, text in logging:
        m = _ulog_msg("L", struct.pack("<BQ", level, ts) + text.encode())
        extras.append((int(np.searchsorted(sorted_keys, ts, "left")), m))
    for ts, ms in dropouts:
        extras.append(
            (int(np.searchsorted(sorted_keys, ts, "left")), _ulog_msg("O", struct.pack("<H", ms)))
        )
    if sync_every > 0:
        extras.extend(
            (i, _ulog_msg("S", ULOG_SYNC)) for i in range(sync_every, order.size, sync_every)
        )
    extras.sort(key=lambda e: e[0])

    out = bytearray()
    starts: list[int] = []
    for d in definitions:
        starts.append(len(out))
        out += d
    base, done = len(out), 0
    pieces = data.tobytes()
    for at, m in extras + [(order.size, b"")]:
        starts.extend((base + offs[done:at] - offs[done]).tolist())
        out += pieces[offs[done] : offs[at]]
        base = len(out)
        if m:
            starts.append(base)
            out += m
            base = len(out)
        done = at
    starts.append(len(out))
    p = Path(path)
    p.write_bytes(bytes(out))
    return Written(p, np.asarray(starts, dtype=np.int64))


# The six topics as PX4 (v1.14) declares them, less fields the readers do not use.

ATTITUDE_FIELDS = [
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("float[4]", "q"),
    ("float[4]", "delta_q_reset"),
    ("uint8_t", "quat_reset_counter"),
    ("uint8_t[7]", "_padding0"),
]
ANGULAR_VELOCITY_FIELDS = [
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("float[3]", "xyz"),
    ("float[3]", "xyz_derivative"),
]
LOCAL_POSITION_FIELDS = [
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("bool", "xy_valid"),
    ("bool", "z_valid"),
    ("bool", "v_xy_valid"),
    ("bool", "v_z_valid"),
    ("float", "x"),
    ("float", "y"),
    ("float", "z"),
    ("float", "vx"),
    ("float", "vy"),
    ("float", "vz"),
    ("uint8_t[4]", "_padding0"),
]
ATTITUDE_SETPOINT_FIELDS = [
    ("uint64_t", "timestamp"),
    ("float", "yaw_sp_move_rate"),
    ("float[4]", "q_d"),
    ("float[3]", "thrust_body"),
    ("bool", "reset_integral"),
    ("bool", "fw_control_yaw_wheel"),
    ("uint8_t[2]", "_padding0"),
]
RATES_SETPOINT_FIELDS = [
    ("uint64_t", "timestamp"),
    ("float", "roll"),
    ("float", "pitch"),
    ("float", "yaw"),
    ("float[3]", "thrust_body"),
    ("bool", "reset_integral"),
    ("uint8_t[3]", "_padding0"),
]
STATUS_FIELDS = [
    ("uint64_t", "timestamp"),
    ("uint64_t", "armed_time"),
    ("uint64_t", "nav_state_timestamp"),
    ("uint8_t", "arming_state"),
    ("uint8_t", "nav_state"),
    ("uint8_t", "vehicle_type"),
    ("bool", "is_vtol"),
    ("uint8_t", "system_id"),
    ("uint8_t", "component_id"),
    ("uint8_t[2]", "_padding0"),
]


def _u64(t_us: Any) -> NDArray[np.uint64]:
    return np.asarray(t_us, dtype=np.uint64)


def vehicle_attitude(t_us: Any, q: Any, **kw: Any) -> UlogTopic:
    """``q``: (n, 4) Hamilton (w, x, y, z) body→NED."""
    return UlogTopic(
        "vehicle_attitude",
        ATTITUDE_FIELDS,
        {"timestamp": _u64(t_us), "timestamp_sample": _u64(t_us), "q": q},
        **kw,
    )


def vehicle_angular_velocity(t_us: Any, xyz: Any, **kw: Any) -> UlogTopic:
    return UlogTopic(
        "vehicle_angular_velocity",
        ANGULAR_VELOCITY_FIELDS,
        {"timestamp": _u64(t_us), "timestamp_sample": _u64(t_us), "xyz": xyz},
        **kw,
    )


def vehicle_local_position(
    t_us: Any, z: Any, vz: Any, z_valid: Any = 1, v_z_valid: Any = 1, **kw: Any
) -> UlogTopic:
    """``z``, ``vz``: NED (down-positive), as PX4 logs them."""
    n = len(t_us)
    return UlogTopic(
        "vehicle_local_position",
        LOCAL_POSITION_FIELDS,
        {
            "timestamp": _u64(t_us),
            "timestamp_sample": _u64(t_us),
            "z": z,
            "vz": vz,
            "z_valid": np.broadcast_to(z_valid, (n,)),
            "v_z_valid": np.broadcast_to(v_z_valid, (n,)),
            "xy_valid": np.ones(n),
            "v_xy_valid": np.ones(n),
        },
        **kw,
    )


def vehicle_attitude_setpoint(t_us: Any, q_d: Any, thrust_z: Any, **kw: Any) -> UlogTopic:
    """``thrust_z``: thrust_body[2], FRD (negative is up)."""
    n = len(t_us)
    thrust = np.zeros((n, 3))
    thrust[:, 2] = thrust_z
    return UlogTopic(
        "vehicle_attitude_setpoint",
        ATTITUDE_SETPOINT_FIELDS,
        {"timestamp": _u64(t_us), "q_d": q_d, "thrust_body": thrust},
        **kw,
    )


def vehicle_rates_setpoint(t_us: Any, roll: Any, pitch: Any, yaw: Any, **kw: Any) -> UlogTopic:
    return UlogTopic(
        "vehicle_rates_setpoint",
        RATES_SETPOINT_FIELDS,
        {"timestamp": _u64(t_us), "roll": roll, "pitch": pitch, "yaw": yaw},
        **kw,
    )


def vehicle_status(
    t_us: Any,
    nav_state: Any,
    arming_state: Any,
    vehicle_type: int = 1,
    is_vtol: int = 0,
    system_id: int = 1,
    **kw: Any,
) -> UlogTopic:
    n = len(t_us)
    return UlogTopic(
        "vehicle_status",
        STATUS_FIELDS,
        {
            "timestamp": _u64(t_us),
            "nav_state_timestamp": _u64(t_us),
            "nav_state": np.broadcast_to(nav_state, (n,)),
            "arming_state": np.broadcast_to(arming_state, (n,)),
            "vehicle_type": np.full(n, vehicle_type),
            "is_vtol": np.full(n, is_vtol),
            "system_id": np.full(n, system_id),
            "component_id": np.ones(n),
        },
        **kw,
    )


def euler_to_quat(roll: Any, pitch: Any, yaw: Any) -> NDArray[np.float64]:
    """ZYX Euler to (n, 4) Hamilton (w, x, y, z)."""
    cr, sr = np.cos(np.asarray(roll) / 2), np.sin(np.asarray(roll) / 2)
    cp, sp = np.cos(np.asarray(pitch) / 2), np.sin(np.asarray(pitch) / 2)
    cy, sy = np.cos(np.asarray(yaw) / 2), np.sin(np.asarray(yaw) / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


# ---------------------------------------------------------------------------------------
# DataFlash

# struct code and scale per DataFlash format character (AP_Logger's LogStructure.h)
_DF_CHARS: dict[str, tuple[str, float | None]] = {
    "b": ("b", None),
    "B": ("B", None),
    "h": ("h", None),
    "H": ("H", None),
    "i": ("i", None),
    "I": ("I", None),
    "f": ("f", None),
    "d": ("d", None),
    "n": ("4s", None),
    "N": ("16s", None),
    "Z": ("64s", None),
    "c": ("h", 100.0),  # centi-units in an int16
    "C": ("H", 100.0),
    "e": ("i", 100.0),
    "E": ("I", 100.0),
    "L": ("i", 1e7),  # latitude/longitude in 1e-7 deg
    "M": ("B", None),  # flight mode number
    "q": ("q", None),
    "Q": ("Q", None),
}

# name -> (type id, format, columns), as ArduPilot 4.5 logs them (ids as in its logs)
DF_FORMATS: dict[str, tuple[int, str, str]] = {
    "FMT": (128, "BBnNZ", "Type,Length,Name,Format,Columns"),
    "PARM": (64, "QNff", "TimeUS,Name,Value,Default"),
    "MSG": (91, "QZ", "TimeUS,Message"),
    "VER": (61, "QBHBBBBIZHBBII", "TimeUS,BT,BST,Maj,Min,Pat,FWT,GH,FWS,APJ,BU,FV,IMI,ICI"),
    "MODE": (100, "QMBB", "TimeUS,Mode,ModeNum,Rsn"),
    "EV": (101, "QB", "TimeUS,Id"),
    "ARM": (102, "QBIBB", "TimeUS,ArmState,ArmChecks,Forced,Method"),
    "ATT": (35, "QffffffB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,AEKF"),
    "RATE": (
        36,
        "Qfffffffffffff",
        "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut,AOutSlew",
    ),
    "CTUN": (37, "Qffffffefffhh", "TimeUS,ThI,ABst,ThO,ThH,DAlt,Alt,BAlt,DSAlt,SAlt,TAlt,DCRt,CRt"),
    "BARO": (38, "QBfffcfIffBf", "TimeUS,I,Alt,AltAMSL,Press,Temp,CRt,SMS,Offset,GndTemp,H,CPress"),
}
# ATT as ArduPilot logged it before 4.1: centidegrees in int16 / uint16
DF_ATT_CENTIDEG = (35, "QccccCCCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw")


@dataclass
class DfType:
    name: str
    type_id: int
    fmt: str
    columns: list[str]
    codes: str = field(init=False)

    def __post_init__(self) -> None:
        self.codes = "<" + "".join(_DF_CHARS[c][0] for c in self.fmt)

    @property
    def length(self) -> int:
        return 3 + struct.calcsize(self.codes)

    def pack(self, values: Mapping[str, Any]) -> bytes:
        out: list[Any] = []
        for c, col in zip(self.fmt, self.columns, strict=True):
            code, scale = _DF_CHARS[c]
            v = values.get(col, b"" if code.endswith("s") else 0)
            if code.endswith("s"):
                out.append(v.encode() if isinstance(v, str) else bytes(v))
            elif code in "fd":
                out.append(float(v))
            else:
                out.append(round(float(v) * scale) if scale else int(v))
        return b"\xa3\x95" + bytes([self.type_id]) + struct.pack(self.codes, *out)

    def fmt_message(self) -> bytes:
        """The FMT message that declares this type."""
        t, f, c = DF_FORMATS["FMT"]
        return DfType("FMT", t, f, c.split(",")).pack(
            {
                "Type": self.type_id,
                "Length": self.length,
                "Name": self.name,
                "Format": self.fmt,
                "Columns": ",".join(self.columns),
            }
        )


def write_dataflash(
    path: str | Path,
    messages: Mapping[str, Mapping[str, Any]],
    *,
    formats: Mapping[str, tuple[int, str, str]] | None = None,
    order: Mapping[str, Any] | None = None,
) -> Written:
    """Write a DataFlash log: FMT messages for FMT and every type used, then the
    messages, interleaved by ``order[name]`` (default their TimeUS; a test of a clock
    reset gives a monotonic one).

    ``messages[name]`` maps each column to a sequence (all of one length; a column left
    out is written as zero or an empty string). Values are physical (degrees, not
    centidegrees): the format's scale is applied here.
    """
    fmts = {**DF_FORMATS, **(formats or {})}
    types = {
        name: DfType(name, fmts[name][0], fmts[name][1], fmts[name][2].split(",")) for name in fmts
    }
    used = ["FMT", *[m for m in messages if m != "FMT"]]
    out = bytearray()
    starts: list[int] = []
    for name in used:
        starts.append(len(out))
        out += types[name].fmt_message()
    rows: list[tuple[float, int, bytes]] = []
    for k, (name, cols) in enumerate(messages.items()):
        n = len(next(iter(cols.values())))
        keys = (order or {}).get(name, cols.get("TimeUS", range(n)))
        for i in range(n):
            rows.append((float(keys[i]), k, types[name].pack({c: v[i] for c, v in cols.items()})))
    rows.sort(key=lambda r: (r[0], r[1]))
    for _, _, m in rows:
        starts.append(len(out))
        out += m
    starts.append(len(out))
    p = Path(path)
    p.write_bytes(bytes(out))
    return Written(p, np.asarray(starts, dtype=np.int64))
