"""One in-memory shape for a flight log, whatever wrote it.

A :class:`FlightLog` holds :class:`Session` s: stretches of the log's own clock (time since
boot) with no reboot and no hole in the attitude stream longer than ``gap_s``. Every column
of a session is sampled at the attitude instants: altitude, rates and setpoints by zero-order
hold of their latest sample (NaN before the first one of that clock epoch), so the replay
steps through one time base.

The readers (:mod:`.ulog`, :mod:`.dataflash`) turn a file into :class:`Stream` s, one per
source, in file order; :func:`build_sessions` cleans them and cuts the sessions. What the
cleaning drops is counted into the log's ``damage``, never raised.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

AUTOPILOTS = ("px4", "ardupilot", "unknown")
VEHICLE_TYPES = ("multirotor", "fixed_wing", "rover", "submarine", "vtol", "unknown")
FORMATS = ("ulog", "dataflash", "tlog")

# What no vehicle reaches: beyond it a held value is a corrupt sample (NaN, counted).
PLAUSIBLE = {
    "p": 50.0,  # rad/s (a racing quad flips at ~35)
    "q": 50.0,
    "r": 50.0,
    "sp_p": 50.0,
    "sp_q": 50.0,
    "sp_r": 50.0,
    "z_m": 1e5,  # m, from the deepest sea to above any aircraft
    "vz_mps": 1e3,
    "sp_roll": 2 * math.pi,
    "sp_pitch": 2 * math.pi,
    "sp_yaw": 2 * math.pi,
    "sp_thrust": 10.0,  # normalised; PX4 and ArduPilot stay within 0..1
    "act_roll": 10.0,  # normalised actuator controls: -1..1 (thrust 0..1)
    "act_pitch": 10.0,
    "act_yaw": 10.0,
    "act_thrust": 10.0,
}

# Columns a session always has (NaN where the log has none), in this order.
HELD_COLUMNS = (
    "p",
    "q",
    "r",
    "z_m",
    "vz_mps",
    "sp_roll",
    "sp_pitch",
    "sp_yaw",
    "sp_thrust",
    "sp_p",
    "sp_q",
    "sp_r",
    "act_roll",
    "act_pitch",
    "act_yaw",
    "act_thrust",
)


@dataclass(frozen=True)
class VehicleInfo:
    """What flew: ``autopilot`` and ``vehicle_type`` from fixed vocabularies, ``detail``
    the evidence (e.g. ``"MAV_TYPE=22 vehicle_type=1 is_vtol=1"``); ``compid`` the MAVLink
    component whose telemetry was read (tlogs; None elsewhere)."""

    autopilot: str  # one of AUTOPILOTS
    vehicle_type: str  # one of VEHICLE_TYPES
    detail: str
    sysid: int | None
    compid: int | None = None


@dataclass(frozen=True)
class TopicStats:
    """One topic (ULog) or message type (DataFlash) as logged.

    ``count`` and ``rate_hz`` are those of its first instance (the one the readers use);
    ``rate_hz`` is (count - 1) / span of its timestamps, NaN below two samples.
    """

    count: int
    rate_hz: float
    instances: int


@dataclass(frozen=True, eq=False)
class Session:
    """One continuous stretch of the log's clock, sampled at the attitude instants.

    Angles in rad (ZYX Euler, yaw in [-π, π)), rates in rad/s (body), ``z_m``/``vz_mps``
    up-positive. ``sp_thrust`` is the normalised collective thrust (0..1, up). ``act_*``
    are the normalised actuator controls the vehicle's attitude loop put out (or an
    offboard program sent it): torques in -1..1, thrust in 0..1. ``armed`` is held from the
    latest arming event (False before the first); ``streaming`` is True from the first
    offboard setpoint the session has seen (a program was streaming to the vehicle).
    ``modes`` lists the mode in force at ``t_s[0]`` (if known) and then every change within
    the session. ``sources`` says which topic or message each column group came from, under
    the keys ``attitude``, ``rates``, ``altitude``, ``attitude_setpoint``,
    ``thrust_setpoint``, ``rate_setpoint``, ``actuators``, ``armed``, ``streaming``,
    ``modes`` (a key is absent when the log has none). ``wall_t0_s`` is the wall clock
    (Unix s) at the first sample where the log has one (a tlog's record stamps), else NaN.
    """

    t_s: F64
    roll: F64
    pitch: F64
    yaw: F64
    p: F64
    q: F64
    r: F64
    z_m: F64
    vz_mps: F64
    sp_roll: F64
    sp_pitch: F64
    sp_yaw: F64
    sp_thrust: F64
    sp_p: F64
    sp_q: F64
    sp_r: F64
    act_roll: F64
    act_pitch: F64
    act_yaw: F64
    act_thrust: F64
    armed: NDArray[np.bool_]
    streaming: NDArray[np.bool_]
    modes: list[tuple[float, str]] = field(default_factory=list)
    sources: dict[str, str] = field(default_factory=dict)
    wall_t0_s: float = math.nan

    def __len__(self) -> int:
        return int(self.t_s.size)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if self.t_s.size else 0.0


@dataclass(frozen=True, eq=False)
class FlightLog:
    """A whole file: its sessions plus what is known about the vehicle and the file.

    ``duration_s`` is the time the sessions cover (sum of their spans). ``damage`` counts
    problems by kind (``"truncated message"``, ``"bad framing"``, ...); ``notes`` are
    one-line remarks (what was missing, which fallback was used). ``reader`` is the
    format's own reader report where it has one (a tlog's: records, skips, systems).
    """

    path: str
    format: str  # one of FORMATS
    vehicle: VehicleInfo
    sessions: list[Session]
    topics: dict[str, TopicStats]
    duration_s: float
    damage: dict[str, int]
    notes: list[str]
    reader: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Stream:
    """One source's samples in file order: times on the log's clock and float columns
    named as the :class:`Session` fields they feed (``"p"``, ``"z_m"``, ...)."""

    source: str
    t_s: F64
    cols: dict[str, F64]


# ---------------------------------------------------------------------------------------
# conversions (vectorised; the same formulas as quadmrac_offboard.kinematics, which this
# package must not import so that it stays self-contained)


def wrap_pi(a: F64) -> F64:
    """Angles into [-π, π)."""
    return np.asarray((a + math.pi) % (2.0 * math.pi) - math.pi, dtype=np.float64)


def quat_to_euler(w: F64, x: F64, y: F64, z: F64) -> tuple[F64, F64, F64]:
    """Hamilton quaternion (w, x, y, z) body→NED to ZYX Euler (roll, pitch, yaw)."""
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, wrap_pi(yaw)


def quat_valid(w: F64, x: F64, y: F64, z: F64, tol: float = 0.05) -> NDArray[np.bool_]:
    """A unit quaternion within ``tol``: a zero-filled or torn sample is not."""
    n = np.sqrt(w * w + x * x + y * y + z * z)
    return np.asarray(np.isfinite(n) & (np.abs(n - 1.0) < tol))


# ---------------------------------------------------------------------------------------
# cleaning and session cutting


@dataclass
class _Clean:
    t: F64
    cols: dict[str, F64]
    epoch: NDArray[np.int64]  # clock epoch (0, 1, ... after each reset) per sample


def _clean(
    stream: Stream, damage: Counter[str], strict: bool, zero_time_valid: bool = False
) -> _Clean:
    """Drop samples whose time is unusable; number the clock epochs.

    A sample out of line with both neighbours (a spike or a dip: one torn timestamp) is
    dropped; any other step backwards is a clock reset and starts a new epoch. With
    ``strict`` (the attitude stream), repeated timestamps are dropped too, so that time is
    strictly increasing within an epoch. ``zero_time_valid``: a time of 0 is a sample
    (MAVLink's time_boot_ms 0 is the first millisecond after boot), not "no time".
    """
    t = np.asarray(stream.t_s, dtype=np.float64)
    # PX4 and ArduPilot's own logs both write 0 for "no time"
    keep = np.isfinite(t) & ((t >= 0.0) if zero_time_valid else (t > 0.0))
    if (bad := int(keep.size - np.count_nonzero(keep))) > 0:
        damage["zero or invalid timestamp"] += bad
    t = t[keep]
    cols = {k: np.asarray(v, dtype=np.float64)[keep] for k, v in stream.cols.items()}
    if t.size >= 3:
        prev, cur, nxt = t[:-2], t[1:-1], t[2:]
        spike = (cur > nxt) & (prev <= nxt)
        dip = (cur < prev) & (nxt >= prev)
        glitch = np.concatenate(([False], spike | dip, [False]))
        if (g := int(np.count_nonzero(glitch))) > 0:
            damage["out-of-order timestamp"] += g
            t = t[~glitch]
            cols = {k: v[~glitch] for k, v in cols.items()}
    back = np.concatenate(([False], np.diff(t) < 0.0)) if t.size else np.zeros(0, bool)
    epoch = np.cumsum(back).astype(np.int64)
    if strict and t.size >= 2:
        dup = np.concatenate(([False], (np.diff(t) == 0.0)))
        if (d := int(np.count_nonzero(dup))) > 0:
            damage["repeated timestamp"] += d
            t, epoch = t[~dup], epoch[~dup]
            cols = {k: v[~dup] for k, v in cols.items()}
    return _Clean(t, cols, epoch)


def _plausible(stream: Stream, damage: Counter[str]) -> Stream:
    """NaN for values no vehicle reaches (a flipped bit, a torn record)."""
    cols = {}
    for k, v in stream.cols.items():
        limit = PLAUSIBLE.get(k)
        bad = np.isinf(v) | (np.abs(v) > limit) if limit is not None else np.isinf(v)
        if np.any(bad):
            damage["out-of-range value"] += int(np.count_nonzero(bad))
            v = np.where(bad, np.nan, v)
        cols[k] = v
    return Stream(stream.source, stream.t_s, cols)


def _epoch_slice(src: _Clean, epoch: int) -> slice:
    """The samples of one clock epoch: a contiguous run, epochs only ever count up."""
    lo, hi = np.searchsorted(src.epoch, [epoch, epoch + 1])
    return slice(int(lo), int(hi))


def _hold(src: _Clean, epoch: int, t_q: F64) -> dict[str, F64]:
    """Zero-order hold of ``src``'s columns at ``t_q``, from samples of one clock epoch."""
    sel = _epoch_slice(src, epoch)
    idx = np.searchsorted(src.t[sel], t_q, side="right") - 1
    have = idx >= 0
    out: dict[str, F64] = {}
    for k, v in src.cols.items():
        col = np.full(t_q.shape, np.nan)
        col[have] = v[sel][idx[have]]
        out[k] = col
    return out


def _mode_events(
    src: _Clean, epoch: int, t0: float, t1: float, name: Callable[[int], str]
) -> list[tuple[float, str]]:
    """The mode in force at ``t0`` (if any) and each change in (t0, t1]."""
    sel = _epoch_slice(src, epoch)
    t, code = src.t[sel], src.cols["mode"][sel]
    ok = np.isfinite(code)
    t, code = t[ok], code[ok]
    out: list[tuple[float, str]] = []
    last: float | None = None
    i0 = int(np.searchsorted(t, t0, side="right")) - 1
    if i0 >= 0:
        last = float(code[i0])
        out.append((t0, name(int(last))))
    for ti, ci in zip(t[i0 + 1 :], code[i0 + 1 :], strict=True):
        if ti > t1:
            break
        if last is None or ci != last:
            out.append((float(ti), name(int(ci))))
            last = float(ci)
    return out


def build_sessions(
    attitude: Stream,
    held: Sequence[Stream],
    *,
    armed: Stream | None,
    modes: Stream | None,
    mode_name: Callable[[int], str],
    streaming: Stream | None = None,
    sources: Mapping[str, str],
    gap_s: float,
    damage: Counter[str],
    notes: list[str],
) -> list[Session]:
    """Cut ``attitude`` (columns roll, pitch, yaw) into sessions and hold every other
    stream at its instants.

    ``held`` streams carry columns named after :data:`HELD_COLUMNS`; ``armed`` a column
    ``"armed"`` (0/1), ``modes`` a column ``"mode"`` (a number ``mode_name`` turns into a
    name); ``streaming`` the instants of offboard setpoints (any column). Streams are
    matched to the attitude by clock epoch: the k-th reset of each stream is taken as the
    same reboot.
    """
    att = _clean(attitude, damage, strict=True)
    ok = np.isfinite(att.cols["roll"]) & np.isfinite(att.cols["pitch"])
    ok &= np.isfinite(att.cols["yaw"])
    if (bad := int(ok.size - np.count_nonzero(ok))) > 0:
        damage["invalid attitude sample"] += bad
        att = _Clean(att.t[ok], {k: v[ok] for k, v in att.cols.items()}, att.epoch[ok])
    others = [_clean(_plausible(s, damage), damage, strict=False) for s in held]
    arm = _clean(armed, damage, strict=False) if armed is not None else None
    mod = _clean(modes, damage, strict=False) if modes is not None else None
    stm = _clean(streaming, damage, strict=False) if streaming is not None else None
    n_att_epochs = int(att.epoch[-1]) + 1 if att.t.size else 0
    for s, c in zip(held, others, strict=True):
        n = int(c.epoch[-1]) + 1 if c.t.size else 0
        if n and n != n_att_epochs:
            notes.append(
                f"{s.source}: {n - 1} clock resets against the attitude's "
                f"{max(n_att_epochs - 1, 0)}; matched in order"
            )

    sessions: list[Session] = []
    if att.t.size == 0:
        return sessions
    # a session ends at a clock reset or at a hole longer than gap_s in the attitude
    cut = np.flatnonzero((np.diff(att.epoch) != 0) | (np.diff(att.t) > gap_s)) + 1
    bounds = np.concatenate(([0], cut, [att.t.size]))
    for a, b in itertools.pairwise(bounds.tolist()):
        if b - a < 2:
            damage["isolated attitude sample"] += int(b - a)
            continue
        t = att.t[a:b].copy()
        e = int(att.epoch[a])
        cols: dict[str, Any] = {k: np.full(t.shape, np.nan) for k in HELD_COLUMNS}
        for c in others:
            for k, v in _hold(c, e, t).items():
                cols[k] = v
        if arm is not None:
            a_col = _hold(arm, e, t)["armed"]
            armed_arr = np.asarray(np.nan_to_num(a_col, nan=0.0) > 0.5)
        else:
            armed_arr = np.zeros(t.shape, dtype=bool)
        stream_arr = np.zeros(t.shape, dtype=bool)
        if stm is not None and (st := stm.t[_epoch_slice(stm, e)]).size:
            stream_arr = np.asarray(t >= st[0])  # from the epoch's first setpoint on
        mode_list = _mode_events(mod, e, float(t[0]), float(t[-1]), mode_name) if mod else []
        sessions.append(
            Session(
                t_s=t,
                roll=att.cols["roll"][a:b].copy(),
                pitch=att.cols["pitch"][a:b].copy(),
                yaw=wrap_pi(att.cols["yaw"][a:b]),
                armed=armed_arr,
                streaming=stream_arr,
                modes=mode_list,
                sources=dict(sources),
                **cols,
            )
        )
    return sessions


def topic_rate(count: int, t_first_s: float, t_last_s: float) -> float:
    """(count - 1) / span, NaN when it is not defined."""
    span = t_last_s - t_first_s
    return (count - 1) / span if count >= 2 and span > 0 else math.nan


def finish(
    path: str,
    fmt: str,
    vehicle: VehicleInfo,
    sessions: list[Session],
    topics: dict[str, TopicStats],
    damage: Counter[str],
    notes: list[str],
    reader: dict[str, Any] | None = None,
) -> FlightLog:
    """The :class:`FlightLog`, with damage as a plain dict of non-zero counts."""
    return FlightLog(
        path=path,
        format=fmt,
        vehicle=vehicle,
        sessions=sessions,
        topics=topics,
        duration_s=float(sum(s.duration_s for s in sessions)),
        damage={k: int(v) for k, v in sorted(damage.items()) if v},
        notes=notes,
        reader=reader or {},
    )
