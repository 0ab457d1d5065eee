"""ArduPilot DataFlash logs (``.bin``) into a :class:`~.flightlog.FlightLog`, through
pymavlink's DFReader.

What is read (fields by name from the log's own FMT messages; TimeUS timestamps, TimeMS
in logs older than TimeUS; units as ArduPilot's LogStructure and log docs give them):

=====================  ======================================================================
column                 message.field
=====================  ======================================================================
roll, pitch, yaw       ATT.Roll, Pitch, Yaw (deg; Yaw a 0..360 heading)
sp_roll/pitch/yaw      ATT.DesRoll, DesPitch, DesYaw (deg)
p, q, r                RATE.R, P, Y (deg/s, body axes)
sp_p, sp_q, sp_r       RATE.RDes, PDes, YDes (deg/s)
act_roll/pitch/yaw     RATE.ROut, POut, YOut (the rate loops' normalised outputs, -1..1),
act_thrust             RATE.AOut (the throttle out, 0..1)
z_m, vz_mps            CTUN.Alt (m), CTUN.CRt (cm/s); without CTUN.Alt (Plane, Rover)
                       BARO.Alt (m), BARO.CRt (m/s) of the first instance (I = 0)
sp_thrust              CTUN.ThO (0..1; Plane logs a percentage, divided by 100)
armed                  ARM.ArmState, EV.Id 10 (ARMED) / 11 (DISARMED)
modes                  MODE.ModeNum (else Mode), named by pymavlink's ArduPilot mode tables
vehicle                MSG "ArduCopter V4..." (etc.), VER.BU, PARM FRAME_CLASS, Q_ENABLE,
                       SYSID_THISMAV
=====================  ======================================================================

DFReader decodes the messages. The index it seeks by is built here (:func:`_scan`), not by
DFReader's own indexers: both of those stop for good at the first message of a type no FMT
defined, which in a damaged file drops everything after it, and neither counts what they
skip. DFReader's clock search is replaced too (it parses the whole file when the log has no
GPS); the log's own TimeUS is what the sessions use. Damage is counted, never raised.
"""

from __future__ import annotations

import contextlib
import io
import math
import struct
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.DFReader import DFReader_binary

from quadmrac_offboard.logs.detect import detect_bytes, wrong_format
from quadmrac_offboard.logs.flightlog import (
    F64,
    FlightLog,
    Stream,
    TopicStats,
    VehicleInfo,
    build_sessions,
    finish,
    topic_rate,
    wrap_pi,
)

HEAD = b"\xa3\x95"
FMT_TYPE = 0x80
FMT_LEN = 89  # 3 head + Type, Length (B), Name (4s), Format (16s), Columns (64s)
MESSAGES = ("ATT", "RATE", "CTUN", "BARO", "MODE", "ARM", "EV", "PARM", "MSG", "VER")
EV_ARMED, EV_DISARMED = 10, 11  # AP_Logger LogEvent
_DEG = math.pi / 180.0

# firmware -> (MAV_TYPE for pymavlink's mode table, vehicle type)
_FIRMWARE: dict[str, tuple[int, str]] = {
    "copter": (mavutil.mavlink.MAV_TYPE_QUADROTOR, "multirotor"),
    "plane": (mavutil.mavlink.MAV_TYPE_FIXED_WING, "fixed_wing"),
    "rover": (mavutil.mavlink.MAV_TYPE_GROUND_ROVER, "rover"),
    "sub": (mavutil.mavlink.MAV_TYPE_SUBMARINE, "submarine"),
    "blimp": (mavutil.mavlink.MAV_TYPE_AIRSHIP, "unknown"),
    "tracker": (mavutil.mavlink.MAV_TYPE_ANTENNA_TRACKER, "unknown"),
    "heli": (mavutil.mavlink.MAV_TYPE_HELICOPTER, "unknown"),
}
# the banner each firmware writes as its first MSG ("ArduCopter V4.5.1 (...)"), in the
# order they must be tried ("ArduRover" before its older name "Rover")
_BANNERS = (
    ("ArduCopter", "copter"),
    ("APM:Copter", "copter"),  # before 3.7
    ("ArduPlane", "plane"),
    ("APM:Plane", "plane"),
    ("ArduRover", "rover"),
    ("APMrover2", "rover"),
    ("Rover", "rover"),
    ("ArduSub", "sub"),
    ("Blimp", "blimp"),
    ("AntennaTracker", "tracker"),
)
# VER.BU (the build's vehicle type, AP_Vehicle)
_BUILD: dict[int, str] = {
    1: "rover",
    2: "copter",
    3: "plane",
    4: "tracker",
    7: "sub",
    12: "blimp",
    13: "heli",
}
_HELI_FRAME_CLASSES = {6: "HELI", 11: "HELI_DUAL", 13: "HELI_QUAD"}  # Copter FRAME_CLASS
_ROVER_FRAME_CLASSES = {1: "ROVER", 2: "BOAT", 3: "BALANCEBOT"}


# ---------------------------------------------------------------------------------------
# the index


@dataclass
class _Scan:
    offsets: list[list[int]]  # per message type, the offsets of its messages
    damage: Counter[str] = field(default_factory=Counter)
    pad_tail: int = 0  # 0x00 or 0xFF bytes after the last message (unwritten space)


def _scan(buf: bytes) -> _Scan:
    """Every well-formed message's offset, by type, and what is damaged.

    Lengths come from the FMT messages as they are met (FMT's own is fixed). Damage: a
    message cut by the end of the file ("truncated message"); a head of a type no FMT
    defined ("unknown message type"); bytes that are no message, skipped to the next head
    that is followed by another one ("bad framing" per stretch, "skipped bytes"); an FMT
    with an impossible length ("bad FMT").
    """
    n = len(buf)
    lengths = [0] * 256
    lengths[FMT_TYPE] = FMT_LEN
    offsets: list[list[int]] = [[] for _ in range(256)]
    scan = _Scan(offsets)
    dmg = scan.damage
    pos = 0
    while pos + 3 <= n:
        if buf[pos] == 0xA3 and buf[pos + 1] == 0x95:
            typ = buf[pos + 2]
            mlen = lengths[typ]
            if mlen:
                if pos + mlen > n:
                    dmg["truncated message"] += 1
                    pos = n
                    break
                if typ == FMT_TYPE:
                    ftype, flen = buf[pos + 3], buf[pos + 4]
                    if flen >= 3 and ftype != FMT_TYPE:
                        lengths[ftype] = flen
                    elif ftype != FMT_TYPE or flen != FMT_LEN:
                        dmg["bad FMT"] += 1
                offsets[typ].append(pos)
                pos += mlen
                continue
            dmg["unknown message type"] += 1
        # not a message here: on to the next head that another head follows
        start = pos
        while True:
            pos = buf.find(HEAD, pos + 1)
            if pos < 0 or pos + 3 > n:
                pos = n
                break
            mlen = lengths[buf[pos + 2]]
            nxt = pos + mlen
            if mlen and (nxt >= n or buf[nxt : nxt + 2] == HEAD):
                break
        if pos == n:  # nothing more in the file
            tail = buf[start:]
            if tail.count(tail[:1]) == len(tail) and tail[:1] in (b"\x00", b"\xff"):
                scan.pad_tail = len(tail)  # erased or unwritten space, not damage
                continue
        dmg["bad framing"] += 1
        dmg["skipped bytes"] += pos - start
    if 0 < n - pos < 3:
        dmg["truncated message"] += 1
    return scan


class _IndexedReader(DFReader_binary):  # type: ignore[misc]  # pymavlink has no stubs
    """DFReader_binary seeking by :func:`_scan`'s index, on the log's own TimeUS clock."""

    def __init__(self, path: str, offsets: list[list[int]]) -> None:
        self._scan_offsets = offsets
        super().__init__(path, zero_time_base=True)

    def init_arrays(self, progress_callback: Any = None) -> None:
        self._index()

    def init_arrays_fast(self, progress_callback: Any = None) -> None:
        self._index()

    def init_clock(self) -> None:
        self.init_clock_usec()  # TimeUS as it is (zero_time_base): no GPS search
        self._rewind(keep_messages=True)

    def _index(self) -> None:
        offsets = self._scan_offsets
        for ofs in offsets[FMT_TYPE]:  # DFReader's own FMT parsing builds its formats
            self.offset = ofs
            self.remaining = self.data_len - ofs
            self._parse_next()
        self.bad_formats: list[str] = []
        self.name_to_id = {}
        self.id_to_name = {}
        for typ, fmt in self.formats.items():
            if struct.calcsize(fmt.msg_struct) + 3 != fmt.len:
                self.bad_formats.append(fmt.name)  # its messages cannot be unpacked
                continue
            self.name_to_id[fmt.name] = typ
            self.id_to_name[typ] = fmt.name
        self.offsets = offsets
        self.counts = [len(o) for o in offsets]
        self._count = sum(self.counts)
        self.offset = 0


def _census(buf: bytes, reader: _IndexedReader) -> dict[str, TopicStats]:
    """Count and rate of every message type (of its first instance, where the type has an
    instance byte ``I`` or ``C`` right after TimeUS), and its number of instances."""
    u8 = np.frombuffer(buf, dtype=np.uint8)
    out: dict[str, TopicStats] = {}
    for typ, name in sorted(reader.id_to_name.items(), key=lambda kv: kv[1]):
        at = np.asarray(reader.offsets[typ], dtype=np.int64)
        if at.size == 0 or name == "FMT":
            continue
        fmt = reader.formats[typ]
        instances = 1
        timed = fmt.columns[:1] == ["TimeUS"] and fmt.format[:1] == "Q"
        if timed and len(fmt.columns) > 1 and fmt.columns[1] in ("I", "C") and fmt.format[1] == "B":
            inst = u8[at + 11]
            values = np.unique(inst)
            instances = int(values.size)
            at = at[inst == values[0]]
        rate = math.nan
        if timed:
            t = u8[(at + 3)[:, None] + np.arange(8)].copy().view("<u8").ravel()
            t_s = t[t > 0].astype(np.float64) * 1e-6
            if t_s.size:
                rate = topic_rate(int(t_s.size), float(t_s.min()), float(t_s.max()))
        out[name] = TopicStats(count=int(at.size), rate_hz=rate, instances=instances)
    return out


# ---------------------------------------------------------------------------------------
# messages to streams


@dataclass
class _Rows:
    """Values of one message type as read, in file order."""

    t: list[float] = field(default_factory=list)
    cols: dict[str, list[float]] = field(default_factory=dict)

    def add(self, t: float, values: dict[str, float]) -> None:
        self.t.append(t)
        for k, v in values.items():
            self.cols.setdefault(k, []).append(v)

    def first_instance(self) -> _Rows:
        """The rows of the lowest instance ``I`` (all of them if there is no ``I``)."""
        inst = self.cols.get("I")
        if inst is None or not inst:
            return self
        keep = np.asarray(inst) == np.nanmin(inst)
        return _Rows(
            np.asarray(self.t)[keep].tolist(),
            {k: np.asarray(v)[keep].tolist() for k, v in self.cols.items()},
        )

    def stream(self, source: str, scale: dict[str, tuple[str, float]]) -> Stream | None:
        """Columns renamed and scaled (``{"p": ("R", deg)}``), None if one is absent."""
        if not self.t:
            return None
        cols: dict[str, F64] = {}
        for out, (key, k) in scale.items():
            v = self.cols.get(key)
            if v is None:
                return None
            cols[out] = np.asarray(v, dtype=np.float64) * k
        return Stream(source, np.asarray(self.t, dtype=np.float64), cols)


def _num(m: Any, key: str) -> float:
    v = getattr(m, key, None)
    return float(v) if isinstance(v, int | float) else math.nan


def _time_s(m: Any) -> float:
    us = getattr(m, "TimeUS", None)
    if us is not None:
        return float(us) * 1e-6
    ms = getattr(m, "TimeMS", None)  # logs before TimeUS
    return float(ms) * 1e-3 if ms is not None else math.nan


@dataclass
class _Read:
    rows: dict[str, _Rows] = field(default_factory=lambda: {k: _Rows() for k in MESSAGES})
    arm_t: list[float] = field(default_factory=list)
    arm_v: list[float] = field(default_factory=list)
    mode_t: list[float] = field(default_factory=list)
    mode_v: list[int | str] = field(default_factory=list)
    params: dict[str, float] = field(default_factory=dict)
    banners: list[str] = field(default_factory=list)
    build: int | None = None


_FIELDS = {
    "ATT": ("Roll", "Pitch", "Yaw", "DesRoll", "DesPitch", "DesYaw"),
    "RATE": ("R", "P", "Y", "RDes", "PDes", "YDes", "ROut", "POut", "YOut", "AOut"),
    "CTUN": ("Alt", "CRt", "ThO"),
    "BARO": ("I", "Alt", "CRt"),
}


def _read_messages(reader: _IndexedReader, damage: Counter[str], notes: list[str]) -> _Read:
    """The messages the columns come from, in file order; if pymavlink fails on one,
    what was read before it (the failure counted and noted)."""
    out = _Read()
    try:
        _read_into(reader, out)
    except Exception as exc:  # a damaged message DFReader did not expect
        damage["unreadable message (pymavlink)"] += 1
        notes.append(f"pymavlink stopped at offset {reader.offset}: {type(exc).__name__}: {exc}")
    return out


def _read_into(reader: _IndexedReader, out: _Read) -> None:
    wanted = {t for t in MESSAGES if t in reader.name_to_id}
    while (m := reader.recv_match(type=wanted, strict=True)) is not None:
        typ = m.get_type()
        t = _time_s(m)
        if typ in _FIELDS:
            have = m.get_fieldnames()
            out.rows[typ].add(t, {k: _num(m, k) for k in _FIELDS[typ] if k in have})
        elif typ == "MODE":
            num = getattr(m, "ModeNum", None)
            mode = num if num is not None else getattr(m, "Mode", None)
            if isinstance(mode, int | str):
                out.mode_t.append(t)
                out.mode_v.append(mode)
        elif typ == "ARM":
            out.arm_t.append(t)
            out.arm_v.append(1.0 if _num(m, "ArmState") > 0 else 0.0)
        elif typ == "EV":
            ev = _num(m, "Id")
            if ev in (EV_ARMED, EV_DISARMED):
                out.arm_t.append(t)
                out.arm_v.append(1.0 if ev == EV_ARMED else 0.0)
        elif typ == "PARM":
            name = getattr(m, "Name", None)
            if isinstance(name, str):
                out.params[name] = _num(m, "Value")
        elif typ == "MSG":
            text = getattr(m, "Message", None)
            if isinstance(text, str) and len(out.banners) < 50:
                out.banners.append(text)
        elif typ == "VER" and out.build is None:
            bu = _num(m, "BU")
            out.build = int(bu) if math.isfinite(bu) else None


def _firmware(r: _Read) -> tuple[str | None, str]:
    """Which ArduPilot firmware wrote the log, and the evidence."""
    for text in r.banners:
        for banner, fw in _BANNERS:
            if text.startswith(banner) or f" {banner} " in f" {text} ":
                return fw, text.strip()
    if r.build is not None and r.build in _BUILD:
        return _BUILD[r.build], f"VER.BU={r.build}"
    return None, ""


def _vehicle(r: _Read) -> tuple[VehicleInfo, int | None]:
    """Vehicle type, and the MAV_TYPE whose mode names the log's MODE numbers are."""
    fw, evidence = _firmware(r)
    detail = [evidence] if evidence else []
    fc = r.params.get("FRAME_CLASS")
    kind = "unknown"
    if fw is not None:
        kind = _FIRMWARE[fw][1]
    if fc is not None and math.isfinite(fc):
        detail.append(f"FRAME_CLASS={int(fc)}")
        if fw == "copter" and int(fc) in _HELI_FRAME_CLASSES:
            fw, kind = "heli", "unknown"  # a helicopter: not a multirotor
            detail.append(f"({_HELI_FRAME_CLASSES[int(fc)]})")
        elif fw == "rover" and int(fc) in _ROVER_FRAME_CLASSES:
            detail.append(f"({_ROVER_FRAME_CLASSES[int(fc)]})")
    q = r.params.get("Q_ENABLE")
    if fw == "plane" and q is not None:
        detail.append(f"Q_ENABLE={int(q)}")
        if q >= 1:
            kind = "vtol"  # a QuadPlane
    mav_type = _FIRMWARE[fw][0] if fw is not None else None
    if mav_type is not None:
        detail.append(f"MAV_TYPE={mav_type}")
    sysid = r.params.get("SYSID_THISMAV")
    autopilot = "ardupilot" if fw is not None or r.params else "unknown"
    info = VehicleInfo(
        autopilot=autopilot,
        vehicle_type=kind,
        detail=" ".join(detail),
        sysid=int(sysid) if sysid is not None and math.isfinite(sysid) else None,
    )
    return info, mav_type


def _mode_names(r: _Read, mav_type: int | None) -> tuple[Stream | None, Callable[[int], str]]:
    """MODE as a stream of codes into a list of names (numbers named by the firmware's
    table; older logs that log the name itself keep it)."""
    table: dict[int, str] = {}
    if mav_type is not None:
        table = mavutil.mode_mapping_bynumber(mav_type) or {}
    names: list[str] = []
    codes: list[float] = []
    for v in r.mode_v:
        name = v.upper() if isinstance(v, str) else table.get(v, f"MODE_{v}")
        if name not in names:
            names.append(name)
        codes.append(float(names.index(name)))
    if not codes:
        return None, str
    stream = Stream("MODE", np.asarray(r.mode_t, dtype=np.float64), {"mode": np.asarray(codes)})
    return stream, names.__getitem__


def _streams(
    r: _Read, fw_plane: bool, notes: list[str]
) -> tuple[Stream | None, list[Stream], dict[str, str]]:
    sources: dict[str, str] = {}
    held: list[Stream] = []
    att = r.rows["ATT"].stream(
        "ATT", {"roll": ("Roll", _DEG), "pitch": ("Pitch", _DEG), "yaw": ("Yaw", _DEG)}
    )
    if att is not None:
        sources["attitude"] = "ATT"
        # no redundancy in ATT to catch a flipped bit (a quaternion's norm does in ULog):
        # an angle out of its range marks the sample invalid (NaN, dropped and counted)
        c = att.cols
        bad = (np.abs(c["roll"]) > math.pi) | (np.abs(c["pitch"]) > math.pi / 2 + 1e-6)
        bad |= np.abs(c["yaw"]) > 2 * math.pi
        c["roll"][bad] = np.nan
        c["yaw"] = wrap_pi(c["yaw"])
    sp = r.rows["ATT"].stream(
        "ATT",
        {"sp_roll": ("DesRoll", _DEG), "sp_pitch": ("DesPitch", _DEG), "sp_yaw": ("DesYaw", _DEG)},
    )
    if sp is not None:
        sp.cols["sp_yaw"] = wrap_pi(sp.cols["sp_yaw"])
        held.append(sp)
        sources["attitude_setpoint"] = "ATT.DesRoll/DesPitch/DesYaw"
    rates = r.rows["RATE"].stream("RATE", {"p": ("R", _DEG), "q": ("P", _DEG), "r": ("Y", _DEG)})
    if rates is not None:
        held.append(rates)
        sources["rates"] = "RATE"
    rsp = r.rows["RATE"].stream(
        "RATE", {"sp_p": ("RDes", _DEG), "sp_q": ("PDes", _DEG), "sp_r": ("YDes", _DEG)}
    )
    if rsp is not None:
        held.append(rsp)
        sources["rate_setpoint"] = "RATE.RDes/PDes/YDes"
    act = r.rows["RATE"].stream(
        "RATE",
        {
            "act_roll": ("ROut", 1.0),
            "act_pitch": ("POut", 1.0),
            "act_yaw": ("YOut", 1.0),
            "act_thrust": ("AOut", 1.0),
        },
    )
    if act is not None:
        held.append(act)
        sources["actuators"] = "RATE.ROut/POut/YOut/AOut"
    ctun = r.rows["CTUN"]
    alt = ctun.stream("CTUN", {"z_m": ("Alt", 1.0), "vz_mps": ("CRt", 0.01)})  # CRt in cm/s
    if alt is None:
        alt = ctun.stream("CTUN", {"z_m": ("Alt", 1.0)})
    if alt is None:
        baro = r.rows["BARO"].first_instance()
        alt = baro.stream("BARO", {"z_m": ("Alt", 1.0), "vz_mps": ("CRt", 1.0)})  # CRt in m/s
        alt = alt or baro.stream("BARO", {"z_m": ("Alt", 1.0)})
        if alt is not None and "I" in baro.cols:
            alt = Stream(f"BARO[{int(np.nanmin(baro.cols['I']))}]", alt.t_s, alt.cols)
    if alt is not None:
        held.append(alt)
        sources["altitude"] = alt.source
    else:
        notes.append("no altitude (CTUN.Alt or BARO.Alt): z_m, vz_mps are NaN")
    thr = ctun.stream("CTUN", {"sp_thrust": ("ThO", 0.01 if fw_plane else 1.0)})
    if thr is not None:
        held.append(thr)
        sources["thrust_setpoint"] = "CTUN.ThO"
    return att, held, sources


def read_dataflash(path: str | Path, gap_s: float = 1.0) -> FlightLog:
    """Read an ArduPilot DataFlash log (whatever its name) into a :class:`FlightLog`.

    Sessions split at a clock reset or a hole longer than ``gap_s`` in ATT. Damage is
    counted in ``FlightLog.damage`` and never raised; a file that is not a DataFlash log
    raises :class:`~.detect.LogFormatError` naming it and its first bytes.
    """
    p = Path(path)
    buf = p.read_bytes()
    damage: Counter[str] = Counter()
    notes: list[str] = []
    if not buf:
        raise wrong_format(p, buf, "dataflash", "unknown")
    if not buf.startswith(HEAD):
        if buf[:16].count(0) == len(buf[:16]):  # a zero-filled first block
            damage["bad header"] += 1
            notes.append("the file starts zero-filled: read as a damaged DataFlash log")
        elif HEAD.startswith(buf[:2]) and len(buf) < 3:
            damage["truncated message"] += 1
        else:
            raise wrong_format(p, buf[:16], "dataflash", detect_bytes(buf[:4096], len(buf)))
    scan = _scan(buf)
    damage.update(scan.damage)
    if scan.pad_tail:
        notes.append(f"{scan.pad_tail} blank bytes after the last message (unwritten space)")
    if len(buf) < 3:
        return finish(
            str(p), "dataflash", VehicleInfo("unknown", "unknown", "", None), [], {}, damage, notes
        )
    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(printed):
            reader = _IndexedReader(str(p), scan.offsets)
            try:
                r = _read_messages(reader, damage, notes)
                topics = _census(buf, reader)
            finally:
                reader.close()
    except Exception as exc:  # DFReader could not even index its formats
        damage["unreadable (pymavlink)"] += 1
        notes.append(f"pymavlink could not read the file: {type(exc).__name__}: {exc}")
        return finish(str(p), "dataflash", _vehicle(_Read())[0], [], {}, damage, notes)
    for name in reader.bad_formats:
        damage["bad FMT"] += 1
        notes.append(f"FMT of {name} does not match its length: its messages are skipped")
    lines = {ln.strip() for ln in printed.getvalue().splitlines() if ln.strip()}
    notes.extend(f"pymavlink: {ln}" for ln in sorted(lines)[:5])
    vehicle, mav_type = _vehicle(r)
    if vehicle.autopilot != "ardupilot":
        notes.append("no ArduPilot banner, VER or PARM: units assumed as ArduPilot's")
    att, held, sources = _streams(r, mav_type == mavutil.mavlink.MAV_TYPE_FIXED_WING, notes)
    modes, mode_name = _mode_names(r, mav_type)
    armed = None
    if r.arm_t:
        armed = Stream("ARM/EV", np.asarray(r.arm_t), {"armed": np.asarray(r.arm_v)})
        sources["armed"] = "ARM.ArmState/EV.Id"
    if modes is not None:
        sources["modes"] = "MODE"
    sessions = []
    if att is None:
        notes.append("no ATT messages: no sessions")
    else:
        sessions = build_sessions(
            att,
            held,
            armed=armed,
            modes=modes,
            mode_name=mode_name,
            sources=sources,
            gap_s=gap_s,
            damage=damage,
            notes=notes,
        )
    return finish(str(p), "dataflash", vehicle, sessions, topics, damage, notes)
