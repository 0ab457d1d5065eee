"""`quadmrac replay` on the logs users have: the real PX4 ULog fixture, ULogs and DataFlash
logs written by tests/log_writers.py, tlogs written here with pymavlink's ardupilotmega
dialect (an ArduPilot vehicle's AHRS, RADIO, ESC telemetry), and damaged copies of each.
What is checked: the format told by the bytes, sessions replayed on their own (time never
back, lines broken at gaps), the references (yaw errors wrapped), the warnings and
--strict, and that damage is counted, never raised."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm

from quadmrac_offboard.cli import main
from quadmrac_offboard.common.config import ExperimentConfig, bundled_config_path, load_config
from quadmrac_offboard.common.errors import QuadmracError
from quadmrac_offboard.control.trace import TR_T, column, core_finite
from quadmrac_offboard.logs import read_log
from quadmrac_offboard.logs.tlog_reader import read_tlog
from quadmrac_offboard.offboard import signals
from quadmrac_offboard.replay import (
    COLUMNS,
    _broken,
    _envelope,
    read_any,
    replay_log,
    session_inputs,
    stream,
    unwrap_heading,
)
from tests.log_writers import vehicle_attitude, write_dataflash, write_ulog
from tests.test_logs import Flight, _reset_flight

REPO = Path(__file__).resolve().parent.parent
FIXTURE = REPO / "tests" / "fixtures" / "ulog" / "sample_log_small.ulg"
T0_US = 1_765_000_000_000_000
COL = {name: i for i, name in enumerate(COLUMNS)}


@pytest.fixture(scope="module")
def cfg() -> ExperimentConfig:
    return load_config(bundled_config_path("demo.toml"))


def _wrap(a: Any) -> Any:
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


# ---------------------------------------------------------------------------------------
# tlogs written here


class TlogOut:
    """Records of one or more senders (pymavlink's ardupilotmega dialect) in order."""

    def __init__(self) -> None:
        self.records: list[bytes] = []
        self.mavs: dict[tuple[int, int], Any] = {}

    def send(self, t_us: int, msg: Any, sysid: int = 1, compid: int = 1) -> None:
        mav = self.mavs.setdefault(
            (sysid, compid), apm.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        )
        self.records.append(struct.pack(">Q", t_us) + msg.pack(mav))

    def write(self, path: Path) -> Path:
        path.write_bytes(b"".join(self.records))
        return path


def ardupilot_tlog(
    path: Path,
    seconds: float = 20.0,
    hz: float = 50.0,
    yaw_rate: float = 0.0,
    mav_type: int = apm.MAV_TYPE_QUADROTOR,
    boot_ms: int = 1000,
) -> Path:
    """An ArduCopter as Mission Planner records it: heartbeats (LOITER, armed), ATTITUDE,
    GLOBAL_POSITION_INT, and the ardupilotmega messages AHRS, RADIO and
    ESC_TELEMETRY_1_TO_4, which the common dialect does not know."""
    out = TlogOut()
    n = int(seconds * hz)
    for i in range(n):
        t_ms = boot_ms + round(i * 1000 / hz)
        t_us = T0_US + t_ms * 1000
        if i % int(hz) == 0:
            armed = apm.MAV_MODE_FLAG_SAFETY_ARMED | apm.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            out.send(
                t_us,
                apm.MAVLink_heartbeat_message(
                    mav_type, apm.MAV_AUTOPILOT_ARDUPILOTMEGA, armed, 5, 4, 3
                ),
            )
            out.send(t_us, apm.MAVLink_radio_message(180, 170, 0, 90, 80, 0, 0))
            out.send(t_us, apm.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), 255, 190)  # a GCS
        yaw = float(_wrap(0.3 + yaw_rate * i / hz))
        roll = 0.05 * math.sin(i / hz)
        out.send(
            t_us,
            apm.MAVLink_attitude_message(
                t_ms, roll, -0.02, yaw, 0.05 * math.cos(i / hz), 0, yaw_rate
            ),
        )
        if i % 5 == 0:
            out.send(t_us, apm.MAVLink_ahrs_message(0.001, 0.002, 0.0, 0, 0, 0.1, 0.1))
            out.send(
                t_us,
                apm.MAVLink_global_position_int_message(
                    t_ms, 0, 0, 100_000, 2_500, 0, 0, -10, 65535
                ),
            )
            out.send(t_us, apm.MAVLink_esc_telemetry_1_to_4_message(*([[20] * 4] + [[0] * 4] * 5)))
    return out.write(path)


def test_ardupilot_tlog_decodes_with_the_fullest_dialect(
    tmp_path: Path, cfg: ExperimentConfig
) -> None:
    path = ardupilot_tlog(tmp_path / "copter.tlog")
    _, _, rep = read_tlog(path)
    assert not rep.skipped, rep.as_dict()  # no "unknown message id": all dialects known
    log = read_log(path)
    for name in ("AHRS", "RADIO", "ESC_TELEMETRY_1_TO_4", "ATTITUDE", "GLOBAL_POSITION_INT"):
        assert name in log.topics, name
    assert log.topics["ATTITUDE"].rate_hz == pytest.approx(50.0)
    assert log.topics["HEARTBEAT"].instances == 2
    v = log.vehicle
    assert (v.autopilot, v.vehicle_type, v.sysid, v.compid) == ("ardupilot", "multirotor", 1, 1)
    (s,) = log.sessions
    assert s.modes == [(1.0, "LOITER")] and s.armed.all()
    assert s.sources["altitude"] == "GLOBAL_POSITION_INT.relative_alt"
    assert np.nanmax(np.abs(s.z_m - 2.5)) < 1e-12
    res = replay_log(cfg, log)
    assert res.summary["warnings"] == [] and len(res.rows) == len(s)
    assert res.summary["reference"].startswith("level")  # ArduPilot sends no ATTITUDE_TARGET


def test_yaw_reference_wrapped_on_a_spinning_vehicle(tmp_path: Path, cfg: ExperimentConfig) -> None:
    """Thirteen turns in 40 s: the heading crosses ±π 26 times. `level` follows the
    heading, so the yaw error stays the reference model's lag behind a 2 rad/s ramp (about
    0.48 in ‖e‖ with demo.toml's ωn and ξ), instead of growing by 2π a turn; the
    measurement the step gets is continuous."""
    path = ardupilot_tlog(tmp_path / "spin.tlog", seconds=40.0, yaw_rate=2.0)
    res = replay_log(cfg, read_log(path), reference="level")
    a = res.rows
    psi, r_yaw = a[:, COL["psi"]], a[:, COL["r_yaw"]]
    assert psi[-1] - psi[0] == pytest.approx(2.0 * (len(a) - 1) / 50.0, rel=1e-6)
    assert np.max(np.abs(np.diff(psi))) < 0.05  # continuous: no 2π steps
    assert np.max(np.abs(r_yaw - psi)) < 1e-9  # follows the heading exactly
    e = a[:, COL["e_norm_yaw"]]
    assert np.max(e) < 1.5  # the start-up transient; held at one heading: 80 rad by the end
    steady = e[len(e) // 2 :]
    assert np.ptp(steady) < 1e-3 and steady.max() < 0.6  # a constant lag, not a growing one
    assert core_finite(a)


def test_unwrap_heading_keeps_the_numbers_without_a_crossing() -> None:
    yaw = np.array([0.1, 0.2, 0.30000000000000004, -0.4])
    assert np.array_equal(unwrap_heading(yaw), yaw)  # bit for bit
    crossing = np.array([3.1, -3.1, -2.9, 3.0])
    got = unwrap_heading(crossing)
    assert np.allclose(np.diff(got), [2 * math.pi - 6.2, 0.2, 5.9 - 2 * math.pi])
    assert got[1] == -3.1 + 2 * math.pi


def test_measurements_are_the_flights_measurement(cfg: ExperimentConfig) -> None:
    """signals.measurements (a whole log at once) gives measurement()'s numbers."""
    rng = np.random.default_rng(3)
    a = rng.normal(0, 0.5, (6, 500))
    z, vz = rng.normal(0, 1, (2, 500))
    many = signals.measurements(a[0], a[1], a[2], a[3], a[4], a[5], z, vz)

    class Att:
        def __init__(self, k: int) -> None:
            self.roll, self.pitch, self.yaw = a[0, k], a[1, k], a[2, k]
            self.rollspeed, self.pitchspeed, self.yawspeed = a[3, k], a[4, k], a[5, k]

    one = np.array([signals.measurement(Att(k), z[k], vz[k]) for k in range(500)])
    assert np.array_equal(many, one)


# ---------------------------------------------------------------------------------------
# the real PX4 log, and logs written by the tests


def test_real_ulog_fixture_replays(
    tmp_path: Path, cfg: ExperimentConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    res = replay_log(cfg, read_log(FIXTURE))
    s = res.summary
    assert s["format"] == "ulog" and s["vehicle_type"] == "vtol" and len(s["sessions"]) == 1
    assert s["samples"] == 1297  # 1298 attitude samples, the first before any rates
    assert 204 < s["attitude_rate_hz"] < 205
    assert s["reference"] == "recorded: vehicle_attitude_setpoint.q_d, every sample"
    assert s["altitude_source"] == "vehicle_local_position"
    (w,) = s["warnings"]
    assert "VTOL" in w and "not a multirotor" in w and "\n" not in w
    assert core_finite(res.rows)
    # the recorded setpoints and actuators beside the MRAC's commands
    assert np.isfinite(res.rows[:, COL["rec_sp_roll"]]).all()
    assert np.isfinite(res.rows[10:, COL["rec_act_3"]]).all()
    # the CLI: a one-line warning, the files; --strict refuses in one line, exit 2
    out = tmp_path / "r"
    assert main(["replay", str(FIXTURE), "--out", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a multirotor" in err
    assert json.loads((out / "replay_summary.json").read_text())["samples"] == 1297
    assert main(["replay", str(FIXTURE), "--out", str(out), "--strict", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--strict" in err and "Traceback" not in err


def test_real_ulog_replays_with_the_px4_config_and_its_auto_output(tmp_path: Path) -> None:
    """px4.toml's offboard.output is "auto" (the rates output on PX4 >= 1.14): replay builds
    its controller for rates and labels its plots so (a KeyError 'auto' in the plots
    before)."""
    out = tmp_path / "r"
    assert main(["replay", str(FIXTURE), "--config", "px4.toml", "--out", str(out), "-q"]) == 0
    assert (out / "replay_commands.png").stat().st_size > 1000


@pytest.mark.parametrize("fmt", ["ulog", "dataflash"])
def test_written_logs_replay_on_their_own_numbers(
    tmp_path: Path, cfg: ExperimentConfig, fmt: str
) -> None:
    """A written flight (8 s at 250 Hz crossing ±π in yaw) replayed: the measurement is
    the log's (Euler rates from its body rates), `recorded` follows its setpoints with
    the yaw error the wrapped difference, `level` holds roll and pitch at 0."""
    f = Flight()
    if fmt == "ulog":
        path = f.write_ulog(tmp_path / "f.ulg").path
    else:
        path = write_dataflash(tmp_path / "f.bin", f.dataflash()).path
    log = read_log(path)
    (s,) = log.sessions
    res = replay_log(cfg, log, reference="recorded")
    a = res.rows
    assert len(a) == len(s) - 1  # the first sample comes before any rates
    inp = session_inputs(s)
    assert np.array_equal(a[:, COL["phi"] : COL["phi"] + 8], inp.meas[1:])
    assert np.allclose(a[:, COL["r_roll"]], s.sp_roll[1:])
    dyaw = a[:, COL["r_yaw"]] - a[:, COL["psi"]]
    assert np.allclose(dyaw, _wrap(s.sp_yaw[1:] - s.yaw[1:]), atol=1e-12)
    assert np.max(np.abs(dyaw)) < 1e-4  # the setpoint is the heading: no 2π anywhere
    assert res.summary["sessions"][0]["reference"] == "recorded"
    lvl = replay_log(cfg, log, reference="level").rows
    assert np.all(lvl[:, COL["r_roll"]] == 0) and np.all(lvl[:, COL["r_pitch"]] == 0)
    assert np.array_equal(lvl[:, COL["r_yaw"]], lvl[:, COL["psi"]])
    assert res.summary["warnings"] == [] and core_finite(a)


def test_sessions_replayed_on_their_own_and_never_back(
    tmp_path: Path, cfg: ExperimentConfig
) -> None:
    """A ULog with a reboot (the clock back to 5 s) and a flight with a 1.5 s hole: each
    session starts the controller afresh; replay time only goes forward; durations are
    the sessions' own; the plots' lines break between sessions."""
    from tests.log_writers import UlogTopic

    a, b = _reset_flight()
    topics = []
    for ta, tb in zip(a.topics(), b.topics(), strict=True):
        data = {
            k: np.concatenate([np.asarray(ta.data[k]), np.asarray(tb.data[k])]) for k in ta.data
        }
        write = np.concatenate(
            [np.asarray(ta.data["timestamp"]), np.asarray(tb.data["timestamp"]) + 10**9]
        )
        topics.append(UlogTopic(ta.name, ta.fields, data, write_us=write.astype(np.int64)))
    log = read_log(write_ulog(tmp_path / "reset.ulg", topics, params={"MAV_TYPE": 2}).path)
    res = replay_log(cfg, log)
    s = res.summary
    assert [p["starts"] for p in s["sessions"]] == [
        "log start",
        "after a reboot (the vehicle's clock restarted)",
    ]
    assert s["reboots"] == 1 and s["duration_s"] == pytest.approx(log.duration_s)
    assert s["duration_s"] == pytest.approx(999 * 0.004 + 749 * 0.004)
    t = res.rows[:, TR_T]
    assert np.all(np.diff(t) > 0)  # never backwards
    second = res.rows[res.rows[:, column("time_boot_s")] < 10.0]
    # the second session starts the reference models at its own first sample
    assert second[0, COL["xm_roll"]] == pytest.approx(second[0, COL["phi"]], abs=0.05)
    broken = _broken(res.rows, TR_T, 0.004)
    assert len(broken) == len(res.rows) + 1 and np.isnan(broken[999, TR_T])
    env = _envelope(broken, 100)  # drawn as an envelope, the break stays
    assert len(env) < len(broken) // 3 and np.isnan(env[:, TR_T]).sum() == 1
    i = int(np.flatnonzero(np.isnan(env[:, TR_T]))[0])
    assert env[i - 1, TR_T] < t[998] + 1e-9 and env[i + 1, TR_T] > t[999] - 1e-9
    assert np.nanmax(env[:, COL["phi"]]) == res.rows[:, COL["phi"]].max()  # peaks kept

    f = Flight(n=1000)
    keep = np.ones(1000, bool)
    keep[400:775] = False  # a 1.5 s hole
    topics2 = f.topics()
    topics2[0] = vehicle_attitude(f.t[keep], f.q[keep])
    res = replay_log(cfg, read_log(write_ulog(tmp_path / "gap.ulg", topics2).path))
    s = res.summary
    assert s["gaps"] == 1 and [p["samples"] for p in s["sessions"]] == [399, 225]
    t = res.rows[:, TR_T]
    assert np.all(np.diff(t) > 0)
    # a hole on one clock keeps its length on the replay's time axis
    assert s["sessions"][1]["t_start_s"] - t[398] == pytest.approx(0.004 * 376, abs=1e-6)


def test_envelope_of_a_column_without_values_is_nan_and_silent() -> None:
    """A column with no value in a pixel run (an altitude the log lacks) gives NaN there,
    without numpy's all-NaN warning (it was printed by every replay of such a log)."""
    import warnings

    rows = np.zeros((3000, 3))
    rows[:, TR_T] = np.arange(3000) * 0.004
    rows[:, 1] = np.sin(rows[:, TR_T])
    rows[:, 2] = np.nan
    rows[:40, 2] = 1.0  # runs of 30 samples: one full, one a third full, the rest empty
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = _envelope(rows, 100)
    assert (env[:4, 2] == 1.0).all() and np.isnan(env[4:, 2]).all()
    assert np.all(np.diff(env[::2, TR_T]) > 0)  # each run at its mean time
    assert env[:, 1].max() == rows[:, 1].max() and env[:, 1].min() == rows[:, 1].min()


def test_submarine_and_slow_logs_warned_or_refused(
    tmp_path: Path, cfg: ExperimentConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    sub = ardupilot_tlog(tmp_path / "sub.tlog", mav_type=apm.MAV_TYPE_SUBMARINE)
    log = read_any(sub)
    (w,) = replay_log(cfg, log).summary["warnings"]
    assert "a submarine" in w and "MAV_TYPE=12" in w
    with pytest.raises(QuadmracError, match="refused: --strict"):
        replay_log(cfg, log, strict=True)
    assert main(["replay", str(sub), "--out", str(tmp_path / "o"), "--strict", "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "submarine" in err

    slow = ardupilot_tlog(tmp_path / "slow.tlog", hz=4.0)
    s = replay_log(cfg, read_any(slow)).summary
    (w,) = s["warnings"]
    assert "attitude at 4.0 Hz (below 30 Hz)" in w and "4 ms sub-steps" in w
    assert main(["replay", str(slow), "--out", str(tmp_path / "o2"), "--strict", "-q"]) == 2
    assert "4.0 Hz" in capsys.readouterr().err
    # the DataFlash log of an ArduSub
    f = Flight(n=300)
    df = write_dataflash(tmp_path / "sub.bin", f.dataflash("ArduSub V4.1.2 (abc)")).path
    (w,) = replay_log(cfg, read_any(df)).summary["warnings"]
    assert "a submarine" in w


def test_format_told_by_the_bytes(tmp_path: Path) -> None:
    f = Flight(n=400)
    ulg = f.write_ulog(tmp_path / "looks.tlog").path  # a ULog named .tlog
    df = write_dataflash(tmp_path / "looks.ulg", f.dataflash()).path
    tl = ardupilot_tlog(tmp_path / "looks.bin", seconds=3.0)
    for p, fmt in ((ulg, "ulog"), (df, "dataflash"), (tl, "tlog")):
        out = tmp_path / f"o_{fmt}"
        assert main(["replay", str(p), "--out", str(out), "-q"]) == 0
        assert json.loads((out / "replay_summary.json").read_text())["format"] == fmt
    with pytest.raises(QuadmracError, match=r"looks\.tlog: is a PX4 ULog; --stream re-sends"):
        stream(str(ulg), ("127.0.0.1", 9), 1.0, None, True)
    with pytest.raises(QuadmracError, match="no ATTITUDE from system 7 in the log"):
        replay_log(load_config(bundled_config_path("demo.toml")), read_any(tl, sysid=7))
    junk = tmp_path / "junk.ulg"
    junk.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(200))
    with pytest.raises(QuadmracError, match=r"junk\.ulg: not a ULog, DataFlash or tlog"):
        read_any(junk)


# ---------------------------------------------------------------------------------------
# damaged copies: counted, never raised


def _damaged_copies(path: Path, tmp_path: Path, seed: int) -> list[Path]:
    rng = np.random.default_rng(seed)
    data = path.read_bytes()
    out = []
    for i, cut in enumerate(sorted(rng.integers(1, len(data), 6).tolist())):
        p = tmp_path / f"{path.stem}_cut{i}{path.suffix}"
        p.write_bytes(data[:cut])
        out.append(p)
    for i, at in enumerate([0, *rng.integers(0, len(data) - 4096, 5).tolist()]):
        b = bytearray(data)
        b[at : at + 4096] = bytes(4096)
        p = tmp_path / f"{path.stem}_zero{i}{path.suffix}"
        p.write_bytes(bytes(b))
        out.append(p)
    return out


def test_damaged_logs_replay_or_say_why(tmp_path: Path, cfg: ExperimentConfig) -> None:
    """Truncated and zero-filled copies of each format: replayed as far as they go, the
    damage counted in the summary; with nothing left, the one-line 'nothing to replay'."""
    f = Flight(n=1500)
    sources = [
        f.write_ulog(tmp_path / "a.ulg").path,
        write_dataflash(tmp_path / "b.bin", f.dataflash()).path,
        ardupilot_tlog(tmp_path / "c.tlog", seconds=10.0),
    ]
    for k, src in enumerate(sources):
        full = replay_log(cfg, read_any(src))
        for p in _damaged_copies(src, tmp_path, seed=k):
            try:
                log = read_any(p)
            except QuadmracError as exc:  # only a file whose every byte of magic is gone
                assert "\n" not in str(exc) and "zero" in p.name, (p.name, exc)
                continue
            try:
                res = replay_log(cfg, log)
            except QuadmracError as exc:
                assert "nothing to replay" in str(exc) and not log.sessions, p.name
                continue
            assert res.summary["damage"] or "cut" in p.name, p.name
            assert len(res.rows) <= len(full.rows) and core_finite(res.rows), p.name
            assert np.all(np.diff(res.rows[:, TR_T]) > 0), p.name


def test_zero_filled_start_of_a_tlog_is_read_as_a_damaged_tlog(tmp_path: Path) -> None:
    src = ardupilot_tlog(tmp_path / "c.tlog", seconds=5.0)
    b = bytearray(src.read_bytes())
    b[:4096] = bytes(4096)
    p = tmp_path / "z.tlog"
    p.write_bytes(bytes(b))
    log = read_log(p)
    assert log.format == "tlog" and log.damage["zero-filled gap"] == 1
    assert len(log.sessions) == 1 and len(log.sessions[0]) > 150
