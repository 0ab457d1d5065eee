"""PX4's flight modes on the vehicle's own clock (issue 17): AUTO.TAKEOFF to
MIS_TAKEOFF_ALT then HOLD, AUTO.LAND where it is, AUTO.RTL (climb, return, land),
DO_REPOSITION, the mission protocol (a round trip bit for bit, PX4's refusals) and
AUTO.MISSION, the offboard-loss actions horizontally, and the position-loss failsafe."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.common.params import INT32, int_bits
from sim_bridge import modes
from sim_bridge.autopilot import Autopilot
from sim_bridge.plant_backend import PaperPlant
from tests.mav_harness import Client

NAN = math.nan
HOME = (47.397742, 8.545594, 488.0)
M_PER_DEG_LAT = 111_195.0  # PX4's sphere: 6 371 km × π / 180


@pytest.fixture
def ap() -> Autopilot:
    cfg = load_config(bundled_config_path("px4.toml"))
    return Autopilot(cfg, PaperPlant(cfg))


@pytest.fixture
def gcs() -> Client:
    return Client()


def drain(ap: Autopilot) -> list[Any]:
    out, ap.outbox = ap.outbox, []
    return out


def of_type(msgs: list[Any], name: str) -> list[Any]:
    return [m for m in msgs if m.get_type() == name]


def command(ap: Autopilot, gcs: Client, cmd: int, *p: float) -> int | None:
    params = list(p) + [0.0] * (7 - len(p))
    drain(ap)
    ap.handle(gcs.frame(gcs.mav.command_long_encode(1, 1, cmd, 0, *params)))
    acks = [m.result for m in of_type(drain(ap), "COMMAND_ACK") if m.command == cmd]
    return acks[0] if acks else None


def run(ap: Autopilot, seconds: float) -> list[Any]:
    out = []
    for _ in range(round(seconds)):
        ap.advance(round(1.0 / ap.dt))
        out += drain(ap)
    return out


def ned(ap: Autopilot) -> np.ndarray:
    h = ap.plant.horizontal()
    return np.array([h[0], h[1], -ap.plant.truth()[6]])


def take_off(ap: Autopilot, gcs: Client) -> None:
    assert command(ap, gcs, 400, 1) == 0
    assert command(ap, gcs, 22, NAN, NAN, NAN, NAN, NAN, NAN, NAN) == 0
    run(ap, 8)


def test_takeoff_to_mis_takeoff_alt_then_hold(ap: Autopilot, gcs: Client) -> None:
    take_off(ap, gcs)
    assert ap.mode == modes.HOLD
    z = -ned(ap)[2]
    assert z == pytest.approx(ap.params.value("MIS_TAKEOFF_ALT"), abs=0.1)
    run(ap, 5)
    assert np.abs(ned(ap)[:2]).max() < 0.05 and -ned(ap)[2] == pytest.approx(z, abs=0.05)


def test_takeoff_below_the_minimum_uses_mis_takeoff_alt(ap: Autopilot, gcs: Client) -> None:
    # MAVProxy's `takeoff 5` sends param7 = 5 m AMSL, below home at 488 m
    drain(ap)
    ap.handle(gcs.frame(gcs.mav.command_long_encode(1, 1, 22, 0, 0, 0, 0, 0, 0, 0, 5.0)))
    out = drain(ap)
    assert [m.result for m in of_type(out, "COMMAND_ACK")] == [0]
    assert any("minimum takeoff" in m.text for m in of_type(out, "STATUSTEXT"))
    assert ap.mode == modes.TAKEOFF  # disarmed: accepted, the climb waits for arming
    assert command(ap, gcs, 400, 1) == 0
    run(ap, 8)
    assert -ned(ap)[2] == pytest.approx(2.5, abs=0.1) and ap.mode == modes.HOLD


def test_land_where_it_is_then_disarm_and_back_to_hold(ap: Autopilot, gcs: Client) -> None:
    take_off(ap, gcs)
    assert command(ap, gcs, 192, -1, 1, 0, 0, HOME[0] + 8 / M_PER_DEG_LAT, HOME[1], 490.0) == 0
    run(ap, 10)
    here = ned(ap)
    assert here[0] == pytest.approx(8.0, abs=0.3)
    assert command(ap, gcs, 21) == 0 and ap.mode == modes.LAND
    run(ap, 10)
    assert not ap.armed and ap.landed
    assert np.abs(ned(ap)[:2] - here[:2]).max() < 0.3  # landed where it was
    assert ap.mode == modes.HOLD  # the mode before the landing (UserModeIntention)


def test_reposition_needs_exactly_the_change_mode_flag(ap: Autopilot, gcs: Client) -> None:
    take_off(ap, gcs)
    assert command(ap, gcs, 192, -1, 0, 0, 0, HOME[0], HOME[1], 500.0) == 3  # UNSUPPORTED
    assert command(ap, gcs, 192, -1, 3, 0, 0, HOME[0], HOME[1], 500.0) == 3


def test_rtl_climbs_returns_and_lands(ap: Autopilot, gcs: Client) -> None:
    take_off(ap, gcs)
    lat = HOME[0] + 40 / M_PER_DEG_LAT
    assert command(ap, gcs, 192, -1, 1, 0, 0, lat, HOME[1], HOME[2] + 10) == 0
    run(ap, 15)
    assert ned(ap)[0] == pytest.approx(40.0, abs=0.5)
    assert command(ap, gcs, 20) == 0 and ap.mode == modes.RTL
    highest = 0.0
    for _ in range(90):
        run(ap, 1)
        highest = max(highest, -ned(ap)[2])
        if not ap.armed:
            break
    # RTL_CONE_ANG 45°: 40 m out, the return altitude is 40 m (below RTL_RETURN_ALT 60)
    assert highest == pytest.approx(40.0, abs=1.0)
    assert not ap.armed and ap.landed and np.hypot(*ned(ap)[:2]) < 1.0
    kinds = [e.kind for e in ap.events]
    assert kinds[-2:] == ["disarmed", "mode_restored"]


def item(seq: int, cmd: int, lat: float, lon: float, alt: float, **kw: Any) -> dict[str, Any]:
    return dict(seq=seq, frame=6, command=cmd, current=int(seq == 0), autocontinue=1,
                param1=kw.get("p1", 0.0), param2=kw.get("p2", 0.0), param3=0.0,
                param4=kw.get("p4", NAN), x=round(lat * 1e7), y=round(lon * 1e7), z=alt,
                mission_type=kw.get("mtype", 0))  # fmt: skip


def upload(ap: Autopilot, gcs: Client, items: list[dict[str, Any]], mtype: int = 0) -> Any:
    drain(ap)
    ap.handle(gcs.frame(gcs.mav.mission_count_encode(1, 1, len(items), mtype)))
    for it in items:
        (req,) = of_type(drain(ap), "MISSION_REQUEST_INT")
        assert req.seq == it["seq"] and req.mission_type == mtype
        ap.handle(gcs.frame(gcs.mav.mission_item_int_encode(1, 1, **it)))
    (ack,) = of_type(drain(ap), "MISSION_ACK")
    return ack


def download(ap: Autopilot, gcs: Client, mtype: int = 0) -> list[Any]:
    drain(ap)
    ap.handle(gcs.frame(gcs.mav.mission_request_list_encode(1, 1, mtype)))
    (count,) = of_type(drain(ap), "MISSION_COUNT")
    got = []
    for seq in range(count.count):
        ap.handle(gcs.frame(gcs.mav.mission_request_int_encode(1, 1, seq, mtype)))
        got += of_type(drain(ap), "MISSION_ITEM_INT")
    return got


def test_mission_round_trip_is_bit_for_bit(ap: Autopilot, gcs: Client) -> None:
    plan = [
        item(0, 22, HOME[0], HOME[1], 10.0),
        item(1, 16, 47.398039859999997, 8.5455725400000002, 25.0, p1=1.5, p2=2.0, p4=0.3),
        item(2, 178, 0, 0, NAN, p1=1.0, p2=7.5) | {"frame": 2},
        item(3, 16, 47.3980362223625, 8.54501464394255, 25.123456, p4=NAN),
        item(4, 20, 0, 0, 0) | {"frame": 2},
    ]
    assert upload(ap, gcs, plan).type == 0  # MAV_MISSION_ACCEPTED
    back = download(ap, gcs)
    raw = MavPacker()
    assert [raw(m) for m in back] == [
        raw(gcs.mav.mission_item_int_encode(255, 190, **it)) for it in plan
    ]


class MavPacker:
    """A message's payload bytes (packed by one codec, so only the fields decide)."""

    def __init__(self) -> None:
        from quadmrac_offboard.common.codec import MavCodec

        self.c = MavCodec(9, 9)

    def __call__(self, m: Any) -> bytes:
        m.target_system, m.target_component = 255, 190
        return self.c.pack(m)[10:-2]


def test_mission_refusals_and_types(ap: Autopilot, gcs: Client) -> None:
    local = item(0, 16, 0, 0, 10.0) | {"frame": 1}  # MAV_FRAME_LOCAL_NED
    assert upload(ap, gcs, [local]).type == 2  # MAV_MISSION_UNSUPPORTED_FRAME
    odd = item(0, 31000, HOME[0], HOME[1], 10.0)
    assert upload(ap, gcs, [odd]).type == 3  # MAV_MISSION_UNSUPPORTED
    rally = item(0, 5100, HOME[0], HOME[1], 20.0, mtype=2)
    assert upload(ap, gcs, [rally], mtype=2).type == 0
    assert len(download(ap, gcs, 2)) == 1 and download(ap, gcs, 0) == []
    ap.handle(gcs.frame(gcs.mav.mission_clear_all_encode(1, 1, 255)))
    assert of_type(drain(ap), "MISSION_ACK")[0].type == 0
    assert download(ap, gcs, 2) == []
    assert command(ap, gcs, 300, 0, 0) == 2  # MISSION_START without a mission: DENIED


def test_mission_flies_takeoff_waypoints_and_land(ap: Autopilot, gcs: Client) -> None:
    d = 30 / M_PER_DEG_LAT
    plan = [
        item(0, 22, HOME[0], HOME[1], 10.0),
        item(1, 16, HOME[0] + d, HOME[1], 10.0),
        item(2, 16, HOME[0] + d, HOME[1] + d / math.cos(math.radians(HOME[0])), 10.0),
        item(3, 21, HOME[0] + d, HOME[1] + d / math.cos(math.radians(HOME[0])), 0.0),
    ]
    assert upload(ap, gcs, plan).type == 0
    assert command(ap, gcs, 300, 0, 0) == 0  # MISSION_START arms and flies
    assert ap.armed and ap.mode == modes.MISSION
    out: list[Any] = []
    for _ in range(120):
        out += run(ap, 1)
        if not ap.armed:
            break
    reached = [m.seq for m in of_type(out, "MISSION_ITEM_REACHED")]
    assert reached == [0, 1, 2, 3]
    currents = [m.seq for m in of_type(out, "MISSION_CURRENT")]
    assert sorted(set(currents)) == [0, 1, 2, 3]
    assert not ap.armed and ap.landed
    assert ned(ap)[:2] == pytest.approx([30.0, 30.0], abs=1.0)  # landed at the LAND item


def _stream_velocity(ap: Autopilot, gcs: Client, seconds: float, vn: float) -> None:
    m = gcs.mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0x09C7, 0, 0, 0, vn, 0,
                                                     0, 0, 0, 0, 0, 0)  # fmt: skip
    for _ in range(round(seconds / 0.05)):
        ap.handle(gcs.frame(m))
        ap.advance(round(0.05 / ap.dt))
    drain(ap)


@pytest.mark.parametrize(
    ("action", "mode"),
    [(5, modes.HOLD), (4, modes.LAND), (3, modes.RTL), (0, modes.RTL), (7, None), (6, None)],
    ids=["hold", "land", "return", "position-no-rc", "disarm", "terminate"],
)
def test_offboard_loss_actions_act_horizontally(
    ap: Autopilot, gcs: Client, action: int, mode: tuple[int, int] | None
) -> None:
    ap.handle(gcs.frame(gcs.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", int_bits(action),
                                                 INT32)))  # fmt: skip
    take_off(ap, gcs)
    _stream_velocity(ap, gcs, 0.2, 0.0)
    assert command(ap, gcs, 176, 1, 6) == 0  # OFFBOARD
    _stream_velocity(ap, gcs, 5.0, 3.0)  # north at 3 m/s
    lost_at = ned(ap)
    run(ap, 6)
    assert [e.kind for e in ap.events].count("offboard_lost") == 1
    if action == 5:  # Hold: brakes and holds near where the stream stopped
        assert ap.mode == mode and ap.armed
        assert ned(ap)[0] - lost_at[0] < 6.0 and abs(ned(ap)[2] - lost_at[2]) < 0.5
        run(ap, 6)  # the braking transient has settled
        before = ned(ap)
        run(ap, 3)
        assert np.abs(ned(ap) - before).max() < 0.05
    elif action == 4:  # Land: comes down at the position, not home
        assert ap.landed or -ned(ap)[2] < lost_at[2] * -1
        run(ap, 10)
        assert not ap.armed and ned(ap)[0] > 10.0
    elif action in (3, 0):  # Return (also Position without RC): goes home
        assert ap.mode == mode
        run(ap, 40)
        assert np.hypot(*ned(ap)[:2]) < 2.0
    elif action == 7:
        assert not ap.armed
    else:
        assert ap.terminated and not ap.armed and ap.mode == modes.TERMINATED


def test_gps_loss_in_hold_lands(ap: Autopilot, gcs: Client) -> None:
    take_off(ap, gcs)
    ap.handle(gcs.frame(gcs.mav.param_set_encode(1, 1, b"SYS_FAILURE_EN", int_bits(1), INT32)))
    assert command(ap, gcs, 420, 4, 1, 0) == 0  # GPS off
    run(ap, 1)
    assert ap.mode == modes.LAND and "failsafe" in [e.kind for e in ap.events]
    run(ap, 10)
    assert not ap.armed
