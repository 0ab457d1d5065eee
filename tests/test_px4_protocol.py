"""The vehicle's MAVLink protocol as PX4 v1.14+ answers it (issue 16), on its own clock:
SET_MODE acknowledged as DO_SET_MODE, PX4's mode decoding and refusal codes, the
parameter server's _HASH_CHECK and silence for unknown names, AUTOPILOT_VERSION and
PROTOCOL_VERSION, SYS_STATUS and GPS_RAW_INT, per-link streams, MAV_CMD_INJECT_FAILURE.
The PX4 source each follows is named in docs/mavlink.md."""

from __future__ import annotations

import asyncio
import socket
from typing import Any

import pytest

from quadmrac_offboard.common.codec import MavCodec
from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.common.params import INT32, int_bits
from quadmrac_offboard.common.udp import free_udp_port
from sim_bridge import telemetry as tm
from sim_bridge.autopilot import LINK_GCS, Autopilot
from sim_bridge.plant_backend import PaperPlant
from tests.mav_harness import Client


@pytest.fixture
def ap() -> Autopilot:
    cfg = load_config(bundled_config_path("px4.toml"))
    return Autopilot(cfg, PaperPlant(cfg), gcs_link=True)


@pytest.fixture
def gcs() -> Client:
    return Client()


def drain(ap: Autopilot, link: int = 0) -> list[Any]:
    if link == 0:
        out, ap.outbox = ap.outbox, []
    else:
        out, ap.gcs_outbox = ap.gcs_outbox, []
    return out


def of_type(msgs: list[Any], name: str) -> list[Any]:
    return [m for m in msgs if m.get_type() == name]


def acks(msgs: list[Any], cmd: int) -> list[int]:
    return [m.result for m in of_type(msgs, "COMMAND_ACK") if m.command == cmd]


def command(ap: Autopilot, gcs: Client, cmd: int, *p: float, link: int = 0) -> list[Any]:
    params = list(p) + [0.0] * (7 - len(p))
    drain(ap, 1 - link)
    ap.handle(gcs.frame(gcs.mav.command_long_encode(1, 1, cmd, 0, *params)), link)
    return drain(ap, link)


def set_mode_msg(ap: Autopilot, gcs: Client, base: int, custom: int) -> list[Any]:
    ap.handle(gcs.frame(gcs.mav.set_mode_encode(1, base, custom)))
    return drain(ap)


def test_set_mode_is_acked_as_do_set_mode(ap: Autopilot, gcs: Client) -> None:
    drain(ap)
    out = set_mode_msg(ap, gcs, 1, 2 << 16)  # ALTCTL, disarmed: accepted
    assert acks(out, 176) == [0] and ap.mode == (2, 0)
    ack = of_type(out, "COMMAND_ACK")[0]
    assert (ack.target_system, ack.target_component) == (255, 190)  # to the sender
    out = set_mode_msg(ap, gcs, 1, (4 << 16) | (7 << 24))  # AUTO sub 7: not a mode
    assert acks(out, 176) == [1] and ap.mode == (2, 0)  # TEMPORARILY_REJECTED
    assert any("Unsupported auto mode" in m.text for m in of_type(out, "STATUSTEXT"))
    out = set_mode_msg(ap, gcs, 1, 42 << 16)  # unknown main mode: accepted, no change
    assert acks(out, 176) == [0] and ap.mode == (2, 0)
    # Base mode only (no custom bit): MANUAL_INPUT + GUIDED = POSCTL, AUTO = MISSION
    assert acks(set_mode_msg(ap, gcs, 64 | 8, 0), 176) == [0] and ap.mode == (3, 0)
    assert acks(set_mode_msg(ap, gcs, 4, 0), 176) == [0] and ap.mode == (4, 4)
    out = command(ap, gcs, 176, 1, 4, 0)  # AUTO without sub mode = MISSION
    assert acks(out, 176) == [0] and ap.mode == (4, 4)


def test_armed_mode_changes_need_the_mode_to_run(ap: Autopilot, gcs: Client) -> None:
    assert acks(command(ap, gcs, 400, 1), 400) == [0]  # arms in HOLD
    for main in (1, 2, 3, 5, 7):  # manual modes: no manual control here
        out = command(ap, gcs, 176, 1, main)
        assert acks(out, 176) == [1] and ap.mode == (4, 3), main
    out = command(ap, gcs, 176, 1, 4, 3)  # same mode: accepted
    assert acks(out, 176) == [0]


def test_arming_is_refused_in_modes_that_cannot_arm(ap: Autopilot, gcs: Client) -> None:
    command(ap, gcs, 176, 1, 3)  # POSCTL disarmed: accepted
    out = command(ap, gcs, 400, 1)
    assert acks(out, 400) == [1]
    assert any("manual control" in m.text for m in of_type(out, "STATUSTEXT"))
    command(ap, gcs, 176, 1, 4, 6)  # AUTO.LAND prevents arming
    assert acks(command(ap, gcs, 400, 1), 400) == [1]
    command(ap, gcs, 176, 1, 4, 3)  # HOLD: arms
    assert acks(command(ap, gcs, 400, 1), 400) == [0]


def test_sys_status_reports_gps_and_prearm(ap: Autopilot) -> None:
    drain(ap)
    ap.advance(round(1.0 / ap.dt))
    out = drain(ap)
    st = of_type(out, "SYS_STATUS")[-1]
    gps = 0x20
    assert st.onboard_control_sensors_present & gps and st.onboard_control_sensors_health & gps
    assert st.onboard_control_sensors_health & tm.PREARM_CHECK
    raw = of_type(out, "GPS_RAW_INT")[-1]
    assert raw.fix_type == 3 and raw.satellites_visible >= 6
    assert raw.lat == round(ap.v.home_lat_deg * 1e7)
    # PX4's onboard stream set (px4.toml): ATTITUDE 100 Hz, GLOBAL_POSITION_INT 50 Hz
    assert len(of_type(out, "ATTITUDE")) == 100
    assert len(of_type(out, "GLOBAL_POSITION_INT")) == 50


def test_parameters_hash_check_and_silence_for_unknown_names(ap: Autopilot, gcs: Client) -> None:
    drain(ap)
    ap.handle(gcs.frame(gcs.mav.param_request_read_encode(1, 1, b"_HASH_CHECK", -1)))
    (h,) = of_type(drain(ap), "PARAM_VALUE")
    assert h.param_id == "_HASH_CHECK" and h.param_type == INT32 and h.param_index == 0xFFFF
    assert h.param_value == int_bits(ap.params.hash())
    ap.handle(gcs.frame(gcs.mav.param_request_read_encode(1, 1, b"NO_SUCH_PARAM", -1)))
    ap.handle(gcs.frame(gcs.mav.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, 9)))
    assert drain(ap) == []  # PX4: no PARAM_VALUE, no STATUSTEXT
    names = {p.name for p in ap.params.all()}
    # What MAVSDK's action plugin and examples read
    assert {"MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "SYS_FAILURE_EN", "NAV_ACC_RAD"} <= names
    assert ap.params.value("MIS_TAKEOFF_ALT") == 2.5
    assert ap.params.value("RTL_RETURN_ALT") == 60.0
    before = ap.params.hash()
    ap.handle(gcs.frame(gcs.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 3.5, 9)))
    assert ap.params.hash() != before  # the hash follows the values


def test_px4_params_from_the_config(gcs: Client) -> None:
    cfg = load_config(bundled_config_path("px4.toml")).replace(
        vehicle__px4_params=["MPC_XY_P=0.8", "COM_OBL_RC_ACT=5"]
    )
    ap = Autopilot(cfg, PaperPlant(cfg))
    assert ap.params.value("MPC_XY_P") == pytest.approx(0.8)
    assert ap.params.value("COM_OBL_RC_ACT") == 5
    bad = cfg.replace(vehicle__px4_params=["MPC_XY_P=9"])
    with pytest.raises(ValueError, match=r"vehicle.px4_params\[0\]: MPC_XY_P"):
        Autopilot(bad, PaperPlant(bad))


def test_autopilot_version_and_protocol_version(ap: Autopilot, gcs: Client) -> None:
    out = command(ap, gcs, 512, 148)
    (v,) = of_type(out, "AUTOPILOT_VERSION")
    caps = int(v.capabilities)
    for bit in (0x4, 0x10, 0x40, 0x80, 0x2000, 0x4000, 0x8000):  # MISSION_INT, BYTEWISE,
        assert caps & bit, hex(bit)  # SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED...
    assert caps == 0xECFF  # PX4's exact set (mavlink_main.cpp), GLOBAL_INT not claimed
    for cmd, p1 in ((512, 300), (519, 0)):
        drain(ap)
        ap.handle(gcs.frame(gcs.mav.command_long_encode(1, 1, cmd, 0, p1, 0, 0, 0, 0, 0, 0)))
        raw = MavCodec(1, 1).pack(drain(ap)[-1])
        assert raw[7] | raw[8] << 8 == 300  # PROTOCOL_VERSION's id on the wire
    ap.handle(gcs.frame(gcs.mav.mission_request_list_encode(1, 1, 2)))  # rally points
    (c,) = of_type(drain(ap), "MISSION_COUNT")
    assert c.count == 0 and c.mission_type == 2


def test_inject_failure_needs_sys_failure_en(ap: Autopilot, gcs: Client) -> None:
    assert acks(command(ap, gcs, 420, 4, 1, 0), 420) == [2]  # DENIED while disabled
    ap.handle(gcs.frame(gcs.mav.param_set_encode(1, 1, b"SYS_FAILURE_EN", int_bits(1), INT32)))
    assert acks(command(ap, gcs, 420, 4, 1, 0), 420) == [0]  # GPS off
    ap.advance(round(1.0 / ap.dt))
    out = drain(ap)
    st = of_type(out, "SYS_STATUS")[-1]
    assert not st.onboard_control_sensors_health & 0x20
    assert of_type(out, "GPS_RAW_INT")[-1].fix_type < 2
    assert of_type(out, "GLOBAL_POSITION_INT") == []  # no global position estimate
    assert acks(command(ap, gcs, 400, 1), 400) == [1]  # HOLD cannot run without it
    assert acks(command(ap, gcs, 420, 4, 0, 0), 420) == [0]  # GPS ok again
    ap.advance(round(0.5 / ap.dt))
    st = of_type(drain(ap), "SYS_STATUS")[-1]
    assert st.onboard_control_sensors_health & 0x20
    assert acks(command(ap, gcs, 420, 103, 1, 0), 420) == [3]  # avoidance: UNSUPPORTED
    assert acks(command(ap, gcs, 420, 101, 2, 1), 420) == [3]  # motor stuck: not simulated


def test_inject_failure_gyro_stuck_and_motor_off(ap: Autopilot, gcs: Client) -> None:
    ap.handle(gcs.frame(gcs.mav.param_set_encode(1, 1, b"SYS_FAILURE_EN", int_bits(1), INT32)))
    assert acks(command(ap, gcs, 420, 0, 2, 0), 420) == [0]  # gyro stuck
    meas0 = ap.measurement()
    assert acks(command(ap, gcs, 400, 1), 400) == [0]
    assert acks(command(ap, gcs, 420, 101, 1, 2), 420) == [0]  # motor 2 off
    assert isinstance(ap.plant, PaperPlant)  # the fixture's
    assert ap.plant.pl[24 + 1] == 0.0  # PL_ETA2: the rotor makes no thrust
    assert acks(command(ap, gcs, 420, 101, 0, 2), 420) == [0]
    assert ap.plant.pl[24 + 1] == 1.0
    ap.advance(100)
    assert ap.measurement()[1] == meas0[1]  # the rate channel does not move


def test_each_link_has_its_own_streams(ap: Autopilot, gcs: Client) -> None:
    drain(ap, 0), drain(ap, 1)
    ap.advance(round(1.0 / ap.dt))
    onboard, normal = drain(ap, 0), drain(ap, 1)
    # PX4's NORMAL set on the GCS link: ATTITUDE 15 Hz (every 67 steps of 1 ms: 14 in a
    # second); the onboard link 100 Hz
    assert len(of_type(normal, "ATTITUDE")) == 14 and len(of_type(onboard, "ATTITUDE")) == 100
    out = command(ap, gcs, 511, 30, 20000, link=LINK_GCS)  # 50 Hz, on the GCS link only
    assert acks(out, 511) == [0] and drain(ap, 0) == []  # the ACK went to the GCS link
    ap.advance(round(1.0 / ap.dt))
    assert len(of_type(drain(ap, 1), "ATTITUDE")) == 50
    assert len(of_type(drain(ap, 0), "ATTITUDE")) == 100


def test_gcs_link_over_udp_like_qgroundcontrol() -> None:
    """QGC listens on 14550 and answers whoever speaks: the vehicle's GCS link binds its
    own port (PX4: 18570) and sends heartbeats there first; parameters come back on it."""
    from sim_bridge.server import SimServer

    qgc_port = free_udp_port()
    qgc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    qgc.bind(("127.0.0.1", qgc_port))
    qgc.setblocking(False)
    codec = MavCodec(255, 190)

    async def run() -> tuple[list[Any], Any]:
        srv = SimServer(
            None,
            bind=("127.0.0.1", free_udp_port()),
            remote=None,
            gcs=("127.0.0.1", qgc_port),
            gcs_bind=("127.0.0.1", free_udp_port()),
            duration_s=3.0,
        )
        task = asyncio.create_task(srv.run())
        got: list[Any] = []
        src = None
        asked = False
        loop = asyncio.get_running_loop()
        t_end = loop.time() + 20.0
        while loop.time() < t_end and not task.done():
            try:
                data, src = qgc.recvfrom(65535)
            except BlockingIOError:
                await asyncio.sleep(0.01)
                continue
            got += [f.msg for f in codec.feed(data)]
            if not asked and src is not None:
                asked = True
                qgc.sendto(codec.pack(codec.mav.heartbeat_encode(6, 8, 0, 0, 4, 3)), src)
                qgc.sendto(codec.pack(codec.mav.param_request_read_encode(1, 1, b"", 0)), src)
        report = await task
        return got, report

    got, report = asyncio.run(run())
    qgc.close()
    types = {m.get_type() for m in got}
    assert {"HEARTBEAT", "ATTITUDE", "SYS_STATUS", "GPS_RAW_INT", "PARAM_VALUE"} <= types
    assert report["gcs"] is not None


def test_extreme_in_range_values_answer_within_their_wire_types(ap: Autopilot, gcs: Client) -> None:
    """A client must not be able to make a reply fail to pack: an interval of 10^15 µs is
    a valid request, and its MESSAGE_INTERVAL carries INT32's largest value."""
    assert acks(command(ap, gcs, 511, 30, 1e15), 511) == [0]
    out = command(ap, gcs, 510, 30)
    (mi,) = of_type(out, "MESSAGE_INTERVAL")
    assert mi.interval_us == 2**31 - 1
    assert ap.rejects == {} or not any(k.startswith("error") for k in ap.rejects)


def test_only_a_reboot_leaves_flight_termination(ap: Autopilot, gcs: Client) -> None:
    assert acks(command(ap, gcs, 185, 1), 185) == [2]  # disarmed: DENIED
    assert acks(command(ap, gcs, 400, 1), 400) == [0]
    assert acks(command(ap, gcs, 185, 1), 185) == [0] and ap.terminated and not ap.armed
    assert acks(command(ap, gcs, 176, 1, 4, 3), 176) == [1]  # nothing leaves TERMINATION
    assert acks(command(ap, gcs, 400, 1), 400) == [1]
    assert acks(command(ap, gcs, 246, 1), 246) == [0]  # reboot (disarmed)
    assert ap.mode == (4, 3) and not ap.terminated
    assert acks(command(ap, gcs, 400, 1), 400) == [0]
    assert acks(command(ap, gcs, 246, 1), 246) == [2]  # armed: DENIED
