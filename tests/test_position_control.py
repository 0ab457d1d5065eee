"""The vehicle's PX4-like position controller (sim_bridge/position_control.py) and the
plant's translation (sim_bridge/translation.py): step responses and limits against their
parameters, PX4's SET_POSITION_TARGET type_mask rules, and the translation never touching
the attitude and altitude path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadmrac_offboard.common.config import bundled_config_path, load_config
from sim_bridge import offboard_setpoints as osp
from sim_bridge.inner_loops import N_SP, SP_ATTITUDE, SP_TRAJECTORY
from sim_bridge.plant_backend import PaperPlant
from sim_bridge.position_control import TS_ACC, TS_POS, TS_VEL, TS_YAW, TS_YAWRATE, params_vector
from sim_bridge.vehicle_params import make_table
from tests.mav_harness import Client

CFG = load_config(bundled_config_path("px4.toml"))


def plant_with(drag: float | None = None, **params: float) -> tuple[PaperPlant, dict[str, float]]:
    cfg = CFG if drag is None else CFG.replace(plant__drag_xy_ns_m=drag)
    p = PaperPlant(cfg)
    t = make_table(CFG, p.dt, lambda n, v: None)
    for k, v in params.items():
        t.get(k).value = v
    p.set_position_control(
        params_vector(
            t.value, CFG.vehicle.thrust_max_n, p.hover_thrust_n() / CFG.vehicle.thrust_max_n
        )
    )
    return p, {x.name: x.value for x in t.all()}


def hover_at(p: PaperPlant, alt: float) -> None:
    sp = np.full(N_SP, math.nan)
    sp[TS_POS : TS_POS + 3] = [0.0, 0.0, -alt]
    sp[TS_YAW] = 0.0
    p.step(SP_TRAJECTORY, sp, round(max(10.0, alt / 1.5) / p.dt))  # climbs at <= 3 m/s


def fly(p: PaperPlant, sp: np.ndarray, seconds: float) -> np.ndarray:
    """Samples every 10 ms: [t, n, e, up, vn, ve, vup, roll, pitch, yaw]."""
    rows = []
    n = round(0.01 / p.dt)
    for i in range(round(seconds / 0.01)):
        p.step(SP_TRAJECTORY, sp, n)
        x, h = p.truth(), p.horizontal()
        rows.append([i * 0.01, h[0], h[1], x[6], h[2], h[3], x[7], x[0], x[2], x[4]])
    return np.array(rows)


def cascade_reference(par: dict[str, float], step_m: float, seconds: float) -> np.ndarray:
    """PX4's horizontal cascade on an ideal double integrator (attitude instantaneous),
    at the controller's 4 ms: P on position, PID on velocity with D on the low-passed
    measured derivative. Position every 10 ms."""
    kp, kv = par["MPC_XY_P"], par["MPC_XY_VEL_P_ACC"]
    ki, kd = par["MPC_XY_VEL_I_ACC"], par["MPC_XY_VEL_D_ACC"]
    h = 0.004
    alpha = h / (h + 1.0 / (2.0 * math.pi * par["MPC_VELD_LP"]))
    p = v = integ = vd = v_prev = 0.0
    out, t = [], []
    for k in range(round(seconds / h)):
        e = kp * (step_m - p) - v
        vd += alpha * ((v - v_prev) / h - vd)
        v_prev = v
        a = kv * e + integ - kd * vd
        integ += e * ki * h
        p, v = p + v * h + 0.5 * a * h * h, v + a * h
        out.append(p)
        t.append((k + 1) * h)
    return np.interp((np.arange(round(seconds / 0.01)) + 1) * 0.01, t, out)


def test_position_step_follows_px4s_cascade_within_its_limits() -> None:
    p, par = plant_with()
    hover_at(p, 5.0)
    sp = np.full(N_SP, math.nan)
    sp[TS_POS : TS_POS + 3] = [5.0, 0.0, -5.0]
    sp[TS_YAW] = 0.0
    r = fly(p, sp, 15.0)
    ref = cascade_reference(par, 5.0, 15.0)
    # The full vehicle adds the attitude loops' lag to the ideal cascade: the acceleration
    # arrives about 1/MC_PITCH_P (0.15 s) late, so it may trail the reference by that
    # time at the peak speed (4.75 m/s: 0.73 m); the overshoot is the cascade's own (its
    # velocity integrator: 11 % on the ideal model), not the vehicle's.
    lag_m = par["MPC_XY_P"] * 5.0 / par["MC_PITCH_P"]
    assert np.max(np.abs(r[:, 1] - ref)) < lag_m
    assert abs(r[:, 1].max() - ref.max()) < 0.1
    assert abs(r[-1, 1] - 5.0) < 0.05
    # P on position: the velocity setpoint starts at MPC_XY_P x 5 m = 4.75 m/s
    assert r[:, 4].max() <= par["MPC_XY_P"] * 5.0
    tilt = np.degrees(np.arccos(np.cos(r[:, 7]) * np.cos(r[:, 8])))
    assert tilt.max() <= par["MPC_TILTMAX_AIR"] + 0.5
    assert np.all(np.abs(r[:, 3] - 5.0) < 0.3)  # altitude held through the manoeuvre


def test_velocity_and_tilt_limits_hold_on_large_steps() -> None:
    p, _ = plant_with(MPC_XY_VEL_MAX=4.0, MPC_TILTMAX_AIR=25.0)
    hover_at(p, 5.0)
    sp = np.full(N_SP, math.nan)
    sp[TS_POS : TS_POS + 3] = [200.0, 0.0, -5.0]
    r = fly(p, sp, 12.0)
    speed = np.hypot(r[:, 4], r[:, 5])
    assert speed.max() <= 4.0 * 1.05  # MPC_XY_VEL_MAX (5 % for the velocity loop's overshoot)
    assert speed[-200:].mean() == pytest.approx(4.0, rel=0.05)  # flies at the limit
    tilt = np.degrees(np.arccos(np.cos(r[:, 7]) * np.cos(r[:, 8])))
    assert tilt.max() <= 25.0 + 0.5  # MPC_TILTMAX_AIR (inner-loop tracking error)


def vertical_reference(par: dict[str, float], z0: float, z1: float, seconds: float) -> np.ndarray:
    """PX4's vertical cascade on an ideal double integrator: P on altitude with the
    velocity setpoint clamped to [-MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN], PI on velocity.
    Up-speed every 10 ms."""
    kp, kv, ki, h = par["MPC_Z_P"], par["MPC_Z_VEL_P_ACC"], par["MPC_Z_VEL_I_ACC"], 0.004
    z, v, integ, out, t = -z0, 0.0, 0.0, [], []
    for k in range(round(seconds / h)):
        vsp = min(max(kp * (-z1 - z), -par["MPC_Z_VEL_MAX_UP"]), par["MPC_Z_VEL_MAX_DN"])
        e = vsp - v
        a = kv * e + integ
        integ += e * ki * h
        z, v = z + v * h + 0.5 * a * h * h, v + a * h
        out.append(-v)
        t.append((k + 1) * h)
    return np.interp((np.arange(round(seconds / 0.01)) + 1) * 0.01, t, out)


@pytest.mark.parametrize(
    ("target_up", "limit"), [(80.0, "MPC_Z_VEL_MAX_UP"), (0.5, "MPC_Z_VEL_MAX_DN")]
)
def test_vertical_velocity_limits(target_up: float, limit: str) -> None:
    p, par = plant_with()
    hover_at(p, 30.0)
    sp = np.full(N_SP, math.nan)
    sp[TS_POS : TS_POS + 3] = [0.0, 0.0, -target_up]
    r = fly(p, sp, 8.0)
    ref = vertical_reference(par, 30.0, target_up, 8.0)
    # The velocity setpoint is clamped to the limit; the PI loop's zero (at -I/P) makes
    # the speed overshoot it a little, as on the ideal cascade: the peak agrees with the
    # reference's within 2 % of the limit, and both settle at the limit.
    speed, ref_speed = np.abs(r[:, 6]), np.abs(ref)
    assert abs(speed.max() - ref_speed.max()) < 0.02 * par[limit]
    assert ref_speed.max() < 1.1 * par[limit]
    assert speed[600:800].mean() == pytest.approx(par[limit], rel=0.01)


def test_velocity_setpoint_and_yaw_rate_feed_forward() -> None:
    p, _ = plant_with()
    hover_at(p, 5.0)
    sp = np.full(N_SP, math.nan)
    sp[TS_VEL : TS_VEL + 3] = [2.0, -1.0, 0.0]
    sp[TS_YAWRATE] = 0.5
    r = fly(p, sp, 6.0)
    assert r[-1, 4] == pytest.approx(2.0, abs=0.05) and r[-1, 5] == pytest.approx(-1.0, abs=0.05)
    yaw_rate = (r[-1, 9] - r[-101, 9]) / 1.0
    assert yaw_rate == pytest.approx(0.5, rel=0.05)


def test_acceleration_only_setpoint_tilts_the_thrust() -> None:
    p, _ = plant_with(drag=0.0)
    hover_at(p, 5.0)
    sp = np.full(N_SP, math.nan)
    sp[TS_ACC : TS_ACC + 3] = [1.0, 0.0, 0.0]
    sp[TS_VEL + 2] = 0.0  # hold altitude by velocity
    r = fly(p, sp, 2.0)
    accel = (r[-1, 4] - r[-101, 4]) / 1.0
    assert accel == pytest.approx(1.0, rel=0.1)


def test_translation_does_not_feed_back_into_attitude_and_altitude() -> None:
    """Drag, wind and gusts change x, y only: the eight states of the paper's equations
    are bit for bit those of a plant without them."""
    calm = PaperPlant(CFG)
    windy_cfg = CFG.replace(
        plant__drag_xy_ns_m=2.0, plant__wind_ned_mps=[5.0, -3.0], plant__gust_std_mps=2.0
    )
    windy = PaperPlant(windy_cfg)
    sp = np.array([0.15, -0.1, 0.3, 0.55 * CFG.vehicle.thrust_max_n])
    for pl in (calm, windy):
        pl.step(SP_ATTITUDE, sp, 3000)
    assert np.array_equal(calm.truth(), windy.truth())
    assert not np.allclose(calm.horizontal(), windy.horizontal())


MAV = Client().mav


def _target(mask: int, frame: int = 1, **kw: float) -> object:
    f = dict(x=1.0, y=2.0, z=-3.0, vx=0.5, vy=0.6, vz=0.7, afx=0.1, afy=0.2, afz=0.3,
             yaw=0.4, yaw_rate=0.2)  # fmt: skip
    f.update(kw)
    return MAV.set_position_target_local_ned_encode(0, 1, 1, frame, mask, *f.values())


@pytest.mark.parametrize(
    ("mask", "finite"),
    [
        (0x09F8, {"pos", "yaw"}),  # MAVSDK set_position_ned
        (0x09C7, {"vel", "yaw"}),  # set_velocity_ned
        (0x09C0, {"pos", "vel", "yaw"}),  # set_position_velocity_ned
        (0x0800, {"pos", "vel", "acc", "yaw"}),  # ..._acceleration_ned
        (0x0C3F, {"acc"}),  # set_acceleration_ned
    ],
)
def test_type_masks_as_px4_reads_them(mask: int, finite: set[str]) -> None:
    kind, sp = osp.position_target(_target(mask), 0.0)
    assert kind == SP_TRAJECTORY
    got = {
        name
        for name, sl in (("pos", TS_POS), ("vel", TS_VEL), ("acc", TS_ACC))
        if np.all(np.isfinite(sp[sl : sl + 3]))
    }
    if math.isfinite(sp[TS_YAW]):
        got.add("yaw")
    assert got == finite
    assert not math.isfinite(sp[TS_YAWRATE]) or not mask & 2048


def test_body_frame_velocity_is_turned_by_the_heading() -> None:
    _, sp = osp.position_target(_target(0x05C7, frame=8, vx=2.0, vy=0.0, vz=-1.0), math.pi / 2)
    assert sp[TS_VEL : TS_VEL + 3] == pytest.approx([0.0, 2.0, -1.0], abs=1e-9)  # east
    assert np.all(np.isnan(sp[TS_POS : TS_POS + 3]))  # no position in a body frame


@pytest.mark.parametrize(
    ("msg", "why"),
    [
        (_target(0x1FF | 0xC00), "nothing to control"),
        (_target(0x1C0 & ~0x1C0 | 0x200), "force"),
        (_target(0x09F8, frame=7), "frame"),
        (_target(0x09F8, x=math.inf), "non-finite"),
    ],
)
def test_setpoints_px4_drops(msg: object, why: str) -> None:
    with pytest.raises(osp.Rejected, match=why):
        osp.position_target(msg, 0.0)


def test_global_int_projects_about_home() -> None:
    m = MAV.set_position_target_global_int_encode(
        0, 1, 1, 6, 0x09F8, int(47.397742e7 + 900), int(8.545594e7), 12.0, 0, 0, 0, 0, 0, 0,
        0.0, 0.0,
    )  # fmt: skip

    def to_local(lat: float, lon: float, alt: float, frame: int) -> np.ndarray:
        from sim_bridge.geo import MapProjection

        n, e = MapProjection(47.397742, 8.545594).project(lat, lon)
        return np.array([n, e, -alt if frame == 6 else -(alt - 488.0)])

    _, sp = osp.position_target(m, 0.0, to_local)
    assert sp[TS_POS] == pytest.approx(10.0, abs=0.01)  # 900e-7 deg of latitude ≈ 10 m
    assert sp[TS_POS + 2] == pytest.approx(-12.0)


def test_trajectory_setpoint_layout() -> None:
    """offboard_setpoints.position_target builds the vector in this order."""
    from sim_bridge.position_control import N_TS, TS_TILT

    assert (TS_POS, TS_VEL, TS_ACC, TS_YAW, TS_YAWRATE, TS_TILT, N_TS) == (0, 3, 6, 9, 10, 11, 12)
