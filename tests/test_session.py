"""The controller's flight logic (FlightSession) on a virtual clock, against the simulated
vehicle's logic (Autopilot), both without I/O: every message still goes through real
packing and decoding. The wall clock here is the vehicle's clock, advanced by hand."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from quadmrac_offboard.common.codec import Frame, MavCodec
from quadmrac_offboard.common.config import ExperimentConfig, bundled_config_path, load_config
from quadmrac_offboard.offboard.session import FlightSession, Phase
from sim_bridge.autopilot import Autopilot
from sim_bridge.plant_backend import PaperPlant
from tests.mav_harness import with_fields

Filter = Callable[[Frame], Frame | None]


class Loop:
    """Vehicle and controller exchanging frames; one control period per turn."""

    def __init__(self, cfg: ExperimentConfig, duration: float = 3.0) -> None:
        self.ap = Autopilot(cfg, PaperPlant(cfg))
        self.s = FlightSession(cfg, duration)
        self.vc = MavCodec(cfg.vehicle.sysid, cfg.vehicle.compid)
        self.cc = MavCodec(cfg.offboard.sysid, cfg.offboard.compid)
        self.period = round(cfg.run.control_period_s / self.ap.dt)
        self.wall = 0.0
        self.sent: list[Any] = []  # everything the controller sent
        self.to_ctrl: Filter = lambda f: f  # tamper with what the controller receives
        self.to_vehicle: Filter = lambda f: f
        self.extra: list[bytes] = []  # frames injected towards the controller

    def turn(self, deliver: bool = True) -> None:
        msgs, self.ap.outbox = self.ap.outbox, []
        data = b"".join(self.vc.pack(m) for m in msgs) + b"".join(self.extra)
        self.extra = []
        out: list[Any] = []
        if deliver:
            for f in self.cc.feed(data):
                g = self.to_ctrl(f)
                if g is not None:
                    out += self.s.on_frame(g, self.wall)
        out += self.s.on_timer(self.wall)
        self.sent += out
        for m in out:
            for f in self.vc.feed(self.cc.pack(m)):
                g = self.to_vehicle(f)
                if g is not None:
                    self.ap.handle(g)
        self.ap.advance(self.period)
        self.wall += self.period * self.ap.dt

    def run(self, seconds: float, deliver: bool = True) -> None:
        for _ in range(round(seconds / (self.period * self.ap.dt))):
            self.turn(deliver)
            if self.s.phase in (Phase.DONE, Phase.FAILED):
                return

    def until_done(self, limit_s: float = 30.0) -> None:
        self.run(limit_s)

    def until_phase(self, phase: Phase) -> None:
        # a method, not a loop in the test: mypy would keep lp.s.phase narrowed to the
        # phase waited for past the calls that change it
        while self.s.phase != phase:
            self.turn()

    def sent_types(self) -> list[str]:
        return [m.get_type() for m in self.sent]


@pytest.fixture
def cfg() -> ExperimentConfig:
    return load_config(bundled_config_path("demo.toml"))


def ack_filter(command: int, result: int, times: int = 1_000_000) -> Filter:
    """Replace the vehicle's COMMAND_ACK for ``command`` by ``result``, ``times`` times."""
    left = [times]
    codec = MavCodec(1, 1)

    def f(fr: Frame) -> Frame | None:
        m = fr.msg
        if m.get_type() == "COMMAND_ACK" and m.command == command and left[0] > 0:
            left[0] -= 1
            return codec.feed(codec.pack(codec.mav.command_ack_encode(command, result)))[0]
        return fr

    return f


def test_a_whole_flight_in_order(cfg: ExperimentConfig) -> None:
    lp = Loop(cfg, duration=3.0)
    lp.until_done()
    s = lp.s
    assert s.phase == Phase.DONE, s.error
    types = lp.sent_types()
    # Who it is (AUTOPILOT_VERSION), rates, then setpoints streamed for prestream_s before
    # OFFBOARD, then arming.
    cmds = [(i, m.command) for i, m in enumerate(lp.sent) if m.get_type() == "COMMAND_LONG"]
    order = [c for _, c in cmds]
    assert order[:3] == [512, 511, 511] and 176 in order and 400 in order
    i_mode = next(i for i, c in cmds if c == 176)
    i_arm = next(i for i, c in cmds if c == 400)
    streamed = types[:i_mode].count("SET_ACTUATOR_CONTROL_TARGET")
    assert streamed >= cfg.offboard.prestream_s * 250 - 1
    assert i_mode < i_arm
    # Land at the end, and heartbeats at 1 Hz of vehicle time throughout.
    assert order[-1] == 176 and lp.sent[cmds[-1][0]].param2 == 4  # AUTO (.LAND)
    hb = types.count("HEARTBEAT")
    assert abs(hb - lp.wall) <= 2, (hb, lp.wall)
    kinds = [e["kind"] for e in s.events]
    assert kinds[:4] == ["vehicle", "identified", "offboard", "armed"] and "flight_end" in kinds
    assert s.summary()["hand_over"]["confirmed"] == "AUTO.LAND"
    # Never a NaN or an out-of-range value on the wire.
    for m in lp.sent:
        if m.get_type() == "SET_ACTUATOR_CONTROL_TARGET":
            c = m.controls
            assert all(math.isfinite(v) for v in c)
            assert all(-1 <= v <= 1 for v in c[:3]) and 0 <= c[3] <= 1


def test_arming_refused_fails_cleanly(cfg: ExperimentConfig) -> None:
    lp = Loop(cfg)
    lp.to_ctrl = ack_filter(400, 4)  # MAV_RESULT_FAILED
    lp.until_done()
    assert lp.s.phase == Phase.FAILED
    assert lp.s.error == "vehicle refused to arm (MAV_RESULT 4)"


def test_offboard_denied_is_retried_then_given_up(cfg: ExperimentConfig) -> None:
    lp = Loop(cfg)
    lp.to_ctrl = ack_filter(176, 2, times=2)  # denied twice, then the real answer
    lp.until_done()
    assert lp.s.phase == Phase.DONE, lp.s.error
    assert [e["kind"] for e in lp.s.events].count("offboard_denied") == 2
    lp = Loop(cfg)
    lp.to_ctrl = ack_filter(176, 2)
    lp.until_done()
    assert lp.s.phase == Phase.FAILED and "refused OFFBOARD 4 times" in str(lp.s.error)


def _attitude_tamper(fn: Callable[[Any], Any]) -> Filter:
    codec = MavCodec(1, 1)

    def f(fr: Frame) -> Frame | None:
        m = fr.msg
        if m.get_type() != "ATTITUDE":
            return fr
        new = fn(m)
        if new is None:
            return None
        return codec.feed(codec.pack(new))[0]

    return f


def test_nan_telemetry_is_rejected_and_nothing_nan_is_sent(cfg: ExperimentConfig) -> None:
    lp = Loop(cfg, duration=2.0)
    n = [0]

    def nan_every_tenth(m: Any) -> Any:
        n[0] += 1
        if n[0] % 10 == 0:
            m = with_fields(m, roll=float("nan"))
        return m

    lp.to_ctrl = _attitude_tamper(nan_every_tenth)
    lp.until_done()
    assert lp.s.phase == Phase.DONE
    assert lp.s.record.meas_rejected > 0
    for m in lp.sent:
        if m.get_type() == "SET_ACTUATOR_CONTROL_TARGET":
            assert all(math.isfinite(v) for v in m.controls)


def test_duplicate_and_backward_timestamps(cfg: ExperimentConfig) -> None:
    lp = Loop(cfg, duration=2.0)
    n = [0]

    def tamper(m: Any) -> Any:
        n[0] += 1
        if n[0] == 600:  # in flight: the sample of 4 ms ago again (stale)
            m.time_boot_ms -= 4
        if n[0] == 700:  # the vehicle's clock jumps back 2 s (a reboot)
            m.time_boot_ms -= 2000
        return m

    lp.to_ctrl = _attitude_tamper(tamper)
    lp.until_done()
    assert lp.s.record.dt_rejected >= 1
    assert "time_reset" in [e["kind"] for e in lp.s.events]


def test_second_vehicle_is_reported_and_ignored(cfg: ExperimentConfig) -> None:
    lp = Loop(cfg, duration=2.0)
    other = MavCodec(7, 1)
    lp.run(0.5)
    for _ in range(5):
        lp.extra.append(other.pack(other.mav.heartbeat_encode(2, 12, 81, 0, 3, 3)))
        lp.extra.append(other.pack(other.mav.attitude_encode(9_999, 1.0, 1.0, 1.0, 0, 0, 0)))
        lp.turn()
    lp.until_done()
    assert lp.s.phase == Phase.DONE
    assert lp.s.other_vehicles == {7}


def test_link_loss_holds_then_resynchronises(cfg: ExperimentConfig) -> None:
    lp = Loop(cfg, duration=4.0)
    lp.until_phase(Phase.FLY)
    lp.run(1.0)
    before = len(lp.sent)
    theta_before = lp.s.ctrl.theta_hat.copy()
    lp.run(0.4, deliver=False)  # 0.4 s without telemetry: > the 0.2 s watchdog
    held = lp.sent[before:]
    kinds = [e["kind"] for e in lp.s.events]
    assert "link_lost" in kinds
    # hold_last: the last setpoint keeps going out while telemetry is lost.
    sps = [m for m in held if m.get_type() == "SET_ACTUATOR_CONTROL_TARGET"]
    assert sps and all(list(m.controls) == list(sps[0].controls) for m in sps)
    assert np.array_equal(lp.s.ctrl.theta_hat, theta_before)  # adaptation frozen
    lp.run(0.2)
    assert "link_recovered" in [e["kind"] for e in lp.s.events]
    assert lp.s.record.losses == 1 and 0.3 < lp.s.record.lost_s < 0.6
    # Back, but the vehicle's mode is unknown (a failsafe's mode change could have been
    # lost with the link): it controls with Θ̂ frozen until a heartbeat says OFFBOARD.
    assert lp.s.frozen and np.array_equal(lp.s.ctrl.theta_hat, theta_before)
    lp.run(1.0)  # the vehicle's 1 Hz heartbeat
    assert "offboard_confirmed" in [e["kind"] for e in lp.s.events]
    assert not lp.s.frozen
    assert not np.array_equal(lp.s.ctrl.theta_hat, theta_before)  # and adapts again
    lp.until_done()
    assert lp.s.phase == Phase.DONE


def test_a_lost_arm_ack_does_not_starve_the_offboard_stream(cfg: ExperimentConfig) -> None:
    """Found by the fault suite: the controller was silent until the arm ACK, so a lost
    ACK left the vehicle 1 s without setpoints and its failsafe fired before the retry."""
    lp = Loop(cfg, duration=2.0)
    dropped = [0]

    def drop_first_arm_ack(fr: Frame) -> Frame | None:
        m = fr.msg
        if m.get_type() == "COMMAND_ACK" and m.command == 400 and not dropped[0]:
            dropped[0] = 1
            return None
        return fr

    lp.to_ctrl = drop_first_arm_ack
    lp.until_done()
    assert dropped[0] == 1 and lp.s.phase == Phase.DONE, lp.s.error
    assert "offboard_lost" not in [e.kind for e in lp.ap.events]
    assert lp.s.samples == 500  # the whole 2 s flight, started after the retried ACK


def _cut(lp: Loop, seconds: float) -> None:
    """Nothing passes either way for ``seconds``."""
    lp.to_ctrl = lambda f: None
    lp.to_vehicle = lambda f: None
    lp.run(seconds)
    lp.to_ctrl = lambda f: f
    lp.to_vehicle = lambda f: f


@pytest.mark.parametrize("recovery", ["end", "resume"])
def test_failsafe_recovery_after_an_outage(cfg: ExperimentConfig, recovery: str) -> None:
    cfg = cfg.replace(offboard__failsafe_recovery=recovery)
    lp = Loop(cfg, duration=6.0)
    lp.until_phase(Phase.FLY)
    lp.run(1.0)
    theta = lp.s.ctrl.theta_hat.copy()
    _cut(lp, 1.6)  # > COM_OF_LOSS_T = 1 s: the vehicle fails safe to Position
    assert [e.kind for e in lp.ap.events].count("offboard_lost") == 1
    assert lp.s.record.losses == 1 and np.array_equal(lp.s.ctrl.theta_hat, theta)
    lp.until_done()
    kinds = [e["kind"] for e in lp.s.events]
    assert "left_offboard" in kinds and lp.s.phase == Phase.DONE, lp.s.error
    if recovery == "end":
        assert lp.s.recoveries == 0 and lp.s.samples < 2.7 * 250
        assert lp.s.error is not None and "left OFFBOARD" in lp.s.error  # an early end
    else:
        # Level hover for prestream_s, OFFBOARD again, and the flight flown to its end
        # with the Θ̂ it had (frozen through the gap, adapting after).
        assert lp.s.recoveries == 1 and "offboard_resumed" in kinds
        modes = [e.text for e in lp.ap.events if e.kind == "mode"]
        assert modes.count("Mode OFFBOARD") == 2
        assert lp.s.trace[-1][0] > 5.9
        assert not np.array_equal(lp.s.ctrl.theta_hat, theta)


def test_the_kernels_row_is_the_sessions_scalars(cfg: ExperimentConfig) -> None:
    """vt, t0, t_prev, last_hb_vt, z_up and vz_up live in the in-flight kernel's row: a
    write on either side is the other's (None is NaN in the row), and they read back as
    Python floats."""
    from quadmrac_offboard.offboard import period_kernel as pk

    s = FlightSession(cfg, 1.0)
    assert s.t0 is None and s.t_prev is None and math.isnan(s.row[pk.F_T0])
    s.t0, s.t_prev, s.vt, s.z_up, s.vz_up, s.last_hb_vt = 1.5, 2.25, 3.0, 4.0, -5.0, 0.75
    assert s.row[: pk.F_VZ_UP + 1].tolist() == [3.0, 1.5, 2.25, 0.75, 4.0, -5.0]
    s.row[pk.F_VT], s.row[pk.F_T_PREV], s.row[pk.F_Z_UP] = 7.0, 6.5, 1.25  # the kernel's
    assert (s.vt, s.t_prev, s.z_up) == (7.0, 6.5, 1.25) and type(s.vt) is float
    s.t_prev = None
    assert math.isnan(s.row[pk.F_T_PREV]) and s.t_prev is None


def test_diagnostics_are_built_only_while_a_ground_station_listens(
    cfg: ExperimentConfig,
) -> None:
    """The app clears GcsLink.listening while it has heard no ground station (it would
    drop them): no diagnostics are built then, their schedule still runs, and they come
    back at their rate once one listens."""
    lp = Loop(cfg, duration=4.0)
    lp.until_phase(Phase.FLY)
    gcs = lp.s.gcs
    lp.run(0.5)
    names = [m.get_type() for m in gcs.outbox]
    assert names.count("DEBUG_FLOAT_ARRAY") >= 4 and "NAMED_VALUE_FLOAT" in names
    gcs.outbox.clear()
    gcs.listening = False
    lp.run(0.5)
    assert gcs.outbox == [] and gcs.next_diag_vt > lp.s.vt
    gcs.listening = True
    lp.run(0.5)
    arrays = [m for m in gcs.outbox if m.get_type() == "DEBUG_FLOAT_ARRAY"]
    assert 4 <= len(arrays) <= 6  # 10 Hz of vehicle time, none made up for
