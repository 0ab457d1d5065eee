"""MAVLink telemetry logs (tlogs) into a :class:`~.flightlog.FlightLog`, vectorised.

The records come from :func:`~.tlog_reader.read_tlog` (damage counted there, never
raised); each message type is decoded at once (:meth:`~.tlog_reader.Records.fields`) with
the fullest dialect pymavlink ships, so nothing here loops over frames in Python.

Which vehicle: ``sysid``'s ATTITUDE source if given, else the first system whose heartbeat
is an autopilot's (``common/px4.is_autopilot``, as the flight recognises one) among those
that send ATTITUDE, else whoever sent the first ATTITUDE. Its component id is kept: an
onboard computer often shares the vehicle's system id.

=====================  ======================================================================
column                 message.field (the chosen vehicle's unless said otherwise)
=====================  ======================================================================
t_s                    ATTITUDE.time_boot_ms (the vehicle's clock; a step back is a reboot)
roll, pitch, yaw       ATTITUDE.roll, pitch, yaw
p, q, r                ATTITUDE.rollspeed, pitchspeed, yawspeed
z_m, vz_mps            LOCAL_POSITION_NED.z, vz (negated), else GLOBAL_POSITION_INT
                       .relative_alt (mm), -vz (cm/s), else ALTITUDE.altitude_relative (no vz):
                       per sample, the best source heard so far
sp_roll/pitch/yaw,     ATTITUDE_TARGET of the vehicle's system, or SET_ATTITUDE_TARGET sent to
sp_thrust, sp_p/q/r    it (target_system 0 or the vehicle), whichever came last: q as Euler
                       angles, thrust, body rates; NaN where type_mask says "ignore"
act_roll/pitch/yaw,    ACTUATOR_CONTROL_TARGET of the vehicle, or SET_ACTUATOR_CONTROL_TARGET
act_thrust             sent to it, controls[0..3] of group 0
armed                  HEARTBEAT.base_mode & SAFETY_ARMED
modes                  HEARTBEAT.custom_mode, named for PX4 (common/px4.py) or ArduPilot
                       (pymavlink's mode tables by MAV_TYPE)
streaming              from the first SET_ATTITUDE_TARGET / SET_ACTUATOR_CONTROL_TARGET sent
                       to the vehicle in the session
=====================  ======================================================================

Every held column is the latest value *in file order* before the attitude sample, as the
controller saw it when it stepped on that sample (a setpoint carries no vehicle time, and a
LOCAL_POSITION_NED of the same instant that arrived after the ATTITUDE was not yet known).
Sessions split at a reboot (time_boot_ms going back) or a hole longer than ``gap_s``;
a session holds only what was recorded after the previous session's last attitude sample.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import all as dialect

from quadmrac_offboard.common import px4
from quadmrac_offboard.logs.flightlog import (
    F64,
    HELD_COLUMNS,
    FlightLog,
    Session,
    Stream,
    TopicStats,
    VehicleInfo,
    _clean,
    _plausible,
    finish,
    quat_to_euler,
    quat_valid,
    topic_rate,
    wrap_pi,
)
from quadmrac_offboard.logs.tlog_reader import Records, TlogReport, read_tlog
from quadmrac_offboard.logs.tlog_scan import SC_COMPID, SC_MSGID, SC_SYSID, SC_T_US
from quadmrac_offboard.logs.ulog import MAV_TYPE_VEHICLE

D = dialect
I64 = NDArray[np.int64]
AUTOPILOT_WORD = {D.MAV_AUTOPILOT_PX4: "px4", D.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot"}
_IGNORE_ATT = D.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
_IGNORE_THRUST = D.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
_IGNORE_RATES = (
    D.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
    D.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
    D.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
)
_SETPOINTS_TO = (D.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, D.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET)


def message_name(msgid: int) -> str:
    cls = D.mavlink_map.get(msgid)
    return str(cls.msgname) if cls is not None else f"MSG_{msgid}"


def _decode(buf: bytes, recs: Records, cls: Any) -> tuple[I64, np.ndarray, np.ndarray]:
    """(positions in the record table, those rows, the payloads) of one message type."""
    pos = np.flatnonzero(recs.table[:, SC_MSGID] == cls.id)
    head, data = recs.fields(buf, cls)
    return pos, head, data


def choose_vehicle(buf: bytes, recs: Records, sysid: int | None) -> tuple[int, int] | None:
    """(sysid, compid) of the vehicle: ``sysid``'s attitude source, else the first
    autopilot heartbeat's system among the ATTITUDE sources, else the first ATTITUDE's."""
    t = recs.table
    att = t[t[:, SC_MSGID] == D.MAVLINK_MSG_ID_ATTITUDE]
    if not len(att):
        return None
    pairs = att[:, SC_SYSID] * 256 + att[:, SC_COMPID]
    _, first = np.unique(pairs, return_index=True)
    sources = [(int(p) >> 8, int(p) & 0xFF) for p in pairs[np.sort(first)]]
    if sysid is not None:
        return next((s for s in sources if s[0] == sysid), None)
    _, head, hb = _decode(buf, recs, D.MAVLink_heartbeat_message)
    hb_pairs = head[:, SC_SYSID] * 256 + head[:, SC_COMPID]
    cand = np.isin(hb_pairs, pairs)
    # the flight's own test of a heartbeat, once per (autopilot, type) seen
    kinds = {(int(a), int(b)) for a, b in zip(hb["autopilot"][cand], hb["type"][cand], strict=True)}
    ok = {k for k in kinds if px4.is_autopilot(SimpleNamespace(autopilot=k[0], type=k[1]))}
    for i in np.flatnonzero(cand):
        if (int(hb["autopilot"][i]), int(hb["type"][i])) in ok:
            p = int(hb_pairs[i])
            return (p >> 8, p & 0xFF)
    return sources[0]


def _hold(
    pos: I64, cols: dict[str, F64], at: I64, after: int
) -> tuple[dict[str, F64], NDArray[np.bool_]]:
    """Each column's latest value recorded before each of the rows ``at`` (and after row
    ``after``): NaN where there is none. ``pos`` is sorted."""
    k = np.searchsorted(pos, at, side="left") - 1
    ok = k >= 0
    ok[ok] = pos[k[ok]] > after
    out = {}
    for name, v in cols.items():
        col = np.full(at.shape, np.nan)
        col[ok] = v[k[ok]]
        out[name] = col
    return out, ok


class _Source:
    """One held stream: its records' positions (sorted) and float columns."""

    def __init__(self, name: str, pos: I64, cols: dict[str, F64]) -> None:
        order = np.argsort(pos, kind="stable")
        self.name = name
        self.pos = pos[order]
        self.cols = {k: np.asarray(v, dtype=np.float64)[order] for k, v in cols.items()}

    @staticmethod
    def merge(name: str, parts: list[_Source]) -> _Source:
        keys = list(parts[0].cols)
        return _Source(
            name,
            np.concatenate([p.pos for p in parts]),
            {k: np.concatenate([p.cols[k] for p in parts]) for k in keys},
        )

    def __len__(self) -> int:
        return int(self.pos.size)


def _euler_target(data: np.ndarray) -> dict[str, F64]:
    """ATTITUDE_TARGET / SET_ATTITUDE_TARGET payloads as setpoint columns (NaN where the
    type mask says a part is to be ignored, or q is no unit quaternion)."""
    q = data["q"].astype(np.float64)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll, pitch, yaw = quat_to_euler(w, x, y, z)
    mask = data["type_mask"].astype(np.int64)
    bad = ~quat_valid(w, x, y, z) | (mask & _IGNORE_ATT != 0)
    for a in (roll, pitch, yaw):
        a[bad] = np.nan
    thrust = data["thrust"].astype(np.float64)
    thrust[mask & _IGNORE_THRUST != 0] = np.nan
    out = {"sp_roll": roll, "sp_pitch": pitch, "sp_yaw": yaw, "sp_thrust": thrust}
    for key, field_name, bit in zip(
        ("sp_p", "sp_q", "sp_r"),
        ("body_roll_rate", "body_pitch_rate", "body_yaw_rate"),
        _IGNORE_RATES,
        strict=True,
    ):
        v = data[field_name].astype(np.float64)
        v[mask & bit != 0] = np.nan
        out[key] = v
    return out


def _actuators(data: np.ndarray) -> dict[str, F64]:
    c = data["controls"].astype(np.float64)
    return {k: c[:, i] for i, k in enumerate(("act_roll", "act_pitch", "act_yaw", "act_thrust"))}


def _armed(base_mode: np.ndarray) -> F64:
    """1.0 where a heartbeat says armed: the flight's own test, once per value seen."""
    values, inverse = np.unique(base_mode, return_inverse=True)
    armed = [px4.is_armed(SimpleNamespace(base_mode=int(v))) for v in values.tolist()]
    return np.asarray(armed, dtype=np.float64)[inverse]


def _mode_namer(autopilot: int | None, mav_type: int | None) -> Any:
    if autopilot == D.MAV_AUTOPILOT_PX4:
        return lambda c: px4.mode_name(px4.mode_of(c))
    if autopilot == D.MAV_AUTOPILOT_ARDUPILOTMEGA and mav_type is not None:
        from pymavlink import mavutil

        table = mavutil.mode_mapping_bynumber(mav_type) or {}
        return lambda c: table.get(c, f"MODE_{c}")
    return lambda c: f"MODE_{c}"


def _vehicle(vs: int, vc: int, hb: np.ndarray) -> tuple[VehicleInfo, int | None, int | None]:
    """What the vehicle's own heartbeats say it is (their first one)."""
    if not len(hb):
        info = VehicleInfo("unknown", "unknown", f"no HEARTBEAT from {vs}/{vc}", vs, vc)
        return info, None, None
    ap, typ = int(hb["autopilot"][0]), int(hb["type"][0])
    known = MAV_TYPE_VEHICLE.get(typ)
    ap_name = D.enums["MAV_AUTOPILOT"][ap].name if ap in D.enums["MAV_AUTOPILOT"] else str(ap)
    detail = f"MAV_TYPE={typ}" + (f" ({known[1]})" if known else "") + f" {ap_name}"
    kind = known[0] if known else "unknown"
    info = VehicleInfo(AUTOPILOT_WORD.get(ap, "unknown"), kind, detail, vs, vc)
    return info, ap, typ


def _census(
    recs: Records, vehicle: tuple[int, int] | None, sessions: list[tuple[I64, F64]]
) -> dict[str, TopicStats]:
    """Per message type: count and rate of its first instance (the vehicle's, where it
    sends it; else the first source heard), and its number of sources.

    Rates are on the vehicle's clock: each record takes the time of the latest attitude
    sample before it in its session, and a type's rate is its samples less one per session
    over the time they span. The record stamps are the wall clock of whoever wrote the log
    (a lockstep simulation runs many times faster than it); without sessions they are all
    there is.
    """
    t = recs.table
    out: dict[str, TopicStats] = {}
    if not len(t):
        return out
    pair = t[:, SC_SYSID] * 256 + t[:, SC_COMPID]
    mine = vehicle[0] * 256 + vehicle[1] if vehicle is not None else -1
    if sessions:
        att_rows = np.concatenate([rows for rows, _ in sessions])
        att_t = np.concatenate([tt for _, tt in sessions])
        sid = np.concatenate([np.full(rows.size, i) for i, (rows, _) in enumerate(sessions)])
        k = np.searchsorted(att_rows, np.arange(len(t)), side="right") - 1
        inside = k >= 0
        # a record after a session's last sample belongs to no session
        last = np.concatenate([[rows[-1]] for rows, _ in sessions])
        inside[inside] &= np.flatnonzero(inside) <= last[sid[k[inside]]]
        rec_t = np.where(inside, att_t[np.maximum(k, 0)], np.nan)
        rec_s = np.where(inside, sid[np.maximum(k, 0)], -1)
    order = np.argsort(t[:, SC_MSGID], kind="stable")
    ids, starts, counts = np.unique(t[order, SC_MSGID], return_index=True, return_counts=True)
    for mid, s0, c in zip(ids.tolist(), starts.tolist(), counts.tolist(), strict=True):
        sel = order[s0 : s0 + c]
        p = pair[sel]
        srcs = np.unique(p)
        first = sel[p == (mine if mine in srcs else int(p[0]))]
        if sessions:
            n_gaps, span = 0, 0.0
            for i in np.unique(rec_s[first]):
                if i < 0:
                    continue
                ts = rec_t[first][rec_s[first] == i]
                n_gaps += ts.size - 1
                span += float(ts.max() - ts.min())
            rate = n_gaps / span if n_gaps > 0 and span > 0 else math.nan
        else:
            ts = t[first, SC_T_US].astype(np.float64) * 1e-6
            rate = topic_rate(int(ts.size), float(ts.min()), float(ts.max()))
        out[message_name(mid)] = TopicStats(int(first.size), rate, int(srcs.size))
    return dict(sorted(out.items()))


def read_tlog_log(path: str | Path, sysid: int | None = None, gap_s: float = 1.0) -> FlightLog:
    """Read a tlog (whatever its name) into a :class:`FlightLog`: the chosen vehicle's
    sessions, the census of every message type, the reader's report."""
    buf, recs, report = read_tlog(path)
    return tlog_flightlog(str(path), buf, recs, report, sysid, gap_s)


def tlog_flightlog(
    path: str,
    buf: bytes,
    recs: Records,
    report: TlogReport,
    sysid: int | None = None,
    gap_s: float = 1.0,
) -> FlightLog:
    """:func:`read_tlog_log` on records already read."""
    damage: Counter[str] = Counter(report.skipped)
    if report.skipped_bytes:
        damage["skipped bytes"] += report.skipped_bytes
    notes: list[str] = []
    if report.time_backwards:
        notes.append(f"record stamps went back {report.time_backwards} times (kept in file order)")
    if report.shared_timestamp:
        notes.append(f"{report.shared_timestamp} frames shared a record's timestamp")
    if report.signed_unverified:
        notes.append(f"{report.signed_unverified} signed frames (no key: not verified)")
    vehicle = choose_vehicle(buf, recs, sysid)
    reader = report.as_dict()
    if vehicle is None:
        what = f"from system {sysid}" if sysid is not None else "at all"
        notes.append(f"no ATTITUDE {what}: no sessions")
        info = VehicleInfo("unknown", "unknown", "", sysid)
        return finish(path, "tlog", info, [], _census(recs, None, []), damage, notes, reader)
    vs, vc = vehicle
    others = sorted({s for (s, _c) in report.systems} - {vs})
    if others:
        notes.append(f"also in the log: system(s) {', '.join(map(str, others))} (not replayed)")
    tab = recs.table
    me = (tab[:, SC_SYSID] == vs) & (tab[:, SC_COMPID] == vc)

    def own(pos: I64) -> NDArray[np.bool_]:
        return me[pos]

    # the vehicle's attitude: the sessions' time base
    pos, _, a = _decode(buf, recs, D.MAVLink_attitude_message)
    keep = own(pos)
    pos, a = pos[keep], a[keep]
    att = Stream(
        "ATTITUDE",
        a["time_boot_ms"].astype(np.float64) * 1e-3,
        {
            "roll": a["roll"].astype(np.float64),
            "pitch": a["pitch"].astype(np.float64),
            "yaw": a["yaw"].astype(np.float64),
            "row": pos.astype(np.float64),  # exact: far below 2**53
        },
    )
    rates = _plausible(
        Stream(
            "ATTITUDE",
            att.t_s,
            {
                "p": a["rollspeed"].astype(np.float64),
                "q": a["pitchspeed"].astype(np.float64),
                "r": a["yawspeed"].astype(np.float64),
            },
        ),
        damage,
    )
    att = Stream(att.source, att.t_s, {**att.cols, **rates.cols})
    # An ATTITUDE sent again for the same instant (a vehicle answering a command) is the
    # one the controller flew on: of a run of equal times keep the last, not the first.
    again = np.concatenate((att.t_s[1:] == att.t_s[:-1], [False]))
    if again.any():
        damage["repeated timestamp"] += int(np.count_nonzero(again))
        att = Stream(att.source, att.t_s[~again], {k: v[~again] for k, v in att.cols.items()})
    clean = _clean(att, damage, strict=True, zero_time_valid=True)
    c = clean.cols
    ok = np.isfinite(c["roll"]) & np.isfinite(c["pitch"]) & np.isfinite(c["yaw"])
    if (bad := int(ok.size - np.count_nonzero(ok))) > 0:
        damage["invalid attitude sample"] += bad
    t_att, epoch = clean.t[ok], clean.epoch[ok]
    cols = {k: v[ok] for k, v in c.items()}
    rows = cols.pop("row").astype(np.int64)

    # everything else, in file order
    sources: dict[str, _Source] = {}
    pos, _, m = _decode(buf, recs, D.MAVLink_local_position_ned_message)
    k = own(pos)
    sources["LOCAL_POSITION_NED"] = _Source(
        "LOCAL_POSITION_NED",
        pos[k],
        {"z_m": -m["z"][k].astype(np.float64), "vz_mps": -m["vz"][k].astype(np.float64)},
    )
    pos, _, m = _decode(buf, recs, D.MAVLink_global_position_int_message)
    k = own(pos)
    sources["GLOBAL_POSITION_INT"] = _Source(
        "GLOBAL_POSITION_INT.relative_alt",
        pos[k],
        {"z_m": m["relative_alt"][k] / 1000.0, "vz_mps": -m["vz"][k] / 100.0},
    )
    pos, _, m = _decode(buf, recs, D.MAVLink_altitude_message)
    k = own(pos)
    sources["ALTITUDE"] = _Source(
        "ALTITUDE.altitude_relative",
        pos[k],
        {"z_m": m["altitude_relative"][k].astype(np.float64), "vz_mps": np.full(k.sum(), np.nan)},
    )
    pos, head, m = _decode(buf, recs, D.MAVLink_attitude_target_message)
    k = head[:, SC_SYSID] == vs
    tgt = [_Source("ATTITUDE_TARGET", pos[k], _euler_target(m[k]))]
    pos_sa, _, m = _decode(buf, recs, D.MAVLink_set_attitude_target_message)
    to_me_sa = np.isin(m["target_system"], (0, vs))
    tgt.append(_Source("SET_ATTITUDE_TARGET", pos_sa[to_me_sa], _euler_target(m[to_me_sa])))
    sources["target"] = _Source.merge("/".join(s.name for s in tgt if len(s)), tgt)
    pos, _, m = _decode(buf, recs, D.MAVLink_actuator_control_target_message)
    k = own(pos) & (m["group_mlx"] == 0)
    act = [_Source("ACTUATOR_CONTROL_TARGET", pos[k], _actuators(m[k]))]
    pos_sc, _, m = _decode(buf, recs, D.MAVLink_set_actuator_control_target_message)
    to_me_sc = np.isin(m["target_system"], (0, vs))
    k = to_me_sc & (m["group_mlx"] == 0)
    act.append(_Source("SET_ACTUATOR_CONTROL_TARGET", pos_sc[k], _actuators(m[k])))
    sources["actuators"] = _Source.merge("/".join(s.name for s in act if len(s)), act)
    for key in ("target", "actuators"):
        s = sources[key]
        checked = _plausible(Stream(s.name, s.pos.astype(np.float64), s.cols), damage)
        sources[key] = _Source(s.name, s.pos, checked.cols)
    streaming = np.sort(np.concatenate([pos_sa[to_me_sa], pos_sc[to_me_sc]]))
    pos, _, hb = _decode(buf, recs, D.MAVLink_heartbeat_message)
    k = own(pos)
    hb_pos, hb = pos[k], hb[k]
    info, autopilot, mav_type = _vehicle(vs, vc, hb)
    namer = _mode_namer(autopilot, mav_type)
    beats = _Source(
        "HEARTBEAT",
        hb_pos,
        {
            "armed": _armed(hb["base_mode"]),
            "mode": hb["custom_mode"].astype(np.float64),
        },
    )
    alt_order = ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ALTITUDE")
    if not any(len(sources[a]) for a in alt_order):
        notes.append(
            "no altitude (LOCAL_POSITION_NED, GLOBAL_POSITION_INT or ALTITUDE): z_m, vz_mps NaN"
        )

    # sessions: cut at a reboot or a hole longer than gap_s
    sessions: list[Session] = []
    clocks: list[tuple[I64, F64]] = []  # each session's attitude rows and times
    cut = np.flatnonzero((np.diff(epoch) != 0) | (np.diff(t_att) > gap_s)) + 1
    bounds = np.concatenate(([0], cut, [t_att.size])).astype(np.int64)
    after = -1  # a session holds only what came after the previous one's last sample
    for lo, hi in itertools.pairwise(bounds.tolist()):
        if hi - lo < 2:
            damage["isolated attitude sample"] += hi - lo
            after = int(rows[hi - 1]) if hi > lo else after
            continue
        at = rows[lo:hi]
        held = {name: np.full(at.shape, np.nan) for name in HELD_COLUMNS}
        for name in ("p", "q", "r"):
            held[name] = cols[name][lo:hi].copy()
        src: dict[str, str] = {"attitude": "ATTITUDE", "rates": "ATTITUDE"}
        # altitude: per sample the best source heard so far in the session
        used: list[str] = []
        have = np.zeros(at.shape, dtype=bool)
        for name in alt_order:
            vals, ok_a = _hold(sources[name].pos, sources[name].cols, at, after)
            fill = ok_a & ~have
            if fill.any():
                used.append(sources[name].name)
                held["z_m"][fill] = vals["z_m"][fill]
                held["vz_mps"][fill] = vals["vz_mps"][fill]
                have |= ok_a
        if used:  # in priority order: the best one, and what stood in before its first
            src["altitude"] = used[0] + (f" (before it: {', '.join(used[1:])})" * (len(used) > 1))
        for key, names in (
            ("target", ("sp_roll", "sp_pitch", "sp_yaw", "sp_thrust", "sp_p", "sp_q", "sp_r")),
            ("actuators", ("act_roll", "act_pitch", "act_yaw", "act_thrust")),
        ):
            s = sources[key]
            vals, ok_s = _hold(s.pos, s.cols, at, after)
            if ok_s.any():
                for name in names:
                    held[name] = vals[name]
                if key == "target":
                    src["attitude_setpoint"] = s.name
                    src["thrust_setpoint"] = s.name
                    src["rate_setpoint"] = s.name
                else:
                    src["actuators"] = s.name
        vals, ok_h = _hold(beats.pos, beats.cols, at, after)
        armed = np.asarray(np.nan_to_num(vals["armed"], nan=0.0) > 0.5)
        modes: list[tuple[float, str]] = []
        t = t_att[lo:hi].copy()
        if ok_h.any():
            src["armed"] = "HEARTBEAT.base_mode"
            src["modes"] = "HEARTBEAT.custom_mode"
            code = vals["mode"]  # the mode in force at each sample: its changes
            known = np.flatnonzero(np.isfinite(code))
            change = known[np.concatenate(([True], code[known][1:] != code[known][:-1]))]
            modes = [(float(t[i]), str(namer(int(code[i])))) for i in change]
        first_sp = streaming[np.searchsorted(streaming, after, side="right") :]
        stream_on = np.asarray(at > first_sp[0]) if first_sp.size else np.zeros(at.shape, bool)
        if stream_on.any():
            src["streaming"] = "SET_ATTITUDE_TARGET/SET_ACTUATOR_CONTROL_TARGET to the vehicle"
        sessions.append(
            Session(
                t_s=t,
                roll=cols["roll"][lo:hi].copy(),
                pitch=cols["pitch"][lo:hi].copy(),
                yaw=wrap_pi(cols["yaw"][lo:hi]),
                armed=armed,
                streaming=stream_on,
                modes=modes,
                sources=src,
                wall_t0_s=float(tab[at[0], SC_T_US]) * 1e-6,
                **held,
            )
        )
        clocks.append((at, t))
        after = int(at[-1])
    topics = _census(recs, vehicle, clocks)
    return finish(path, "tlog", info, sessions, topics, damage, notes, reader)
