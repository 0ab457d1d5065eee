"""The mission protocol as PX4's mission manager speaks it (src/modules/mavlink/
mavlink_mission.cpp): upload (MISSION_COUNT -> MISSION_REQUEST_INT per item ->
MISSION_ACK), download (MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_ITEM_INT per
request), clear, set current; one store per mission type (mission, fence, rally); the
legacy float MISSION_ITEM / MISSION_REQUEST answered in kind. No I/O and no clock of its
own: the caller passes ``now`` and sends what comes back.

Items are kept exactly as received, so a download returns what was uploaded bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

M = mavlink
MISSION, FENCE, RALLY, ALL = 0, 1, 2, 255
TYPES = (MISSION, FENCE, RALLY)
MAX_ITEMS = 2000  # PX4's dataman holds about this many per type (DM_KEY_WAYPOINTS)
RETRY_S = 0.25  # PX4: re-request an item after this long (MAVLINK_MISSION_RETRY_TIMEOUT)
TIMEOUT_S = 5.0  # PX4: give up a transfer after this long without progress

NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME = 16, 17, 18, 19
NAV_RTL, NAV_LAND, NAV_TAKEOFF, NAV_LOITER_TO_ALT, NAV_DELAY = 20, 21, 22, 31, 93
DO_JUMP, DO_CHANGE_SPEED, DO_SET_HOME = 177, 178, 179
# Items with a position this vehicle flies to; the rest of NAV_ are flown as noted in
# navigator.py. DO_ items it does not act on (camera, gimbal, servo, ROI) are accepted
# and skipped, as a PX4 without the hardware does.
NAV_COMMANDS = frozenset(
    {NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME, NAV_RTL, NAV_LAND,
     NAV_TAKEOFF, NAV_LOITER_TO_ALT, NAV_DELAY}
)  # fmt: skip
DO_COMMANDS = frozenset(
    {DO_JUMP, DO_CHANGE_SPEED, DO_SET_HOME, 183, 184, 189, 195, 196, 197, 200, 201, 202,
     203, 205, 206, 214, 530, 531, 1000, 1001, 2000, 2001, 2003, 2004, 2500, 2501}
)  # fmt: skip
FENCE_COMMANDS = frozenset({5000, 5001, 5002, 5003, 5004})
RALLY_COMMANDS = frozenset({5100})
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})  # GLOBAL[_INT], RELATIVE_ALT[_INT], TERRAIN


@dataclass(frozen=True)
class Item:
    """A mission item as MISSION_ITEM_INT carries it (x, y: degE7 for global frames)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7


def _check(it: Item) -> int | None:
    """None if PX4 takes the item, else the MAV_MISSION_RESULT refusing it."""
    c, t = it.command, it.mission_type
    if t == FENCE:
        return None if c in FENCE_COMMANDS else M.MAV_MISSION_UNSUPPORTED
    if t == RALLY:
        return None if c in RALLY_COMMANDS else M.MAV_MISSION_UNSUPPORTED
    if c in NAV_COMMANDS:
        if c not in (NAV_RTL, NAV_DELAY) and it.frame not in GLOBAL_FRAMES:
            return M.MAV_MISSION_UNSUPPORTED_FRAME  # PX4 rejects local frames
        return None
    if c in DO_COMMANDS:
        return None
    return M.MAV_MISSION_UNSUPPORTED


@dataclass
class Transfer:
    partner: tuple[int, int]
    mission_type: int
    count: int
    items: list[Item]
    last_s: float
    requested_s: float
    legacy: bool = False  # the client uses MISSION_ITEM (float): request in kind


class MissionManager:
    """Stored plans and the one transfer in progress."""

    def __init__(self, mav: Any) -> None:
        self.mav = mav
        self.plans: dict[int, list[Item]] = {t: [] for t in TYPES}
        self.upload: Transfer | None = None
        self.current = 0  # the mission's current item (seq)
        self.changed = False  # a new mission arrived since the navigator last looked

    # ------------------------------------------------------------------ upload
    def on_count(self, sysid: int, compid: int, count: int, mtype: int, now: float) -> list[Any]:
        if mtype not in TYPES:
            return [self._ack(sysid, compid, M.MAV_MISSION_UNSUPPORTED, mtype)]
        if count > MAX_ITEMS:
            return [self._ack(sysid, compid, M.MAV_MISSION_NO_SPACE, mtype)]
        if count == 0:  # PX4: a count of 0 clears that type
            self._store(mtype, [])
            self.upload = None
            return [self._ack(sysid, compid, M.MAV_MISSION_ACCEPTED, mtype)]
        # A second MISSION_COUNT restarts the upload (PX4 does the same).
        self.upload = Transfer((sysid, compid), mtype, count, [], now, now)
        return [self._request(0)]

    def on_item(self, sysid: int, compid: int, m: Any, now: float, legacy: bool) -> list[Any]:
        up = self.upload
        mtype = int(getattr(m, "mission_type", 0))
        if up is None or up.partner != (sysid, compid) or mtype != up.mission_type:
            return []  # not ours, or a stray retransmission after the ACK
        seq = int(m.seq)
        up.legacy = legacy
        if seq < len(up.items):
            return []  # duplicate of an item already taken
        if seq > len(up.items):
            return [self._request(len(up.items))]  # re-ask for the one we need
        if legacy:  # MISSION_ITEM: x, y as degrees
            x, y = round(float(m.x) * 1e7), round(float(m.y) * 1e7)
        else:
            x, y = int(m.x), int(m.y)
        it = Item(seq, int(m.frame), int(m.command), int(m.current), int(m.autocontinue),
                  float(m.param1), float(m.param2), float(m.param3), float(m.param4), x, y,
                  float(m.z), mtype)  # fmt: skip
        bad = _check(it)
        if bad is not None:
            self.upload = None
            return [self._ack(sysid, compid, bad, mtype)]
        up.items.append(it)
        up.last_s = up.requested_s = now
        if len(up.items) < up.count:
            return [self._request(len(up.items))]
        self._store(mtype, up.items)
        self.upload = None
        return [self._ack(sysid, compid, M.MAV_MISSION_ACCEPTED, mtype)]

    def _request(self, seq: int) -> Any:
        up = self.upload
        assert up is not None
        sysid, compid = up.partner
        if up.legacy:
            return self.mav.mission_request_encode(sysid, compid, seq, up.mission_type)
        return self.mav.mission_request_int_encode(sysid, compid, seq, up.mission_type)

    def timer(self, now: float) -> list[Any]:
        """Retries and the protocol timeout of an upload in progress."""
        up = self.upload
        if up is None:
            return []
        if now - up.last_s > TIMEOUT_S:
            self.upload = None
            sysid, compid = up.partner
            return [self._ack(sysid, compid, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)]
        if now - up.requested_s > RETRY_S:
            up.requested_s = now
            return [self._request(len(up.items))]
        return []

    def _store(self, mtype: int, items: list[Item]) -> None:
        self.plans[mtype] = list(items)
        if mtype == MISSION:
            cur = next((i for i, it in enumerate(items) if it.current), 0)
            self.current = cur
            self.changed = True

    # ------------------------------------------------------------------ download, clear
    def on_request_list(self, sysid: int, compid: int, mtype: int) -> list[Any]:
        n = len(self.plans.get(mtype, []))
        return [self.mav.mission_count_encode(sysid, compid, n, mtype)]

    def on_request_item(self, sysid: int, compid: int, m: Any, legacy: bool) -> list[Any]:
        mtype = int(getattr(m, "mission_type", 0))
        plan = self.plans.get(mtype, [])
        seq = int(m.seq)
        if not 0 <= seq < len(plan):
            return [self._ack(sysid, compid, M.MAV_MISSION_INVALID_SEQUENCE, mtype)]
        it = replace(plan[seq], current=1 if mtype == MISSION and seq == self.current else 0)
        if legacy:
            return [
                self.mav.mission_item_encode(
                    sysid, compid, it.seq, it.frame, it.command, it.current, it.autocontinue,
                    it.param1, it.param2, it.param3, it.param4, it.x * 1e-7, it.y * 1e-7, it.z,
                    mtype,
                )
            ]  # fmt: skip
        return [
            self.mav.mission_item_int_encode(
                sysid, compid, it.seq, it.frame, it.command, it.current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mtype,
            )
        ]  # fmt: skip

    def on_clear_all(self, sysid: int, compid: int, mtype: int) -> list[Any]:
        for t in TYPES if mtype == ALL else (mtype,):
            if t in self.plans:
                self._store(t, [])
        return [self._ack(sysid, compid, M.MAV_MISSION_ACCEPTED, mtype)]

    def set_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self.plans[MISSION]):
            return False
        self.current = seq
        return True

    def _ack(self, sysid: int, compid: int, result: int, mtype: int) -> Any:
        return self.mav.mission_ack_encode(sysid, compid, result, mtype)

    # ------------------------------------------------------------------ for the navigator
    @property
    def mission(self) -> list[Item]:
        return self.plans[MISSION]

    def valid(self) -> bool:
        """A mission PX4 would fly: not empty, every position item finite."""
        items = self.mission
        if not items:
            return False
        for it in items:
            if it.command in NAV_COMMANDS and it.command not in (NAV_RTL, NAV_DELAY):
                if not math.isfinite(it.z):
                    return False
                if it.x == 0 and it.y == 0 and it.command not in (NAV_LAND, NAV_TAKEOFF):
                    return False  # a waypoint at (0°, 0°): PX4's feasibility check refuses
        return True
