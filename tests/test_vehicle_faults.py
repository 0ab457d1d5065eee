"""Sensor and plant faults of the simulated vehicle: each kind does what its profile says,
to the channels it names, in its time window, from a seeded stream."""

from __future__ import annotations

import numpy as np
import pytest

from quadmrac_offboard.common.codec import MavCodec
from quadmrac_offboard.common.config import ExperimentConfig, bundled_config_path, load_config
from quadmrac_offboard.common.fault_profile import profile_from_table
from sim_bridge.autopilot import Autopilot
from sim_bridge.plant_backend import PaperPlant
from sim_bridge.vehicle_faults import VehicleFaults

DT = 0.004


def faults(*specs: dict[str, object], seed: int = 1) -> VehicleFaults:
    p = profile_from_table({"sensor": {"faults": list(specs)}}, "<t>")
    return VehicleFaults(p.sensor, p.plant, seed)


def series(vf: VehicleFaults, n: int = 2500, truth: np.ndarray | None = None) -> np.ndarray:
    x = np.zeros(8) if truth is None else truth
    return np.array([vf.measurement(k, k * DT, x.copy()) for k in range(n)])


def test_noise_bias_only_on_their_channels_and_window() -> None:
    vf = faults(
        {"kind": "noise", "channels": ["theta"], "std": 0.05},
        {"kind": "bias", "channels": ["phi"], "offset": 0.03, "start_s": 2.0, "duration_s": 3.0},
    )
    m = series(vf)
    t = np.arange(len(m)) * DT
    assert abs(np.std(m[:, 2]) - 0.05) < 0.004
    assert np.all(m[(t >= 2.0) & (t < 5.0), 0] == pytest.approx(0.03))
    assert np.all(m[(t < 2.0) | (t >= 5.0), 0] == 0.0)
    untouched = [1, 3, 4, 5, 6, 7]
    assert np.all(m[:, untouched] == 0.0)


def test_random_walk_grows_as_sqrt_t() -> None:
    ends = []
    for seed in range(200):
        vf = faults({"kind": "random_walk", "channels": ["psi"], "std": 0.01}, seed=seed)
        ends.append(series(vf, n=1001)[-1, 4])
    # Var after 4 s = std² t: sd 0.02; 200 walks estimate it within ~10 % (4 sd of the sd).
    assert abs(np.std(ends) - 0.01 * np.sqrt(4.0)) < 0.2 * 0.02


def test_spikes_rate_and_size() -> None:
    vf = faults(
        {"kind": "spikes", "channels": ["phi", "theta"], "amplitude": 0.3, "probability": 0.01}
    )
    m = series(vf, n=20000)
    hits = np.abs(m[:, [0, 2]]) > 0
    assert np.all(np.isclose(np.abs(m[:, [0, 2]][hits]), 0.3))
    rate = hits.mean()
    assert abs(rate - 0.01) < 4 * np.sqrt(0.01 * 0.99 / hits.size)
    assert vf.counts["spikes"] == hits.sum()


def test_stuck_holds_the_value_at_onset_then_releases() -> None:
    vf = faults({"kind": "stuck", "channels": ["phi"], "start_s": 1.0, "duration_s": 0.5})
    out = []
    for k in range(500):
        t = k * DT
        x = np.zeros(8)
        x[0] = np.sin(t)
        out.append(vf.measurement(k, t, x)[0])
    o, ts = np.array(out), np.arange(500) * DT
    w = (ts >= 1.0) & (ts < 1.5)
    assert np.all(o[w] == pytest.approx(np.sin(ts[w][0])))
    assert np.allclose(o[~w], np.sin(ts[~w]))


def test_delay_reports_the_measurement_of_delay_s_ago() -> None:
    vf = faults({"kind": "delay", "channels": ["phi", "theta"], "delay_s": 0.012})
    out = []
    for k in range(100):
        x = np.full(8, float(k))
        out.append(vf.measurement(k, k * DT, x))
    o = np.array(out)
    assert np.all(o[10:, 0] == np.arange(10, 100) - 3) and np.all(o[10:, 2] == o[10:, 0])
    assert np.all(o[:, 4] == np.arange(100))  # ψ not delayed


def test_one_instant_one_value_and_seeded_replay() -> None:
    spec = {"kind": "noise", "channels": ["phi"], "std": 0.1}
    a, b = faults(spec, seed=5), faults(spec, seed=5)
    x = np.zeros(8)
    assert np.array_equal(a.measurement(7, 0.028, x), a.measurement(7, 0.028, x))
    assert np.array_equal(series(faults(spec, seed=5)), series(b))
    assert not np.array_equal(series(faults(spec, seed=5)), series(faults(spec, seed=6)))


@pytest.fixture
def cfg() -> ExperimentConfig:
    return load_config(bundled_config_path("fault_suite.toml"))


def armed_vehicle(cfg: ExperimentConfig, table: dict[str, object]) -> Autopilot:
    p = profile_from_table(table, "<t>")
    ap = Autopilot(cfg, PaperPlant(cfg), VehicleFaults(p.sensor, p.plant, p.seed))
    mav = MavCodec(1, 191)
    arm = mav.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    for f in MavCodec(1, 1).feed(mav.pack(arm)):
        ap.handle(f)
    assert ap.armed
    return ap


def test_dropout_stops_the_state_streams_only(cfg: ExperimentConfig) -> None:
    ap = armed_vehicle(cfg, {"sensor": {"faults": [{"kind": "dropout", "probability": 0.25}]}})
    ap.outbox.clear()
    n = 1250
    ap.advance(n * 20)  # 5 s of 250 Hz ATTITUDE
    kinds = [m.get_type() for m in ap.outbox]
    att = kinds.count("ATTITUDE")
    assert abs(att / n - 0.75) < 4 * np.sqrt(0.25 * 0.75 / n)
    assert kinds.count("HEARTBEAT") >= 5  # the link itself is fine


def test_motor_efficiency_loss_pitches_the_vehicle(cfg: ExperimentConfig) -> None:
    """Rotor 1 at 50 %: τy = F3 - F1 > 0 under a hover command, so θ grows; an event sets
    it mid-flight and is announced."""
    ap = armed_vehicle(
        cfg,
        {"plant": {"events": [{"t_s": 0.5, "parameter": "motor1_efficiency", "value": 0.5}]}},
    )
    from sim_bridge.inner_loops import SP_ACTUATOR

    ap.offboard_sp.kind = SP_ACTUATOR
    ap.offboard_sp.values[:4] = [cfg.plant.mass_kg * cfg.plant.g_mps2 * 1.05, 0, 0, 0]
    ap.offboard_sp.t_s = 1e9  # keep the setpoint fresh (no failsafe in this test)
    ap.mode = (6, 0)
    ap.advance(round(0.5 / ap.dt))
    assert abs(ap.plant.truth()[2]) < 1e-6
    ap.advance(round(0.3 / ap.dt))
    assert ap.plant.truth()[2] > 0.05
    assert [e.kind for e in ap.events].count("fault") == 1
    assert ap.faults is not None and ap.faults.applied[0]["parameter"] == "motor1_efficiency"


def test_mass_change_mid_flight_reaches_the_plant(cfg: ExperimentConfig) -> None:
    ap = armed_vehicle(
        cfg, {"plant": {"events": [{"t_s": 0.2, "parameter": "mass_kg", "value": 2.5}]}}
    )
    ap.advance(round(0.3 / ap.dt))
    assert ap.plant.hover_thrust_n() == pytest.approx(2.5 * cfg.plant.g_mps2)
