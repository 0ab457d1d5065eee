"""quadmrac_offboard.logs: PX4 ULog and ArduPilot DataFlash logs into one FlightLog.

A real PX4 log (shared/fixtures/ulog, from pyulog's own test data) is checked for sane
values and against pyulog's arrays; files written by tests/log_writers.py (checked first
against pyulog and pymavlink's DFReader) are read back against the arrays they were
written from: within float32 precision, sessions cut at a clock reset and at a gap,
damaged copies read without an exception and with the damage counted, the format told by
the bytes whatever the name, and the vehicle type told for each kind.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from pymavlink.DFReader import DFReader_binary
from pyulog import ULog

from quadmrac_offboard.logs import (
    FlightLog,
    LogFormatError,
    detect_format,
    read_dataflash,
    read_log,
    read_ulog,
)
from tests.log_writers import (
    DF_ATT_CENTIDEG,
    UlogTopic,
    Written,
    euler_to_quat,
    vehicle_angular_velocity,
    vehicle_attitude,
    vehicle_attitude_setpoint,
    vehicle_local_position,
    vehicle_rates_setpoint,
    vehicle_status,
    write_dataflash,
    write_ulog,
)

REPO = Path(__file__).resolve().parent.parent
F32_RAD = 1e-6  # float32 angles and a float64 conversion: a few ulp of π


def _fixture() -> Path:
    """The real PX4 ULog (pyulog's test data, BSD: tests/fixtures/ulog/LICENSE-pyulog.md),
    kept in the repository so that every run of the suite reads it."""
    return REPO / "tests" / "fixtures" / "ulog" / "sample_log_small.ulg"


def _f32(a: Any) -> NDArray[np.float64]:
    return np.asarray(a, dtype=np.float32).astype(np.float64)


# ---------------------------------------------------------------------------------------
# a flight to write: 8 s at 250 Hz, hover with a roll and yaw manoeuvre


class Flight:
    def __init__(self, n: int = 2000, t0_us: int = 20_000_000, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.t = t0_us + np.arange(n, dtype=np.int64) * 4000
        s = np.arange(n) / 250.0
        self.roll = 0.3 * np.sin(s) + rng.normal(0, 0.01, n)
        self.pitch = -0.2 * np.sin(0.5 * s)
        self.yaw = (2.9 + 0.4 * s + math.pi) % (2 * math.pi) - math.pi  # crosses ±π
        self.q = euler_to_quat(self.roll, self.pitch, self.yaw)
        self.t_rates = self.t + 1000  # rates lag the attitude by 1 ms
        self.rates = rng.normal(0, 0.3, (n, 3))
        self.t_pos = self.t[::5] + 500  # 50 Hz
        self.z_ned = -np.linspace(0.0, 5.0, self.t_pos.size)
        self.vz_ned = -np.full(self.t_pos.size, 0.625)
        self.sp_roll, self.sp_pitch, self.sp_yaw = self.roll + 0.05, self.pitch, self.yaw
        self.q_d = euler_to_quat(self.sp_roll, self.sp_pitch, self.sp_yaw)
        self.thrust_z = -np.full(n, 0.55)
        self.sp_rates = rng.normal(0, 0.5, (n, 3))
        # status at 2 Hz: POSCTL and disarmed, armed at 2 s, OFFBOARD from 4 s
        self.t_status = self.t[0] - 100_000 + np.arange(0, 8_100_000, 500_000)
        ts = (self.t_status - self.t[0]) / 1e6
        self.arming = np.where(ts >= 2.0, 2, 1)
        self.nav = np.where(ts >= 4.0, 14, 2)

    def topics(self, **status_kw: Any) -> list[UlogTopic]:
        return [
            vehicle_attitude(self.t, self.q),
            vehicle_angular_velocity(self.t_rates, self.rates),
            vehicle_local_position(self.t_pos, self.z_ned, self.vz_ned),
            vehicle_attitude_setpoint(self.t, self.q_d, self.thrust_z),
            vehicle_rates_setpoint(self.t, *self.sp_rates.T),
            vehicle_status(self.t_status, self.nav, self.arming, **status_kw),
        ]

    def write_ulog(self, path: Path, **kw: Any) -> Written:
        params = kw.pop("params", {"MAV_TYPE": 2, "MAV_SYS_ID": 3})
        return write_ulog(path, self.topics(), params=params, sync_every=200, **kw)

    def dataflash(self, banner: str = "ArduCopter V4.5.1 (b1b2c3d4)") -> dict[str, Any]:
        t = self.t
        arm_at = int(t[0] + 2_000_000)
        return {
            "MSG": {"TimeUS": [t[0] - 5000], "Message": [banner]},
            "PARM": {
                "TimeUS": [t[0] - 4000] * 2,
                "Name": ["FRAME_CLASS", "SYSID_THISMAV"],
                "Value": [1.0, 3.0],
                "Default": [0.0, 1.0],
            },
            "ATT": {
                "TimeUS": t,
                "Roll": np.degrees(self.roll),
                "Pitch": np.degrees(self.pitch),
                "Yaw": np.degrees(self.yaw) % 360.0,  # ArduPilot logs a 0..360 heading
                "DesRoll": np.degrees(self.sp_roll),
                "DesPitch": np.degrees(self.sp_pitch),
                "DesYaw": np.degrees(self.sp_yaw) % 360.0,
            },
            "RATE": {
                "TimeUS": self.t_rates,
                **{k: np.degrees(self.rates[:, i]) for i, k in enumerate("RPY")},
                **{k + "Des": np.degrees(self.sp_rates[:, i]) for i, k in enumerate("RPY")},
            },
            "CTUN": {
                "TimeUS": self.t_pos,
                "Alt": -self.z_ned,
                "CRt": -self.vz_ned * 100.0,  # cm/s
                "ThO": np.full(self.t_pos.size, 0.55),
            },
            "MODE": {
                "TimeUS": [t[0] - 3000, int(t[0] + 4_000_000)],
                "Mode": [5, 4],
                "ModeNum": [5, 4],
                "Rsn": [0, 1],
            },
            "ARM": {"TimeUS": [arm_at], "ArmState": [1]},
            "EV": {"TimeUS": [int(t[-1] - 1_000_000)], "Id": [11]},  # DISARMED
        }


@pytest.fixture(scope="module")
def flight() -> Flight:
    return Flight()


def _all_t(log: FlightLog) -> NDArray[np.float64]:
    return np.concatenate([s.t_s for s in log.sessions]) if log.sessions else np.zeros(0)


def _check_sane(log: FlightLog) -> None:
    for s in log.sessions:
        assert np.all(np.diff(s.t_s) > 0)
        for a in (s.roll, s.pitch, s.yaw):
            assert np.all(np.isfinite(a)) and np.all(np.abs(a) <= math.pi)
        assert np.all(s.yaw < math.pi) and np.all(np.abs(s.pitch) <= math.pi / 2)
        for k in ("p", "z_m", "sp_roll", "sp_p"):
            assert getattr(s, k).shape == s.t_s.shape
        assert s.armed.dtype == bool and s.armed.shape == s.t_s.shape


# ---------------------------------------------------------------------------------------
# the real PX4 log


def test_real_ulog_fixture() -> None:
    path = _fixture()
    log = read_ulog(path)
    assert log.format == "ulog" and log.path == str(path)
    assert log.vehicle.autopilot == "px4" and log.vehicle.vehicle_type == "vtol"
    assert "MAV_TYPE=22" in log.vehicle.detail and log.vehicle.sysid == 1
    assert len(log.sessions) == 1  # 6.5 s, no hole longer than 161 ms
    s = log.sessions[0]
    assert len(s) == 1298 and 6.4 < log.duration_s < 6.6
    _check_sane(log)
    # against pyulog's own arrays
    att = ULog(str(path), ["vehicle_attitude"]).get_dataset("vehicle_attitude").data
    w, x, y, z = (att[f"q[{i}]"].astype(np.float64) for i in range(4))
    np.testing.assert_allclose(s.t_s, att["timestamp"] * 1e-6)
    np.testing.assert_allclose(s.roll, np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
    assert np.nanmax(np.abs(s.roll)) < 0.1 and np.nanmax(np.abs(s.pitch)) < 0.1  # on the ground
    assert np.isfinite(s.p[1:]).all() and np.isfinite(s.z_m).all() and np.isfinite(s.sp_p[1:]).all()
    assert 0.1 < np.nanmax(s.z_m) < 1.3  # a hop: local z from -1.18 to -0.13 m
    assert s.armed[0] and not s.armed[-1]  # disarmed by landing
    assert s.modes == [(s.t_s[0], "MANUAL")]
    assert s.sources["attitude"] == "vehicle_attitude"
    assert s.sources["rates"] == "vehicle_angular_velocity"
    assert s.sources["altitude"] == "vehicle_local_position"
    # the census covers every topic of the file, at its logged rate
    names = {d.name for d in ULog(str(path)).data_list}
    assert set(log.topics) == names
    assert log.topics["vehicle_attitude"].count == 1298
    assert 195 < log.topics["vehicle_attitude"].rate_hz < 205
    assert log.topics["sensor_accel"].instances == 3
    assert log.damage == {"logger dropout": 1}  # the logger's own record of a 30 ms loss


# ---------------------------------------------------------------------------------------
# the writers, against the readers of record


def test_ulog_writer_read_back_exactly_by_pyulog(tmp_path: Path, flight: Flight) -> None:
    path = tmp_path / "w.ulg"
    flight.write_ulog(path, logging=[(int(flight.t[10]), ord("6"), "hello")])
    u = ULog(str(path))
    assert not u.file_corruption
    assert u.initial_parameters == {"MAV_TYPE": 2, "MAV_SYS_ID": 3}
    assert u.msg_info_dict["sys_name"] == "PX4"
    assert [m.message for m in u.logged_messages] == ["hello"]
    att = u.get_dataset("vehicle_attitude").data
    assert np.array_equal(att["timestamp"], flight.t)
    for i in range(4):
        assert np.array_equal(att[f"q[{i}]"], flight.q[:, i].astype(np.float32))
    av = u.get_dataset("vehicle_angular_velocity").data
    assert np.array_equal(av["xyz[1]"], flight.rates[:, 1].astype(np.float32))
    lp = u.get_dataset("vehicle_local_position").data
    assert np.array_equal(lp["z"], flight.z_ned.astype(np.float32))
    assert np.array_equal(lp["z_valid"], np.ones(flight.t_pos.size))
    sp = u.get_dataset("vehicle_attitude_setpoint").data
    assert np.array_equal(sp["thrust_body[2]"], flight.thrust_z.astype(np.float32))
    rs = u.get_dataset("vehicle_rates_setpoint").data
    assert np.array_equal(rs["yaw"], flight.sp_rates[:, 2].astype(np.float32))
    st = u.get_dataset("vehicle_status").data
    assert np.array_equal(st["nav_state"], flight.nav) and np.array_equal(
        st["arming_state"], flight.arming
    )


def test_dataflash_writer_read_back_exactly_by_dfreader(tmp_path: Path, flight: Flight) -> None:
    path = tmp_path / "w.bin"
    msgs = flight.dataflash()
    write_dataflash(path, msgs)
    r = DFReader_binary(str(path))
    got: dict[str, list[Any]] = {}
    while (m := r.recv_msg()) is not None:
        got.setdefault(m.get_type(), []).append(m)
    r.close()
    att = got["ATT"]
    assert [m.TimeUS for m in att] == flight.t.tolist()
    assert np.array_equal([m.Roll for m in att], _f32(msgs["ATT"]["Roll"]))
    assert np.array_equal([m.DesYaw for m in att], _f32(msgs["ATT"]["DesYaw"]))
    assert np.array_equal([m.YDes for m in got["RATE"]], _f32(msgs["RATE"]["YDes"]))
    assert [m.CRt for m in got["CTUN"]] == [round(v) for v in msgs["CTUN"]["CRt"]]
    assert [m.Message for m in got["MSG"]] == msgs["MSG"]["Message"]
    assert [(m.Name, m.Value) for m in got["PARM"]] == [
        ("FRAME_CLASS", 1.0),
        ("SYSID_THISMAV", 3.0),
    ]
    assert [m.ModeNum for m in got["MODE"]] == [5, 4]
    assert [m.ArmState for m in got["ARM"]] == [1] and [m.Id for m in got["EV"]] == [11]
    # the pre-4.1 ATT in centidegrees: DFReader applies the scale
    old = tmp_path / "old.bin"
    write_dataflash(
        old,
        {"ATT": {"TimeUS": flight.t[:5], "Roll": [12.34] * 5}},
        formats={"ATT": DF_ATT_CENTIDEG},
    )
    r = DFReader_binary(str(old))
    assert r.recv_match(type="ATT").Roll == pytest.approx(12.34)
    r.close()


# ---------------------------------------------------------------------------------------
# round trips through the readers


def test_ulog_round_trip(tmp_path: Path, flight: Flight) -> None:
    path = tmp_path / "flight.ulg"
    flight.write_ulog(path)
    log = read_ulog(path)
    assert log.damage == {} and log.notes == []
    assert log.vehicle.vehicle_type == "multirotor" and log.vehicle.sysid == 3
    (s,) = log.sessions
    _check_sane(log)
    np.testing.assert_array_equal(s.t_s, flight.t * 1e-6)
    for got, want in ((s.roll, flight.roll), (s.pitch, flight.pitch)):
        np.testing.assert_allclose(got, want, atol=F32_RAD)
    dyaw = (s.yaw - flight.yaw + math.pi) % (2 * math.pi) - math.pi
    assert np.max(np.abs(dyaw)) < F32_RAD
    # rates lag by 1 ms: each attitude instant holds the previous rates sample
    assert np.isnan(s.p[0])
    np.testing.assert_array_equal(s.p[1:], _f32(flight.rates[:-1, 0]))
    np.testing.assert_array_equal(s.r[1:], _f32(flight.rates[:-1, 2]))
    # altitude at 50 Hz, up-positive, held; NaN before the first sample (0.5 ms late)
    held = np.searchsorted(flight.t_pos, flight.t, side="right") - 1
    assert np.isnan(s.z_m[0]) and np.isnan(s.vz_mps[0])
    np.testing.assert_array_equal(s.z_m[1:], -_f32(flight.z_ned)[held[1:]])
    np.testing.assert_array_equal(s.vz_mps[1:], np.full(s.t_s.size - 1, np.float32(0.625)))
    np.testing.assert_allclose(s.sp_roll, flight.sp_roll, atol=F32_RAD)
    np.testing.assert_array_equal(s.sp_thrust, np.full(s.t_s.size, np.float32(0.55)))
    np.testing.assert_array_equal(s.sp_q, _f32(flight.sp_rates[:, 1]))
    t_rel = s.t_s - s.t_s[0]
    # status at 2 Hz from 0.1 s before the first attitude: armed in the sample at 2.4 s
    np.testing.assert_array_equal(s.armed, t_rel >= 2.4 - 1e-9)
    assert [m for _, m in s.modes] == ["POSCTL", "OFFBOARD"]
    assert s.modes[1][0] == pytest.approx(s.t_s[0] + 4.4)
    assert s.sources["rate_setpoint"] == "vehicle_rates_setpoint"
    assert log.topics["vehicle_local_position"].rate_hz == pytest.approx(50.0)


def test_dataflash_round_trip(tmp_path: Path, flight: Flight) -> None:
    path = tmp_path / "flight.bin"
    write_dataflash(path, flight.dataflash())
    log = read_dataflash(path)
    assert log.format == "dataflash" and log.damage == {}
    v = log.vehicle
    assert (v.autopilot, v.vehicle_type, v.sysid) == ("ardupilot", "multirotor", 3)
    assert "ArduCopter V4.5.1" in v.detail and "FRAME_CLASS=1" in v.detail
    (s,) = log.sessions
    _check_sane(log)
    np.testing.assert_array_equal(s.t_s, flight.t * 1e-6)
    np.testing.assert_allclose(s.roll, flight.roll, atol=F32_RAD)
    dyaw = (s.yaw - flight.yaw + math.pi) % (2 * math.pi) - math.pi
    assert np.max(np.abs(dyaw)) < 1e-5  # a float32 heading in degrees: coarser than q
    np.testing.assert_allclose(s.p[1:], flight.rates[:-1, 0], atol=1e-6)
    np.testing.assert_allclose(s.sp_r[1:], flight.sp_rates[:-1, 2], atol=1e-6)  # in RATE
    np.testing.assert_allclose(s.sp_pitch, flight.sp_pitch, atol=F32_RAD)
    held = np.searchsorted(flight.t_pos, flight.t, side="right") - 1
    np.testing.assert_allclose(s.z_m[1:], -flight.z_ned[held[1:]], atol=1e-6)
    np.testing.assert_allclose(s.vz_mps[1:], round(62.5) / 100)  # CRt is whole cm/s
    np.testing.assert_allclose(s.sp_thrust[1:], 0.55, atol=1e-7)
    i = np.arange(s.t_s.size)  # ARM at 2 s (sample 500), EV DISARMED 1 s before the end
    np.testing.assert_array_equal(s.armed, (i >= 500) & (i < s.t_s.size - 251))
    assert s.modes == [(s.t_s[0], "LOITER"), (pytest.approx(s.t_s[0] + 4.0), "GUIDED")]
    assert s.sources["altitude"] == "CTUN" and s.sources["attitude"] == "ATT"
    assert log.topics["ATT"].count == flight.t.size
    assert log.topics["ATT"].rate_hz == pytest.approx(250.0)


def test_dataflash_centidegrees_and_baro_fallback(tmp_path: Path, flight: Flight) -> None:
    """ATT as logged before ArduPilot 4.1 (centidegrees); altitude from BARO when CTUN
    has none (Plane's CTUN), first instance only."""
    t = flight.t[:100]
    msgs: dict[str, dict[str, Any]] = {
        "MSG": {"TimeUS": [t[0]], "Message": ["ArduPlane V4.0.9 (abc)"]},
        "ATT": {"TimeUS": t, "Roll": np.full(100, -12.34), "Yaw": np.full(100, 270.0)},
        "BARO": {
            "TimeUS": np.repeat(t[::10], 2),
            "I": np.tile([1, 0], 10),  # the second barometer logged first
            "Alt": np.tile([99.0, 10.0], 10),
            "CRt": np.tile([9.0, 0.5], 10),
        },
    }
    log = read_dataflash(
        write_dataflash(tmp_path / "p.bin", msgs, formats={"ATT": DF_ATT_CENTIDEG}).path
    )
    (s,) = log.sessions
    np.testing.assert_allclose(s.roll, math.radians(-12.34), atol=1e-9)
    np.testing.assert_allclose(s.yaw, -math.pi / 2, atol=1e-9)
    assert np.all(s.z_m == 10.0) and np.all(s.vz_mps == np.float32(0.5))
    assert s.sources["altitude"] == "BARO[0]" and np.all(np.isnan(s.p))
    assert log.topics["BARO"].instances == 2 and log.topics["BARO"].count == 10
    assert log.vehicle.vehicle_type == "fixed_wing"


def test_ulog_old_topics(tmp_path: Path) -> None:
    """PX4 before v1.10: rates in vehicle_attitude, Euler setpoints and a 0..1 thrust;
    altitude from the GPS (mm AMSL) when there is no position estimate."""
    n = 50
    t = 1_000_000 + np.arange(n, dtype=np.int64) * 10_000
    q = euler_to_quat(np.full(n, 0.1), np.zeros(n), np.zeros(n))
    att = UlogTopic(
        "vehicle_attitude",
        [
            ("uint64_t", "timestamp"),
            ("float", "rollspeed"),
            ("float", "pitchspeed"),
            ("float", "yawspeed"),
            ("float[4]", "q"),
        ],
        {
            "timestamp": t,
            "rollspeed": np.full(n, 0.5),
            "pitchspeed": np.zeros(n),
            "yawspeed": np.zeros(n),
            "q": q,
        },
    )
    sp = UlogTopic(
        "vehicle_attitude_setpoint",
        [
            ("uint64_t", "timestamp"),
            ("float", "roll_body"),
            ("float", "pitch_body"),
            ("float", "yaw_body"),
            ("float", "thrust"),
        ],
        {
            "timestamp": t,
            "roll_body": np.full(n, 0.2),
            "pitch_body": np.zeros(n),
            "yaw_body": np.zeros(n),
            "thrust": np.full(n, 0.6),
        },
    )
    gps = UlogTopic(
        "vehicle_gps_position",
        [
            ("uint64_t", "timestamp"),
            ("int32_t", "alt"),
            ("float", "vel_d_m_s"),
            ("uint8_t", "fix_type"),
        ],
        {
            "timestamp": t[::10],
            "alt": np.full(5, 488_250),
            "vel_d_m_s": np.full(5, -1.0),
            "fix_type": [2, 3, 3, 3, 3],
        },
    )
    log = read_ulog(write_ulog(tmp_path / "old.ulg", [att, sp, gps]).path)
    (s,) = log.sessions
    assert np.all(s.p == np.float32(0.5)) and s.sources["rates"] == "vehicle_attitude"
    assert np.all(s.sp_roll == np.float32(0.2)) and np.all(s.sp_thrust == np.float32(0.6))
    assert s.sources["attitude_setpoint"].endswith("roll_body/pitch_body/yaw_body")
    assert np.all(np.isnan(s.z_m[:10])) and np.all(s.z_m[10:] == 488.25)  # no 3D fix first
    assert np.all(s.vz_mps == 1.0) and s.sources["altitude"] == "vehicle_gps_position"
    assert np.all(np.isnan(s.sp_p)) and not s.armed.any() and s.modes == []


# ---------------------------------------------------------------------------------------
# sessions


def _reset_flight() -> tuple[Flight, Flight]:
    """A flight, a reboot (clock back to 5 s), and a second flight."""
    return Flight(n=1000, t0_us=20_000_000, seed=1), Flight(n=750, t0_us=5_000_000, seed=2)


def test_ulog_sessions_at_clock_reset_and_gap(tmp_path: Path) -> None:
    a, b = _reset_flight()
    topics = []
    for ta, tb in zip(a.topics(), b.topics(), strict=True):
        data = {
            k: np.concatenate([np.asarray(ta.data[k]), np.asarray(tb.data[k])]) for k in ta.data
        }
        ts = np.asarray(data["timestamp"], dtype=np.int64)
        # the file's order: all of the first flight, then the second
        write = np.concatenate(
            [np.asarray(ta.data["timestamp"]), np.asarray(tb.data["timestamp"]) + 10**9]
        )
        topics.append(
            UlogTopic(
                ta.name, ta.fields, {**data, "timestamp": ts}, write_us=write.astype(np.int64)
            )
        )
    log = read_ulog(write_ulog(tmp_path / "reset.ulg", topics, params={"MAV_TYPE": 2}).path)
    assert [len(s) for s in log.sessions] == [1000, 750]
    s1, s2 = log.sessions
    assert s2.t_s[0] == pytest.approx(5.0)
    # nothing carried over the reboot: the second session's altitude is its own
    assert np.isnan(s2.z_m[0]) and s2.z_m[1] == pytest.approx(-b.z_ned[0])
    assert np.isnan(s2.p[0]) and s2.modes[0] == (s2.t_s[0], "POSCTL")
    assert log.duration_s == pytest.approx(s1.duration_s + s2.duration_s)

    # a hole of 1.5 s in the attitude stream only (other topics go on)
    f = Flight(n=1000)
    keep = np.ones(1000, bool)
    keep[400:775] = False  # 375 samples at 4 ms
    topics = f.topics()
    topics[0] = vehicle_attitude(f.t[keep], f.q[keep])
    path = write_ulog(tmp_path / "gap.ulg", topics).path
    assert [len(s) for s in read_ulog(path).sessions] == [400, 225]
    assert [len(s) for s in read_ulog(path, gap_s=2.0).sessions] == [625]


def test_dataflash_sessions_at_clock_reset_and_gap(tmp_path: Path) -> None:
    a, b = _reset_flight()
    ma, mb = a.dataflash(), b.dataflash()
    msgs: dict[str, Any] = {}
    order: dict[str, Any] = {}
    for k in ma:
        msgs[k] = {c: np.concatenate([np.asarray(ma[k][c]), np.asarray(mb[k][c])]) for c in ma[k]}
        tb = np.asarray(mb[k]["TimeUS"], dtype=np.float64) + 1e9
        order[k] = np.concatenate([np.asarray(ma[k]["TimeUS"], dtype=np.float64), tb])
    log = read_dataflash(write_dataflash(tmp_path / "reset.bin", msgs, order=order).path)
    assert [len(s) for s in log.sessions] == [1000, 750]
    s2 = log.sessions[1]
    assert np.isnan(s2.z_m[0]) and s2.z_m[1] == pytest.approx(-b.z_ned[0], abs=1e-6)
    assert not s2.armed[0] and s2.modes[0][1] == "LOITER"
    assert log.damage == {}

    f = Flight(n=1000)
    msgs = f.dataflash()
    keep = np.ones(1000, bool)
    keep[400:775] = False
    msgs["ATT"] = {k: np.asarray(v)[keep] for k, v in msgs["ATT"].items()}
    path = write_dataflash(tmp_path / "gap.bin", msgs).path
    assert [len(s) for s in read_dataflash(path).sessions] == [400, 225]
    assert [len(s) for s in read_dataflash(path, gap_s=2.0).sessions] == [625]


def test_one_torn_timestamp_is_dropped_not_a_session(tmp_path: Path) -> None:
    f = Flight(n=500)
    t = f.t.copy()
    t[200] = t[200] + 3_000_000_000  # one sample 3000 s ahead: a torn timestamp
    topics = f.topics()
    topics[0] = vehicle_attitude(t, f.q)
    topics[0].write_us = f.t
    log = read_ulog(write_ulog(tmp_path / "torn.ulg", topics).path)
    assert [len(s) for s in log.sessions] == [499]
    assert log.damage == {"out-of-order timestamp": 1}


# ---------------------------------------------------------------------------------------
# damaged files: never an exception, the damage counted


def _damaged(src: Written, tmp_path: Path, seed: int) -> list[tuple[str, Path, bool]]:
    """10 truncations and 10 copies with a zero-filled 4 KiB block (seeded), and one with
    the first 4 KiB zero-filled; each with whether the reader must find damage (a cut
    between two messages leaves none)."""
    rng = np.random.default_rng(seed)
    data = src.path.read_bytes()
    boundaries = set(src.starts.tolist())
    out = []
    for i, cut in enumerate(sorted(rng.integers(1, len(data), 10).tolist())):
        p = tmp_path / f"cut{i}.x"
        p.write_bytes(data[:cut])
        out.append((f"cut at {cut}", p, cut not in boundaries))
    for i, at in enumerate([0, *rng.integers(0, len(data) - 4096, 10).tolist()]):
        b = bytearray(data)
        b[at : at + 4096] = bytes(4096)
        p = tmp_path / f"zero{i}.x"
        p.write_bytes(bytes(b))
        out.append((f"zeros at {at}", p, True))
    return out


@pytest.mark.parametrize("fmt", ["ulog", "dataflash"])
def test_damaged_copies_never_raise(tmp_path: Path, fmt: str) -> None:
    f = Flight(n=1500)
    if fmt == "ulog":
        src, read = f.write_ulog(tmp_path / "src.ulg"), read_ulog
    else:
        src, read = write_dataflash(tmp_path / "src.bin", f.dataflash()), read_dataflash
    full = read(src.path)
    t_all = full.sessions[0].t_s
    for what, path, must_find in _damaged(src, tmp_path, seed=7 if fmt == "ulog" else 8):
        log = read(path)  # never raises
        assert not must_find or log.damage, what
        _check_sane(log)
        t = _all_t(log)
        assert t.size <= t_all.size, what
        assert np.isin(t, t_all).all(), what  # nothing made up
        if what.startswith("cut"):  # a cut file keeps exactly what came before the cut
            k = t.size
            np.testing.assert_array_equal(t, t_all[:k], err_msg=what)
            np.testing.assert_array_equal(
                _all(log, "roll"), full.sessions[0].roll[:k], err_msg=what
            )
        else:
            assert t.size < t_all.size, what


def _all(log: FlightLog, key: str) -> NDArray[np.float64]:
    return np.concatenate([getattr(s, key) for s in log.sessions]) if log.sessions else np.zeros(0)


def test_damage_names(tmp_path: Path, flight: Flight) -> None:
    """What each kind of damage is counted as."""
    src = flight.write_ulog(tmp_path / "a.ulg")
    data = src.path.read_bytes()
    starts = src.starts
    inside = int(starts[-2]) + 7  # inside the last message
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[:inside])
    assert read_ulog(cut).damage == {"truncated message": 1}
    z = bytearray(data)
    mid = int(starts[len(starts) // 2])
    z[mid : mid + 1000] = bytes(1000)
    zl = tmp_path / "zeros.ulg"
    zl.write_bytes(bytes(z))
    d = read_ulog(zl).damage
    assert d["bad framing"] == 1 and 1000 <= d["skipped bytes"] < 1100
    short = tmp_path / "short.ulg"
    short.write_bytes(data[:10])
    log = read_ulog(short)
    assert log.damage == {"truncated header": 1} and log.sessions == []
    flags = bytearray(data)
    flags[16 + 3 + 8 + 2] |= 0x10  # an incompatible flag pyulog does not know
    fl = tmp_path / "flags.ulg"
    fl.write_bytes(bytes(flags))
    log = read_ulog(fl)  # refused, as the ULog spec says a reader must
    assert log.damage == {"unreadable (pyulog)": 1} and log.sessions == []
    assert "incompatible flag" in log.notes[-2]

    df = write_dataflash(tmp_path / "a.bin", flight.dataflash())
    data = df.path.read_bytes()
    cut = tmp_path / "cut.bin"
    cut.write_bytes(data[: int(df.starts[-2]) + 5])
    assert read_dataflash(cut).damage == {"truncated message": 1}
    z = bytearray(data)
    mid = int(df.starts[len(df.starts) // 2])
    z[mid : mid + 1000] = bytes(1000)
    zd = tmp_path / "zeros.bin"
    zd.write_bytes(bytes(z))
    d = read_dataflash(zd).damage
    assert d["bad framing"] == 1 and 1000 <= d["skipped bytes"] < 1100
    # a head of a type no FMT defined: DFReader's own indexers stop there for good
    u = bytearray(data)
    u[mid + 2] = 0xFE
    ud = tmp_path / "undefined.bin"
    ud.write_bytes(bytes(u))
    log = read_dataflash(ud)
    assert log.damage["unknown message type"] == 1 and log.damage["bad framing"] == 1
    assert len(log.sessions[0]) >= flight.t.size - 1  # one message lost, not half the file
    padded = tmp_path / "padded.bin"
    padded.write_bytes(data + b"\xff" * 200)  # unwritten flash after the last message
    log = read_dataflash(padded)
    assert log.damage == {} and "blank bytes" in log.notes[0]


def test_ulog_appended_data(tmp_path: Path, flight: Flight) -> None:
    """A log cut in a message with data appended after it (as PX4 appends a crash dump,
    in info messages): the cut is one truncated message, not bad framing."""
    src = flight.write_ulog(tmp_path / "a.ulg")
    data = src.path.read_bytes()
    cut = int(src.starts[len(src.starts) // 2]) + 5
    key, text = b"char[10] hardfault", b"crash dump"
    dump = struct.pack("<HB", 1 + len(key) + len(text), ord("I")) + bytes([len(key)]) + key + text
    b = bytearray(data[:cut] + dump)
    b[16 + 3 + 8] |= 0x01  # incompat flag: data appended, at appended_offsets[0]
    b[16 + 3 + 16 : 16 + 3 + 24] = struct.pack("<Q", cut)
    path = tmp_path / "appended.ulg"
    path.write_bytes(bytes(b))
    log = read_ulog(path)
    assert log.damage == {"truncated message": 1} and log.notes == []
    u = ULog(str(path))
    assert u.msg_info_dict["hardfault"] == "crash dump"
    n = len(u.get_dataset("vehicle_attitude").data["timestamp"])
    assert [len(s) for s in log.sessions] == [n] and 0 < n < flight.t.size


def test_pyulog_failing_is_one_note(
    tmp_path: Path, flight: Flight, monkeypatch: pytest.MonkeyPatch
) -> None:
    import quadmrac_offboard.logs.ulog as ulog_mod

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise RuntimeError("cannot parse")

    path = flight.write_ulog(tmp_path / "a.ulg").path
    monkeypatch.setattr(ulog_mod, "ULog", refuse)
    log = read_ulog(path)
    assert log.sessions == [] and log.damage == {"unreadable (pyulog)": 1}
    assert "pyulog could not read the file: RuntimeError: cannot parse" in log.notes
    assert "vehicle_attitude" in log.topics  # the framing pass still took the census


def test_pymavlink_failing_keeps_what_was_read(
    tmp_path: Path, flight: Flight, monkeypatch: pytest.MonkeyPatch
) -> None:
    import quadmrac_offboard.logs.dataflash as df_mod

    path = write_dataflash(tmp_path / "a.bin", flight.dataflash()).path
    real = df_mod._IndexedReader.recv_match
    calls = [0]

    def fail_later(self: Any, *args: Any, **kwargs: Any) -> Any:
        calls[0] += 1
        if calls[0] > 1000:
            raise struct.error("unpack requires a buffer of 33 bytes")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(df_mod._IndexedReader, "recv_match", fail_later)
    log = read_dataflash(path)
    assert log.damage == {"unreadable message (pymavlink)": 1}
    assert "pymavlink stopped at offset" in log.notes[0]
    assert 0 < len(log.sessions[0]) < flight.t.size  # what came before the failure

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise ValueError("mmap length is greater than file size")

    monkeypatch.setattr(df_mod, "_IndexedReader", refuse)
    log = read_dataflash(path)
    assert log.sessions == [] and log.damage == {"unreadable (pymavlink)": 1}
    assert log.notes == [
        "pymavlink could not read the file: ValueError: mmap length is greater than file size"
    ]


# ---------------------------------------------------------------------------------------
# formats by their bytes


def _tlog(path: Path) -> Path:
    from pymavlink.dialects.v20 import common as mavlink2

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    out = b""
    for i in range(5):
        frame = mav.heartbeat_encode(2, 12, 0, 0, 0).pack(mav)
        out += struct.pack(">Q", 1_700_000_000_000_000 + i * 1_000_000) + frame
    path.write_bytes(out)
    return path


def test_formats_by_bytes_whatever_the_name(tmp_path: Path, flight: Flight) -> None:
    ulg = flight.write_ulog(tmp_path / "a.tlog").path  # a ULog named .tlog
    df = write_dataflash(tmp_path / "b.ulg", flight.dataflash()).path  # DataFlash named .ulg
    tl = _tlog(tmp_path / "c.bin")  # a tlog named .bin
    junk = tmp_path / "d.ulg"
    junk.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(64)))
    empty = tmp_path / "e.bin"
    empty.write_bytes(b"")
    assert [detect_format(p) for p in (ulg, df, tl, junk, empty)] == [
        "ulog",
        "dataflash",
        "tlog",
        "unknown",
        "unknown",
    ]
    assert read_log(ulg).format == "ulog" and read_log(df).format == "dataflash"
    tlog = read_log(tl)  # a tlog of heartbeats only: read, and no sessions
    assert tlog.format == "tlog" and tlog.sessions == [] and tlog.topics["HEARTBEAT"].count == 5
    with pytest.raises(
        LogFormatError,
        match=r"d\.ulg: not a ULog, DataFlash or tlog file \(first bytes: 89 50 4e 47",
    ):
        read_log(junk)
    with pytest.raises(LogFormatError, match=r"b\.ulg: is a DataFlash log, not a ULog"):
        read_ulog(df)
    with pytest.raises(LogFormatError, match=r"a\.tlog: is a ULog, not a DataFlash log"):
        read_dataflash(ulg)
    with pytest.raises(LogFormatError, match="empty file"):
        read_ulog(empty)
    with pytest.raises(LogFormatError) as err:
        read_dataflash(junk)
    assert "\n" not in str(err.value) and "d.ulg" in str(err.value)


# ---------------------------------------------------------------------------------------
# what flew


@pytest.mark.parametrize(
    ("params", "status", "kind"),
    [
        ({"MAV_TYPE": 12}, {"vehicle_type": 1}, "submarine"),  # PX4 UUV
        ({"MAV_TYPE": 10}, {"vehicle_type": 3}, "rover"),
        ({"MAV_TYPE": 11}, {"vehicle_type": 3}, "rover"),  # a boat
        ({"MAV_TYPE": 1}, {"vehicle_type": 2}, "fixed_wing"),
        ({"MAV_TYPE": 22}, {"vehicle_type": 1, "is_vtol": 1}, "vtol"),
        ({"MAV_TYPE": 13}, {"vehicle_type": 1}, "multirotor"),
        ({}, {"vehicle_type": 2}, "fixed_wing"),  # no MAV_TYPE: vehicle_status alone
        ({"MAV_TYPE": 4}, {"vehicle_type": 1}, "unknown"),  # a helicopter
    ],
)
def test_ulog_vehicle_type(
    tmp_path: Path, params: dict[str, int], status: dict[str, int], kind: str
) -> None:
    f = Flight(n=50)
    topics = [vehicle_attitude(f.t, f.q), vehicle_status(f.t[::10], 2, 1, system_id=9, **status)]
    log = read_ulog(write_ulog(tmp_path / "v.ulg", topics, params=params).path)
    assert log.vehicle.vehicle_type == kind and log.vehicle.autopilot == "px4"
    assert log.vehicle.sysid == 9  # vehicle_status.system_id without MAV_SYS_ID


@pytest.mark.parametrize(
    ("banner", "params", "kind", "mode"),
    [
        ("ArduSub V4.1.2 (abc)", {"FRAME_CONFIG": 1.0}, "submarine", "MODE_5"),  # no 5 in Sub
        ("ArduRover V4.5.0 (abc)", {"FRAME_CLASS": 2.0}, "rover", "LOITER"),  # a boat
        ("ArduPlane V4.5.0 (abc)", {"Q_ENABLE": 0.0}, "fixed_wing", "FBWA"),
        ("ArduPlane V4.5.0 (abc)", {"Q_ENABLE": 1.0}, "vtol", "FBWA"),
        ("ArduCopter V4.4.0 (abc)", {"FRAME_CLASS": 6.0}, "unknown", "LOITER"),  # a heli
        ("APM:Copter V3.6.12 (abc)", {"FRAME_CLASS": 2.0}, "multirotor", "LOITER"),
        ("", {}, "unknown", "MODE_5"),
    ],
)
def test_dataflash_vehicle_type(
    tmp_path: Path, flight: Flight, banner: str, params: dict[str, float], kind: str, mode: str
) -> None:
    msgs = flight.dataflash(banner)
    if not banner:
        del msgs["MSG"], msgs["PARM"]
    else:
        msgs["PARM"] = {
            "TimeUS": [1000] * len(params),
            "Name": list(params),
            "Value": list(params.values()),
        }
    log = read_dataflash(write_dataflash(tmp_path / "v.bin", msgs).path)
    assert log.vehicle.vehicle_type == kind
    assert log.vehicle.autopilot == ("ardupilot" if banner else "unknown")
    assert log.sessions[0].modes[0][1] == mode  # mode 5 named by the firmware's table
    if banner:
        assert banner.split(" (")[0] in log.vehicle.detail
