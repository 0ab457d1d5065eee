"""PX4 ULog files into a :class:`~.flightlog.FlightLog`, through pyulog.

What is read (the first multi_id instance of each topic; ULog's own µs timestamps):

=====================  ======================================================================
column                 topic.field
=====================  ======================================================================
roll, pitch, yaw       vehicle_attitude.q[4] (Hamilton, body→NED) → ZYX Euler
p, q, r                vehicle_angular_velocity.xyz[3]; older logs vehicle_attitude.rollspeed,
                       pitchspeed, yawspeed
z_m, vz_mps            vehicle_local_position.z, vz (down, negated; NaN where z_valid /
                       v_z_valid is false); else vehicle_global_position.alt, vel_d; else
                       vehicle_gps_position / sensor_gps alt (mm) or altitude_msl_m, vel_d_m_s
sp_roll/pitch/yaw      vehicle_attitude_setpoint.q_d[4]; older logs roll_body, pitch_body,
                       yaw_body (also where q_d is not a unit quaternion)
sp_thrust              -vehicle_attitude_setpoint.thrust_body[2]; older logs .thrust
sp_p, sp_q, sp_r       vehicle_rates_setpoint.roll, pitch, yaw
act_roll/pitch/yaw     actuator_controls_0.control[0..2], [3] thrust (PX4 before v1.14); else
act_thrust             vehicle_torque_setpoint.xyz[3], -vehicle_thrust_setpoint.xyz[2]
armed                  vehicle_status.arming_state == 2 (ARMED)
streaming              from the first offboard_control_mode sample (published while an
                       offboard program streams setpoints)
modes                  vehicle_status.nav_state, named as PX4's NAVIGATION_STATE_*
vehicle                parameter MAV_TYPE, vehicle_status.vehicle_type / is_vtol, info sys_name
=====================  ======================================================================

pyulog reads the values. Beside it, one pass over the message framing (:func:`_scan`)
counts what is damaged (pyulog only says *whether* a file is corrupt, and reads a cut file
silently) and takes the census of every topic for ``FlightLog.topics``. A damaged file is
read as far as it goes and never raises; a file that is not a ULog at all raises
:class:`~.detect.LogFormatError`.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import math
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pyulog import ULog

from quadmrac_offboard.logs.detect import ULOG_MAGIC, detect_bytes, wrong_format
from quadmrac_offboard.logs.flightlog import (
    F64,
    FlightLog,
    Stream,
    TopicStats,
    VehicleInfo,
    build_sessions,
    finish,
    quat_to_euler,
    quat_valid,
    topic_rate,
)

TOPICS = (
    "vehicle_attitude",
    "vehicle_angular_velocity",
    "vehicle_local_position",
    "vehicle_global_position",
    "vehicle_gps_position",
    "sensor_gps",  # vehicle_gps_position's name from PX4 v1.14 on
    "vehicle_attitude_setpoint",
    "vehicle_rates_setpoint",
    "vehicle_status",
    "actuator_controls_0",  # PX4 before v1.14
    "vehicle_torque_setpoint",  # v1.14 on, with vehicle_thrust_setpoint
    "vehicle_thrust_setpoint",
    "offboard_control_mode",
)

ARMING_STATE_ARMED = 2  # the same number in every PX4 version's vehicle_status

# vehicle_status.nav_state -> name (PX4's NAVIGATION_STATE_*; /work/shared/docs/
# PX4_BEHAVIOUR.md §1.2). 6-9, 11 and 16 exist only in older PX4 (before v1.13), where
# they were RC recovery, RTGS, the two failure landings, unused and RATTITUDE.
NAV_STATE_NAMES: dict[int, str] = {
    0: "MANUAL",
    1: "ALTCTL",
    2: "POSCTL",
    3: "AUTO_MISSION",
    4: "AUTO_LOITER",
    5: "AUTO_RTL",
    6: "AUTO_RCRECOVER",
    7: "AUTO_RTGS",
    8: "AUTO_LANDENGFAIL",
    9: "AUTO_LANDGPSFAIL",
    10: "ACRO",
    11: "UNUSED",
    12: "DESCEND",
    13: "TERMINATION",
    14: "OFFBOARD",
    15: "STAB",
    16: "RATTITUDE",
    17: "AUTO_TAKEOFF",
    18: "AUTO_LAND",
    19: "AUTO_FOLLOW_TARGET",
    20: "AUTO_PRECLAND",
    21: "ORBIT",
    22: "AUTO_VTOL_TAKEOFF",
    **{22 + k: f"EXTERNAL{k}" for k in range(1, 9)},
}

# MAV_TYPE (the PX4 parameter, MAVLink's enum) -> vehicle type
MAV_TYPE_VEHICLE: dict[int, tuple[str, str]] = {
    1: ("fixed_wing", "FIXED_WING"),
    2: ("multirotor", "QUADROTOR"),
    3: ("unknown", "COAXIAL helicopter"),
    4: ("unknown", "HELICOPTER"),
    7: ("unknown", "AIRSHIP"),
    10: ("rover", "GROUND_ROVER"),
    11: ("rover", "SURFACE_BOAT"),
    12: ("submarine", "SUBMARINE"),
    13: ("multirotor", "HEXAROTOR"),
    14: ("multirotor", "OCTOROTOR"),
    15: ("multirotor", "TRICOPTER"),
    19: ("vtol", "VTOL_TAILSITTER_DUOROTOR"),
    20: ("vtol", "VTOL_TAILSITTER_QUADROTOR"),
    21: ("vtol", "VTOL_TILTROTOR"),
    22: ("vtol", "VTOL_FIXEDROTOR"),
    23: ("vtol", "VTOL_TAILSITTER"),
    24: ("vtol", "VTOL_TILTWING"),
    25: ("vtol", "VTOL_RESERVED5"),
    29: ("multirotor", "DODECAROTOR"),
    35: ("multirotor", "DECAROTOR"),
    43: ("multirotor", "GENERIC_MULTIROTOR"),
}
# vehicle_status.vehicle_type (VEHICLE_TYPE_*)
STATUS_VEHICLE_TYPE = {1: "multirotor", 2: "fixed_wing", 3: "rover"}


def nav_state_name(n: int) -> str:
    return NAV_STATE_NAMES.get(n, f"NAV_STATE_{n}")


# ---------------------------------------------------------------------------------------
# the framing pass

_HEADER = 16
_T_FLAG, _T_FORMAT, _T_DATA, _T_ADD, _T_DROPOUT = (ord(c) for c in "BFDAO")
_KNOWN_TYPES = frozenset(b"BFIMPQARDSOLC")
_BASIC_SIZES = {
    "int8_t": 1,
    "uint8_t": 1,
    "int16_t": 2,
    "uint16_t": 2,
    "int32_t": 4,
    "uint32_t": 4,
    "int64_t": 8,
    "uint64_t": 8,
    "float": 4,
    "double": 8,
    "bool": 1,
    "char": 1,
}


@dataclass
class _Sub:
    """One subscription ('A' message): what its data messages must look like."""

    name: str
    multi_id: int
    min_size: int  # payload bytes without trailing padding (pyulog's rule), -1 if unknown
    max_size: int
    ts_offset: int  # byte offset of the timestamp field in the payload, -1 if none


@dataclass
class _Scan:
    damage: Counter[str] = field(default_factory=Counter)
    subs: dict[int, _Sub] = field(default_factory=dict)
    topics: dict[str, TopicStats] = field(default_factory=dict)
    dropout_ms: int = 0


def _fields(text: str) -> list[tuple[str, int, str]] | None:
    """A format message's fields as (type, array size, name), None if malformed."""
    out = []
    for part in text.split(";"):
        if not part:
            continue
        bits = part.split(" ")
        if len(bits) != 2:
            return None
        typ, name = bits
        size = 0
        if "[" in typ:
            try:
                typ, n = typ[:-1].split("[")
                size = int(n)
            except ValueError:
                return None
        out.append((typ, size, name))
    return out


def _layout(
    name: str, formats: dict[str, list[tuple[str, int, str]]], depth: int = 0
) -> tuple[int, int, int] | None:
    """(size, size without trailing top-level padding, timestamp offset) of a format."""
    if depth > 8 or name not in formats:
        return None  # missing or self-nested (a corrupt format)
    total, ts, trailing_pad = 0, -1, 0
    for typ, n, fname in formats[name]:
        count = max(n, 1)
        if typ in _BASIC_SIZES:
            size = _BASIC_SIZES[typ] * count
        else:
            nested = _layout(typ, formats, depth + 1)
            if nested is None:
                return None
            size = nested[0] * count
        if fname == "timestamp" and depth == 0 and typ == "uint64_t":
            ts = total  # the census reads µs timestamps only (uint64_t, as PX4 logs)
        trailing_pad = trailing_pad + size if fname.startswith("_padding") else 0
        total += size
    return total, total - trailing_pad, ts


def _segments(buf: bytes, start: int) -> list[int]:
    """Where the data runs start and end: the file, or, in a log with data appended (a
    crash dump after a cut, flagged in the flag-bits message), each run up to the next
    appended offset, where a torn message is the cut, not bad framing."""
    n = len(buf)
    if n >= start + 3 + 40 and buf[start + 2] == _T_FLAG and buf[start + 3 + 8] & 0x01:
        offsets = struct.unpack_from("<3Q", buf, start + 3 + 16)
        cuts = sorted(o for o in offsets if start < o < n)
        return [start, *cuts, n]
    return [start, n]


def _scan(buf: bytes, start: int) -> _Scan:
    """Walk the messages from ``start``: count damage, census the data messages.

    Damage: a message cut by the end of the file ("truncated message"); bytes that are no
    message, skipped until two plausible messages follow each other again ("bad framing"
    per stretch, "skipped bytes"); data messages of no subscription or of the wrong size
    ("corrupt data message"); the logger's own dropout records ("logger dropout").
    """
    scan = _Scan()
    dmg = scan.damage
    n = len(buf)
    formats: dict[str, list[tuple[str, int, str]]] = {}
    data_at: list[int] = []  # offsets of data messages (checked in bulk below)
    add = data_at.append

    def plausible(p: int, n: int) -> int:
        """End of a well-formed message at ``p`` (within ``n``), or -1."""
        if p + 3 > n:
            return -1
        size = buf[p] | (buf[p + 1] << 8)
        typ = buf[p + 2]
        end = p + 3 + size
        if size == 0 or typ not in _KNOWN_TYPES or end > n:
            return -1
        if typ == _T_DATA:
            sub = scan.subs.get(buf[p + 3] | (buf[p + 4] << 8)) if size >= 2 else None
            if sub is None or not sub.min_size <= size - 2 <= sub.max_size:
                return -1
        return end

    for pos, n in itertools.pairwise(_segments(buf, start)):
        while pos < n:
            if pos + 3 > n:
                dmg["truncated message"] += 1
                break
            size = buf[pos] | (buf[pos + 1] << 8)
            typ = buf[pos + 2]
            end = pos + 3 + size
            if typ == _T_DATA and size >= 2:  # the bulk of any log: no checks here
                if end > n:
                    dmg["truncated message"] += 1
                    break
                add(pos)
                pos = end
                continue
            if size and typ in _KNOWN_TYPES:
                if end > n:
                    dmg["truncated message"] += 1
                    break
                body = buf[pos + 3 : end]
                if typ == _T_FORMAT:
                    text = body.decode("ascii", "replace")
                    name, _, rest = text.partition(":")
                    parsed = _fields(rest)
                    if parsed is not None and name:
                        formats[name] = parsed
                    else:
                        dmg["corrupt format message"] += 1
                elif typ == _T_ADD and size >= 4:
                    msg_id = body[1] | (body[2] << 8)
                    name = body[3:].decode("ascii", "replace")
                    lay = _layout(name, formats)
                    if lay is None:
                        dmg["subscription without format"] += 1
                        lay = (-1, -1, -1)
                    # PX4 leaves the trailing padding out of each record, and pyulog takes
                    # a record with it for a corrupt one: only the unpadded size is good
                    scan.subs[msg_id] = _Sub(name, body[0], lay[1], lay[1], lay[2])
                elif typ == _T_DROPOUT and size == 2:
                    dmg["logger dropout"] += 1
                    scan.dropout_ms += body[0] | (body[1] << 8)
                pos = end
                continue
            # not a message: skip to where two well-formed ones follow each other
            skip_from = pos
            pos += 1
            while pos < n:
                e = plausible(pos, n)
                if e >= 0 and (e == n or plausible(e, n) >= 0):
                    break
                pos += 1
            dmg["bad framing"] += 1
            dmg["skipped bytes"] += pos - skip_from
    _census(buf, np.asarray(data_at, dtype=np.int64), scan)
    return scan


def _census(buf: bytes, at: NDArray[np.int64], scan: _Scan) -> None:
    """Check every data message against its subscription, in bulk, and fill the topic
    census (count and rate of the first instance, number of instances)."""
    if at.size == 0:
        return
    u8 = np.frombuffer(buf, dtype=np.uint8)
    size = u8[at].astype(np.int64) | (u8[at + 1].astype(np.int64) << 8)
    mid = u8[at + 3].astype(np.int64) | (u8[at + 4].astype(np.int64) << 8)
    lo = np.full(65536, 1 << 20, dtype=np.int64)  # no subscription: nothing fits
    hi = np.full(65536, -1, dtype=np.int64)
    ts_off = np.full(65536, -1, dtype=np.int64)
    for i, sub in scan.subs.items():
        if sub.min_size >= 0:
            lo[i], hi[i], ts_off[i] = sub.min_size, sub.max_size, sub.ts_offset
    good = (size - 2 >= lo[mid]) & (size - 2 <= hi[mid])
    if (bad := int(good.size - np.count_nonzero(good))) > 0:
        scan.damage["corrupt data message"] += bad
    at, mid = at[good], mid[good]
    has_ts = ts_off[mid] >= 0
    ts = np.zeros(at.size, dtype=np.uint64)
    if np.any(has_ts):
        first = at[has_ts] + 5 + ts_off[mid[has_ts]]  # 3 header + 2 msg_id
        raw = u8[first[:, None] + np.arange(8)]
        ts[has_ts] = raw.copy().view("<u8").ravel()
    ids, counts = np.unique(mid, return_counts=True)
    by_name: dict[str, list[tuple[int, int]]] = {}
    for i in ids.tolist():
        sub = scan.subs[i]
        by_name.setdefault(sub.name, []).append((sub.multi_id, i))
    order = np.argsort(mid, kind="stable")
    starts = np.searchsorted(mid[order], ids)
    span = dict(zip(ids.tolist(), zip(starts.tolist(), counts.tolist(), strict=True), strict=True))
    for name, inst in sorted(by_name.items()):
        _, first_id = min(inst)
        s0, c = span[first_id]
        raw_t = ts[order[s0 : s0 + c]]
        t = raw_t[raw_t > 0].astype(np.float64) * 1e-6
        rate = topic_rate(int(t.size), float(t.min()), float(t.max())) if t.size else math.nan
        scan.topics[name] = TopicStats(count=int(c), rate_hz=rate, instances=len(inst))


# ---------------------------------------------------------------------------------------
# pyulog, and the columns out of its arrays


def _pyulog(buf: bytes, notes: list[str], damage: Counter[str]) -> ULog | None:
    """pyulog over the bytes, its prints kept out of the caller's stdout; None (and a
    note) if it cannot read the file at all.

    That includes a file with an incompatible flag pyulog does not know: the ULog spec
    says a reader must refuse it (it may be a format change, not only a flipped bit).
    """
    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed):
            ulog = ULog(io.BytesIO(buf), message_name_filter_list=list(TOPICS))
    except Exception as exc:  # pyulog raises on what it cannot parse at all
        damage["unreadable (pyulog)"] += 1
        notes.append(f"pyulog could not read the file: {type(exc).__name__}: {exc}")
        return None
    lines = {ln.strip() for ln in printed.getvalue().splitlines() if ln.strip()}
    notes.extend(f"pyulog: {ln}" for ln in sorted(lines)[:5])
    if ulog.file_corruption and not damage:
        damage["corruption flagged by pyulog"] += 1  # something the framing pass missed
    return ulog


def _dataset(ulog: ULog, name: str) -> dict[str, NDArray[Any]] | None:
    """The data of a topic's first multi_id instance."""
    found = [d for d in ulog.data_list if d.name == name]
    if not found:
        return None
    data: dict[str, NDArray[Any]] = min(found, key=lambda d: d.multi_id).data
    return data


def _f(d: dict[str, NDArray[Any]], key: str) -> F64 | None:
    v = d.get(key)
    return None if v is None else np.asarray(v, dtype=np.float64)


def _time(d: dict[str, NDArray[Any]]) -> F64:
    return np.asarray(d["timestamp"], dtype=np.float64) * 1e-6


def _quat(d: dict[str, NDArray[Any]], key: str) -> tuple[F64, F64, F64] | None:
    """Euler angles from quaternion fields ``key[0..3]``; NaN where not a unit one."""
    q = [_f(d, f"{key}[{i}]") for i in range(4)]
    if any(c is None for c in q):
        return None
    w, x, y, z = (c for c in q if c is not None)
    roll, pitch, yaw = quat_to_euler(w, x, y, z)
    bad = ~quat_valid(w, x, y, z)
    for a in (roll, pitch, yaw):
        a[bad] = np.nan
    return roll, pitch, yaw


def _stream(source: str, d: dict[str, NDArray[Any]], cols: dict[str, F64 | None]) -> Stream | None:
    """A stream of these columns, None if the topic lacks any of them."""
    have = {k: v for k, v in cols.items() if v is not None}
    return Stream(source, _time(d), have) if len(have) == len(cols) else None


def _neg(v: F64 | None, valid: F64 | None = None) -> F64 | None:
    """Down to up; NaN where a validity flag says the value is not usable."""
    if v is None:
        return None
    out = -v
    if valid is not None:
        out[valid == 0] = np.nan
    return out


@dataclass
class _Parts:
    attitude: Stream | None = None
    held: list[Stream] = field(default_factory=list)
    armed: Stream | None = None
    modes: Stream | None = None
    streaming: Stream | None = None
    sources: dict[str, str] = field(default_factory=dict)


def _attitude(ulog: ULog, parts: _Parts) -> None:
    d = _dataset(ulog, "vehicle_attitude")
    e = _quat(d, "q") if d is not None else None
    if d is None or e is None:
        return
    parts.attitude = Stream(
        "vehicle_attitude", _time(d), dict(zip(("roll", "pitch", "yaw"), e, strict=True))
    )
    parts.sources["attitude"] = "vehicle_attitude"
    av = _dataset(ulog, "vehicle_angular_velocity")
    rates = None
    if av is not None:
        rates = _stream(
            "vehicle_angular_velocity", av, {k: _f(av, f"xyz[{i}]") for i, k in enumerate("pqr")}
        )
    if rates is None:  # logs before vehicle_angular_velocity (PX4 < v1.10)
        rates = _stream(
            "vehicle_attitude",
            d,
            {
                "p": _f(d, "rollspeed"),
                "q": _f(d, "pitchspeed"),
                "r": _f(d, "yawspeed"),
            },
        )
    if rates is not None:
        parts.held.append(rates)
        parts.sources["rates"] = rates.source


def _altitude(ulog: ULog, parts: _Parts, notes: list[str]) -> None:
    alt = None
    if (d := _dataset(ulog, "vehicle_local_position")) is not None:
        alt = _stream(
            "vehicle_local_position",
            d,
            {
                "z_m": _neg(_f(d, "z"), _f(d, "z_valid")),
                "vz_mps": _neg(_f(d, "vz"), _f(d, "v_z_valid")),
            },
        )
    if alt is None and (d := _dataset(ulog, "vehicle_global_position")) is not None:
        alt = _stream(
            "vehicle_global_position", d, {"z_m": _f(d, "alt"), "vz_mps": _neg(_f(d, "vel_d"))}
        )
    for name in ("vehicle_gps_position", "sensor_gps"):
        if alt is not None or (d := _dataset(ulog, name)) is None:
            continue
        z = _f(d, "altitude_msl_m")  # v1.14 on; before, alt in mm
        if z is None and (mm := _f(d, "alt")) is not None:
            z = mm * 1e-3
        fix = _f(d, "fix_type")
        if z is not None and fix is not None:
            z[fix < 3] = np.nan  # no 3D fix: no altitude
        alt = _stream(name, d, {"z_m": z, "vz_mps": _neg(_f(d, "vel_d_m_s"))})
    if alt is None:
        notes.append("no altitude topic (local, global position or GPS): z_m, vz_mps are NaN")
        return
    parts.held.append(alt)
    parts.sources["altitude"] = alt.source


def _setpoints(ulog: ULog, parts: _Parts) -> None:
    if (d := _dataset(ulog, "vehicle_attitude_setpoint")) is not None:
        cols: dict[str, F64] = {}
        e = _quat(d, "q_d")
        r, pt, y = (_f(d, f"{a}_body") for a in ("roll", "pitch", "yaw"))
        src = "vehicle_attitude_setpoint.q_d"
        if r is not None and pt is not None and y is not None:
            if e is None:  # PX4 before q_d
                e, src = (r, pt, y), "vehicle_attitude_setpoint.roll_body/pitch_body/yaw_body"
            else:  # q_d not set in a sample (older logs): its Euler fields
                for a, b in zip(e, (r, pt, y), strict=True):
                    bad = np.isnan(a)
                    a[bad] = b[bad]
        if e is not None:
            cols.update(zip(("sp_roll", "sp_pitch", "sp_yaw"), e, strict=True))
            parts.sources["attitude_setpoint"] = src
        thrust = _neg(_f(d, "thrust_body[2]"))  # FRD z: negative is up
        tsrc = "vehicle_attitude_setpoint.thrust_body[2]"
        if thrust is None:
            thrust, tsrc = _f(d, "thrust"), "vehicle_attitude_setpoint.thrust"
        if thrust is not None:
            cols["sp_thrust"] = thrust
            parts.sources["thrust_setpoint"] = tsrc
        if cols:
            parts.held.append(Stream("vehicle_attitude_setpoint", _time(d), cols))
    if (d := _dataset(ulog, "vehicle_rates_setpoint")) is not None:
        rsp = _stream(
            "vehicle_rates_setpoint",
            d,
            {
                "sp_p": _f(d, "roll"),
                "sp_q": _f(d, "pitch"),
                "sp_r": _f(d, "yaw"),
            },
        )
        if rsp is not None:
            parts.held.append(rsp)
            parts.sources["rate_setpoint"] = "vehicle_rates_setpoint"


def _actuators(ulog: ULog, parts: _Parts) -> None:
    """What the attitude and rate loops put out (normalised), and whether an offboard
    program was streaming setpoints."""
    if (d := _dataset(ulog, "actuator_controls_0")) is not None:
        act = _stream(
            "actuator_controls_0",
            d,
            {k: _f(d, f"control[{i}]") for i, k in enumerate(("act_roll", "act_pitch", "act_yaw"))}
            | {"act_thrust": _f(d, "control[3]")},
        )
        if act is not None:
            parts.held.append(act)
            parts.sources["actuators"] = "actuator_controls_0"
    elif (d := _dataset(ulog, "vehicle_torque_setpoint")) is not None:
        tq = _stream(
            "vehicle_torque_setpoint",
            d,
            {k: _f(d, f"xyz[{i}]") for i, k in enumerate(("act_roll", "act_pitch", "act_yaw"))},
        )
        if tq is not None:
            parts.held.append(tq)
            parts.sources["actuators"] = "vehicle_torque_setpoint"
            th = _dataset(ulog, "vehicle_thrust_setpoint")
            if th is not None and (z := _neg(_f(th, "xyz[2]"))) is not None:  # FRD: up is -z
                parts.held.append(Stream("vehicle_thrust_setpoint", _time(th), {"act_thrust": z}))
                parts.sources["actuators"] += "/vehicle_thrust_setpoint"
    if (d := _dataset(ulog, "offboard_control_mode")) is not None:
        t = _time(d)
        parts.streaming = Stream("offboard_control_mode", t, {"on": np.ones(t.size)})
        parts.sources["streaming"] = "offboard_control_mode"


def _status(ulog: ULog, parts: _Parts) -> dict[str, NDArray[Any]] | None:
    d = _dataset(ulog, "vehicle_status")
    if d is None:
        return None
    t = _time(d)
    if (arming := _f(d, "arming_state")) is not None:
        parts.armed = Stream(
            "vehicle_status", t, {"armed": (arming == ARMING_STATE_ARMED).astype(np.float64)}
        )
        parts.sources["armed"] = "vehicle_status.arming_state"
    if (nav := _f(d, "nav_state")) is not None:
        parts.modes = Stream("vehicle_status", t, {"mode": nav})
        parts.sources["modes"] = "vehicle_status.nav_state"
    return d


def _first(d: dict[str, NDArray[Any]] | None, key: str) -> int | None:
    if d is None or key not in d or len(d[key]) == 0:
        return None
    return int(d[key][0])


def _vehicle(ulog: ULog | None, status: dict[str, NDArray[Any]] | None) -> VehicleInfo:
    """PX4's vehicle: MAV_TYPE names the airframe class (also a boat, a UUV); is_vtol
    wins, since a VTOL's vehicle_type flips between rotary and fixed wing in flight."""
    params: dict[str, Any] = ulog.initial_parameters if ulog is not None else {}
    info: dict[str, Any] = ulog.msg_info_dict if ulog is not None else {}
    sys_name = str(info.get("sys_name", ""))
    autopilot = "px4" if not sys_name or "PX4" in sys_name.upper() else "unknown"
    mav_type = params.get("MAV_TYPE")
    vtype = _first(status, "vehicle_type")
    if vtype is None and (rw := _first(status, "is_rotary_wing")) is not None:
        vtype = 1 if rw else 2  # PX4 < v1.10
    is_vtol = bool(status is not None and "is_vtol" in status and np.any(status["is_vtol"]))
    detail = []
    kind = None
    if mav_type is not None:
        known = MAV_TYPE_VEHICLE.get(int(mav_type))
        detail.append(f"MAV_TYPE={int(mav_type)}" + (f" ({known[1]})" if known else ""))
        kind = known[0] if known else None
    if vtype is not None:
        detail.append(f"vehicle_type={vtype}")
        if kind is None:  # no MAV_TYPE, or one not in the table: vehicle_status's word
            kind = STATUS_VEHICLE_TYPE.get(vtype)
    if status is not None and "is_vtol" in status:
        detail.append(f"is_vtol={int(is_vtol)}")
    if is_vtol:
        kind = "vtol"
    version = ulog.get_version_info_str() if ulog is not None else None
    if sys_name:
        detail.append(f"{sys_name} {version}" if version else sys_name)
    sysid = params.get("MAV_SYS_ID")
    if sysid is None:
        sysid = _first(status, "system_id")
    return VehicleInfo(
        autopilot, kind or "unknown", " ".join(detail), int(sysid) if sysid is not None else None
    )


def _repair_header(buf: bytes, path: str | Path, damage: Counter[str], notes: list[str]) -> bytes:
    """Bytes pyulog can start on, or the format error for a file that is no ULog.

    A file whose first bytes are zeros (a zero-filled block, as an unflushed card leaves)
    or only a part of the header (cut short) is taken as a damaged ULog: a header is
    written in front and the rest read as far as it goes. Anything else is not a ULog.
    """
    head = buf[:_HEADER]
    if head.startswith(ULOG_MAGIC):
        return buf
    if not buf:
        raise wrong_format(path, head, "ulog", "unknown")
    if len(buf) < len(ULOG_MAGIC) and ULOG_MAGIC.startswith(buf):
        damage["truncated header"] += 1
        notes.append("the file ends inside the ULog header")
        return b""
    if buf[: len(ULOG_MAGIC)] == bytes(len(ULOG_MAGIC)):
        damage["bad header"] += 1
        notes.append("ULog header zero-filled: read as a damaged ULog")
        return ULOG_MAGIC + b"\x01" + bytes(8) + buf[_HEADER:]
    raise wrong_format(path, head, "ulog", detect_bytes(buf[:4096], len(buf)))


def read_ulog(path: str | Path, gap_s: float = 1.0) -> FlightLog:
    """Read a PX4 ULog file (whatever its name) into a :class:`FlightLog`.

    Sessions split at a clock reset or a hole longer than ``gap_s`` in vehicle_attitude.
    Damage is counted in ``FlightLog.damage`` and never raised; a file that is not a ULog
    raises :class:`~.detect.LogFormatError` naming it and its first bytes.
    """
    p = Path(path)
    buf = p.read_bytes()
    damage: Counter[str] = Counter()
    notes: list[str] = []
    buf = _repair_header(buf, p, damage, notes)
    ulog = None
    topics: dict[str, TopicStats] = {}
    if len(buf) < _HEADER:
        if buf:
            damage["truncated header"] += 1
            notes.append("the file ends inside the ULog header")
    else:
        scan = _scan(buf, _HEADER)
        damage.update(scan.damage)
        topics = scan.topics
        if scan.dropout_ms:
            notes.append(f"logger dropouts: {scan.dropout_ms} ms of data not written")
        ulog = _pyulog(buf, notes, damage)
    parts = _Parts()
    status = None
    if ulog is not None:
        _attitude(ulog, parts)
        _altitude(ulog, parts, notes)
        _setpoints(ulog, parts)
        _actuators(ulog, parts)
        status = _status(ulog, parts)
    vehicle = _vehicle(ulog, status)
    sessions = []
    if parts.attitude is None:
        notes.append("no vehicle_attitude with a quaternion: no sessions")
    else:
        sessions = build_sessions(
            parts.attitude,
            parts.held,
            armed=parts.armed,
            modes=parts.modes,
            mode_name=nav_state_name,
            streaming=parts.streaming,
            sources=parts.sources,
            gap_s=gap_s,
            damage=damage,
            notes=notes,
        )
    return finish(str(p), "ulog", vehicle, sessions, topics, damage, notes)
