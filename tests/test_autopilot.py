"""The simulated PX4's rules, on its own clock (no sockets): modes, arming, OFFBOARD
entry and loss, parameters, telemetry rates and hostile fields."""

from __future__ import annotations

import math
from typing import Any

import pytest

from quadmrac_offboard.common.config import load_config
from quadmrac_offboard.common.params import INT32, REAL32
from sim_bridge.autopilot import AUTO, OFFBOARD, SUB_LAND, SUB_RTL, Autopilot
from sim_bridge.plant_backend import PaperPlant
from tests.mav_harness import Client

PERIOD = 20  # physics steps per 4 ms control period


@pytest.fixture
def ap() -> Autopilot:
    cfg = load_config().replace(sensor__angle_std_rad=0.0)
    return Autopilot(cfg, PaperPlant(cfg))


@pytest.fixture
def gcs() -> Client:
    return Client()


def drain(ap: Autopilot) -> list[Any]:
    out, ap.outbox = ap.outbox, []
    return out


def of_type(msgs: list[Any], name: str) -> list[Any]:
    return [m for m in msgs if m.get_type() == name]


def acks(msgs: list[Any], cmd: int) -> list[int]:
    return [m.result for m in of_type(msgs, "COMMAND_ACK") if m.command == cmd]


def stream(ap: Autopilot, gcs: Client, seconds: float, thrust: float = 0.0, every: int = 5) -> None:
    """Actuator setpoints every ``every`` control periods for ``seconds``."""
    n = round(seconds / (PERIOD * ap.dt))
    for i in range(n):
        if i % every == 0:
            ap.handle(
                gcs.frame(
                    gcs.mav.set_actuator_control_target_encode(
                        0, 0, 1, 1, [0.0, 0.0, 0.0, thrust, 0, 0, 0, 0]
                    )
                )
            )
        ap.advance(PERIOD)


def command(ap: Autopilot, gcs: Client, cmd: int, *p: float, target: int = 1) -> list[Any]:
    params = list(p) + [0.0] * (7 - len(p))
    ap.handle(gcs.frame(gcs.mav.command_long_encode(target, 1, cmd, 0, *params)))
    return drain(ap)


def test_boot_heartbeat_is_px4_quadrotor_at_1hz(ap: Autopilot) -> None:
    boot = drain(ap)
    hb = of_type(boot, "HEARTBEAT")[0]
    assert (hb.type, hb.autopilot) == (2, 12)  # MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4
    # PX4 without RC boots in HOLD (AUTO.LOITER): custom 0x03040000, base_mode 29
    assert hb.custom_mode == 0x03040000 and hb.base_mode == 29
    assert hb.system_status == 3  # STANDBY: the preflight checks pass
    ap.advance(round(3.0 / ap.dt))
    assert len(of_type(drain(ap), "HEARTBEAT")) == 3


def _setpoint(ap: Autopilot, gcs: Client, thrust: float = 0.0) -> None:
    ap.handle(
        gcs.frame(
            gcs.mav.set_actuator_control_target_encode(
                0, 0, 1, 1, [0.0, 0.0, 0.0, thrust, 0, 0, 0, 0]
            )
        )
    )


def test_offboard_while_disarmed_is_accepted_arming_needs_a_fresh_setpoint(
    ap: Autopilot, gcs: Client
) -> None:
    # UserModeIntention.cpp: disarmed, every mode change is accepted, stream or not.
    out = command(ap, gcs, 176, 1, OFFBOARD)
    assert acks(out, 176) == [0]
    assert of_type(out, "HEARTBEAT")[-1].custom_mode == OFFBOARD << 16
    out = command(ap, gcs, 400, 1)
    assert acks(out, 400) == [1]  # TEMPORARILY_REJECTED: no offboard signal
    assert any("offboard signal" in m.text for m in of_type(out, "STATUSTEXT"))
    _setpoint(ap, gcs)  # one setpoint is a signal (offboardCheck.cpp: no duration)
    assert acks(command(ap, gcs, 400, 1), 400) == [0] and ap.armed


def test_one_setpoint_then_offboard_at_once_as_mavsdk_does(ap: Autopilot, gcs: Client) -> None:
    assert acks(command(ap, gcs, 400, 1), 400) == [0]  # arms in HOLD, on the ground
    _setpoint(ap, gcs)
    assert acks(command(ap, gcs, 176, 1, OFFBOARD), 176) == [0]
    assert ap.mode == (OFFBOARD, 0)


def test_armed_offboard_needs_a_setpoint_newer_than_com_of_loss_t(
    ap: Autopilot, gcs: Client
) -> None:
    assert acks(command(ap, gcs, 400, 1), 400) == [0]
    _setpoint(ap, gcs)
    ap.advance(round(1.2 / ap.dt))  # older than COM_OF_LOSS_T = 1 s
    out = command(ap, gcs, 176, 1, OFFBOARD)
    assert acks(out, 176) == [1] and ap.mode == (AUTO, 3)  # TEMPORARILY_REJECTED, HOLD
    assert any("denied" in m.text for m in of_type(out, "STATUSTEXT"))


def test_arm_rules_and_disarm_in_air_denied(ap: Autopilot, gcs: Client) -> None:
    out = command(ap, gcs, 400, 7)  # param1 not 0/1: Commander answers with no ACK
    assert acks(out, 400) == [] and not ap.armed
    stream(ap, gcs, 0.2)
    command(ap, gcs, 176, 1, OFFBOARD)
    assert acks(command(ap, gcs, 400, 1), 400) == [0]
    assert ap.armed
    stream(ap, gcs, 1.5, thrust=0.7, every=1)  # climbs: 28 N against 17.6 N of weight
    assert not ap.landed and ap.plant.truth()[6] > 0.3
    out = command(ap, gcs, 400, 0)
    assert acks(out, 400) == [1] and ap.armed  # TEMPORARILY_REJECTED
    assert any("not landed" in m.text for m in of_type(out, "STATUSTEXT"))
    assert acks(command(ap, gcs, 400, 0, 21196), 400) == [0] and not ap.armed  # forced


def test_disarmed_offboard_without_setpoints_stays_offboard(ap: Autopilot, gcs: Client) -> None:
    stream(ap, gcs, 0.2)
    command(ap, gcs, 176, 1, OFFBOARD)
    ap.advance(round(2.0 / ap.dt))  # stream stopped: PX4 has no failsafe while disarmed
    assert ap.mode[0] == OFFBOARD and ap.failsafes == []


@pytest.mark.parametrize(
    ("action", "mode"),
    [(0, (AUTO, SUB_RTL)), (4, (AUTO, SUB_LAND)), (5, (AUTO, 3))],
    ids=["position-without-rc-returns", "land", "hold"],
)
def test_offboard_loss_failsafe(
    ap: Autopilot, gcs: Client, action: int, mode: tuple[int, int]
) -> None:
    ap.handle(
        gcs.frame(gcs.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", _int_bits(action), INT32))
    )
    stream(ap, gcs, 0.2, thrust=0.0)
    command(ap, gcs, 176, 1, OFFBOARD)
    command(ap, gcs, 400, 1)
    stream(ap, gcs, 2.0, thrust=0.5, every=1)
    drain(ap)
    t_last = ap.offboard_sp.t_s  # the last setpoint's time
    ap.advance(round(1.5 / ap.dt))  # no setpoints: COM_OF_LOSS_T = 1 s
    out = drain(ap)
    lost = [e for e in ap.events if e.kind == "offboard_lost"]
    assert len(lost) == 1 and 1.0 < lost[0].t_s - t_last <= 1.0 + 2 * PERIOD * ap.dt
    assert any("offboard lost" in m.text for m in of_type(out, "STATUSTEXT"))
    assert ap.mode == mode
    hb = of_type(out, "HEARTBEAT")[-1]
    assert hb.system_status == 5  # CRITICAL: armed and in failsafe
    if action == 4:  # Land: descends, detects the landing and disarms by itself
        ap.advance(round(15.0 / ap.dt))
        assert not ap.armed and ap.landed
        assert [e.kind for e in ap.events][-3:] == ["landed", "disarmed", "mode_restored"]
        assert ap.mode == (OFFBOARD, 0)  # PX4: back to the mode before the failsafe


def _int_bits(v: int) -> float:
    import struct

    return float(struct.unpack("<f", struct.pack("<i", v))[0])


def test_parameter_protocol(ap: Autopilot, gcs: Client) -> None:
    drain(ap)
    ap.handle(gcs.frame(gcs.mav.param_request_list_encode(1, 1)))
    vals = of_type(drain(ap), "PARAM_VALUE")
    names = [v.param_id for v in vals]
    assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "SIM_MASS", "SIM_JX"} <= set(names)
    # PX4 ends the list with _HASH_CHECK (index 0xFFFF), not counted in param_count
    assert names[-1] == "_HASH_CHECK" and vals[-1].param_index == 0xFFFF
    vals = vals[:-1]
    assert all(v.param_count == len(vals) for v in vals)
    assert [v.param_index for v in vals] == list(range(len(vals)))

    def set_(name: bytes, value: float, ptype: int) -> Any:
        ap.handle(gcs.frame(gcs.mav.param_set_encode(1, 1, name, value, ptype)))
        return of_type(drain(ap), "PARAM_VALUE")[0]

    assert set_(b"COM_OF_LOSS_T", 2.5, REAL32).param_value == 2.5
    assert set_(b"COM_OF_LOSS_T", 7.0, INT32).param_value == 2.5  # wrong type: unchanged
    assert set_(b"COM_OF_LOSS_T", 1e6, REAL32).param_value == 2.5  # out of range
    assert set_(b"COM_OF_LOSS_T", math.nan, REAL32).param_value == 2.5
    assert set_(b"MAV_SYS_ID", _int_bits(9), INT32).param_value == _int_bits(1)  # read-only
    assert math.isclose(set_(b"SIM_MASS", 2.5, REAL32).param_value, 2.5)
    assert ap.plant.hover_thrust_n() == pytest.approx(2.5 * 9.81)  # reaches the physics
    ap.handle(gcs.frame(gcs.mav.param_request_read_encode(1, 1, b"", 0)))
    assert of_type(drain(ap), "PARAM_VALUE")[0].param_id == names[0]


def test_message_interval_sets_the_rate(ap: Autopilot, gcs: Client) -> None:
    assert acks(command(ap, gcs, 511, 30, 1000), 511) == [0]  # ATTITUDE at 1 kHz
    ap.advance(round(1.0 / ap.dt))
    assert len(of_type(drain(ap), "ATTITUDE")) == 1000
    assert acks(command(ap, gcs, 511, 30, 500), 511) == [2]  # 2 kHz: refused (DENIED)
    assert acks(command(ap, gcs, 511, 30, -1), 511) == [0]
    ap.advance(round(0.5 / ap.dt))
    assert of_type(drain(ap), "ATTITUDE") == []


def test_requests_answered(ap: Autopilot, gcs: Client) -> None:
    out = command(ap, gcs, 512, 148)
    assert acks(out, 512) == [0] and of_type(out, "AUTOPILOT_VERSION")
    out = command(ap, gcs, 512, 242)
    assert of_type(out, "HOME_POSITION")
    assert acks(command(ap, gcs, 12345), 12345) == [3]  # unsupported
    ap.handle(gcs.frame(gcs.mav.timesync_encode(0, 777)))
    ts = of_type(drain(ap), "TIMESYNC")[0]
    assert ts.ts1 == 777 and ts.tc1 == ap.t_us() * 1000


def test_hostile_fields_are_counted_not_acted_on(ap: Autopilot, gcs: Client) -> None:
    stream(ap, gcs, 0.2)
    command(ap, gcs, 176, 1, OFFBOARD)
    command(ap, gcs, 400, 1)
    before = ap.offboard_sp.values.copy()
    for controls in ([math.nan, 0, 0, 0.5], [0, 0, 0, math.inf], [3.0, 0, 0, 0.5], [0, 0, 0, -1]):
        ap.handle(
            gcs.frame(
                gcs.mav.set_actuator_control_target_encode(0, 0, 1, 1, controls + [0, 0, 0, 0])
            )
        )
    ap.handle(
        gcs.frame(gcs.mav.set_attitude_target_encode(0, 1, 1, 7, [5.0, 0, 0, 0], 0, 0, 0, 0.5))
    )
    assert (ap.offboard_sp.values == before).all()
    assert ap.rejects["non-finite setpoint"] == 2
    assert ap.rejects["actuator setpoint out of range"] == 2
    assert ap.rejects["attitude quaternion not unit"] == 1
    out = command(ap, gcs, 400, 0, target=7)  # for another system: ignored, no ACK
    assert acks(out, 400) == [] and ap.armed
    assert ap.rejects["addressed to another system/component"] == 1


def test_attitude_setpoint_tilts_through_the_inner_loops(ap: Autopilot, gcs: Client) -> None:
    stream(ap, gcs, 0.2)
    command(ap, gcs, 176, 1, OFFBOARD)
    command(ap, gcs, 400, 1)
    from quadmrac_offboard.common.kinematics import euler_to_quaternion

    q = list(euler_to_quaternion(0.1, -0.05, 0.2))
    for _ in range(500):  # 2 s
        ap.handle(gcs.frame(gcs.mav.set_attitude_target_encode(0, 1, 1, 7, q, 0, 0, 0, 0.5)))
        ap.advance(PERIOD)
    x = ap.plant.truth()
    assert x[0] == pytest.approx(0.1, abs=0.01)
    assert x[2] == pytest.approx(-0.05, abs=0.01)
    assert x[4] == pytest.approx(0.2, abs=0.02)
    for _ in range(250):  # body rates: yaw at 0.5 rad/s
        ap.handle(
            gcs.frame(
                gcs.mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0.5, 0.5)
            )
        )
        ap.advance(PERIOD)
    assert ap.plant.truth()[5] == pytest.approx(0.5, rel=0.1)


def test_ignore_thrust_keeps_the_last_thrust_of_any_setpoint_kind(
    ap: Autopilot, gcs: Client
) -> None:
    ap.handle(
        gcs.frame(
            gcs.mav.set_actuator_control_target_encode(0, 0, 1, 1, [0.0, 0.0, 0.9, 0.5, 0, 0, 0, 0])
        )
    )  # thrust 0.5, yaw torque 0.9
    ap.handle(
        gcs.frame(gcs.mav.set_attitude_target_encode(0, 1, 1, 7 | 64, [1, 0, 0, 0], 0, 0, 0, 0.0))
    )  # bit 6: keep the thrust
    assert ap.offboard_sp.values[3] == pytest.approx(0.5 * ap.v.thrust_max_n)
