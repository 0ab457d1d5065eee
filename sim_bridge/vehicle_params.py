"""The vehicle's parameter table: every PX4 parameter whose behaviour this simulator
implements, with PX4's name, type, default and range, and the project's own SIM_* physics.

Defaults are PX4 v1.14's (the parameter files named per group; docs/mavlink.md lists where
each acts). Where a ``[vehicle]`` config field exists (COM_OF_LOSS_T <- offboard_loss_s,
...) the field's value is the default; ``vehicle.px4_params`` ("NAME=VALUE" strings)
overrides any of them at boot.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.params import INT32, REAL32, ParamTable

# (name, type, default, min, max, doc) in PX4's units. The min/max are PX4's documented
# ranges; a PARAM_SET outside them is refused (PX4 itself only warns in QGC), so that no
# in-range value can put the vehicle's arithmetic out of its domain.
Spec = tuple[str, int, float, float, float, str]

PX4_SPECS: tuple[Spec, ...] = (
    # src/modules/mavlink/mavlink_params.c, src/lib/systemlib/system_params.c
    ("SYS_FAILURE_EN", INT32, 0, 0, 1, "enable MAV_CMD_INJECT_FAILURE"),
    ("SYS_HITL", INT32, 0, -1, 2, "hardware in the loop (always 0 here)"),
    # src/modules/commander/commander_params.c
    ("COM_ARM_WO_GPS", INT32, 1, 0, 2, "arming without GPS: 0 deny, 1 allow (warn), 2 allow"),
    ("COM_RC_IN_MODE", INT32, 4, 0, 4, "manual control input (4: none, as in SITL without RC)"),
    ("NAV_RCL_ACT", INT32, 2, 0, 6, "manual control loss action: 1 Hold 2 Return 3 Land ..."),
    ("COM_TAKEOFF_ACT", INT32, 0, 0, 1, "after takeoff: 0 Hold, 1 Mission"),
    ("COM_SPOOLUP_TIME", REAL32, 1.0, 0.0, 30.0, "arming to takeoff delay (s)"),
    # src/modules/navigator/mission_params.c, navigator_params.c, rtl_params.c
    ("MIS_TAKEOFF_ALT", REAL32, 2.5, 0.0, 80.0, "takeoff altitude above home (m)"),
    ("NAV_ACC_RAD", REAL32, 10.0, 0.05, 200.0, "waypoint acceptance radius (m)"),
    ("NAV_MC_ALT_RAD", REAL32, 0.8, 0.05, 200.0, "waypoint altitude acceptance (m)"),
    ("RTL_RETURN_ALT", REAL32, 60.0, 0.0, 150.0, "RTL return altitude above home (m)"),
    ("RTL_DESCEND_ALT", REAL32, 30.0, 2.0, 100.0, "RTL loiter altitude above home (m)"),
    ("RTL_LAND_DELAY", REAL32, 0.0, -1.0, 300.0, "RTL loiter before landing (s, -1 forever)"),
    ("RTL_CONE_ANG", INT32, 45, 0, 90, "RTL cone half angle (deg, 0: always climb)"),
    # src/modules/mc_pos_control/multicopter_position_control_gain_params.c
    ("MPC_XY_P", REAL32, 0.95, 0.0, 2.0, "horizontal position P (1/s)"),
    ("MPC_Z_P", REAL32, 1.0, 0.1, 1.5, "vertical position P (1/s)"),
    ("MPC_XY_VEL_P_ACC", REAL32, 1.8, 1.2, 5.0, "horizontal velocity P (1/s)"),
    ("MPC_XY_VEL_I_ACC", REAL32, 0.4, 0.0, 60.0, "horizontal velocity I (1/s2)"),
    ("MPC_XY_VEL_D_ACC", REAL32, 0.2, 0.1, 2.0, "horizontal velocity D"),
    ("MPC_Z_VEL_P_ACC", REAL32, 4.0, 2.0, 15.0, "vertical velocity P (1/s)"),
    ("MPC_Z_VEL_I_ACC", REAL32, 2.0, 0.2, 3.0, "vertical velocity I (1/s2)"),
    ("MPC_Z_VEL_D_ACC", REAL32, 0.0, 0.0, 2.0, "vertical velocity D"),
    # multicopter_position_control_params.c, _limits_params.c
    ("MPC_THR_HOVER", REAL32, 0.5, 0.1, 0.8, "hover thrust (norm)"),
    ("MPC_USE_HTE", INT32, 1, 0, 1, "use the hover thrust estimate"),
    ("MPC_THR_XY_MARG", REAL32, 0.3, 0.0, 0.5, "horizontal thrust margin (norm)"),
    ("MPC_VELD_LP", REAL32, 5.0, 0.0, 10.0, "velocity derivative low pass (Hz)"),
    ("MPC_THR_MIN", REAL32, 0.12, 0.05, 0.5, "minimum collective thrust (norm)"),
    ("MPC_THR_MAX", REAL32, 1.0, 0.0, 1.0, "maximum collective thrust (norm)"),
    ("MPC_TILTMAX_AIR", REAL32, 45.0, 20.0, 89.0, "maximum tilt in air (deg)"),
    ("MPC_TILTMAX_LND", REAL32, 12.0, 5.0, 89.0, "maximum tilt taking off / landing (deg)"),
    ("MPC_XY_VEL_MAX", REAL32, 12.0, 0.0, 20.0, "maximum horizontal velocity (m/s)"),
    ("MPC_Z_VEL_MAX_UP", REAL32, 3.0, 0.5, 8.0, "maximum ascent velocity (m/s)"),
    ("MPC_Z_VEL_MAX_DN", REAL32, 1.5, 0.5, 4.0, "maximum descent velocity (m/s)"),
    # multicopter_autonomous_params.c
    ("MPC_XY_CRUISE", REAL32, 5.0, 3.0, 20.0, "auto mode cruise speed (m/s)"),
    ("MPC_Z_V_AUTO_UP", REAL32, 3.0, 0.5, 8.0, "auto ascent speed (m/s)"),
    ("MPC_Z_V_AUTO_DN", REAL32, 1.5, 0.5, 4.0, "auto descent speed (m/s)"),
    ("MPC_ACC_HOR", REAL32, 3.0, 2.0, 15.0, "auto horizontal acceleration (m/s2)"),
    ("MPC_YAWRAUTO_MAX", REAL32, 60.0, 5.0, 360.0, "auto yaw rate (deg/s)"),
    # multicopter_takeoff_land_params.c
    ("MPC_TKO_SPEED", REAL32, 1.5, 1.0, 5.0, "takeoff climb rate (m/s)"),
    ("MPC_TKO_RAMP_T", REAL32, 3.0, 0.0, 5.0, "takeoff ramp time (s)"),
    ("MPC_LAND_ALT1", REAL32, 10.0, 0.0, 122.0, "altitude to start slowing the descent (m)"),
    ("MPC_LAND_ALT2", REAL32, 5.0, 0.0, 122.0, "altitude below which land speed applies (m)"),
)
# PX4 parameters with a [vehicle] config field as their default: name -> field.
FROM_VEHICLE = {
    "COM_OF_LOSS_T": "offboard_loss_s",
    "COM_OBL_RC_ACT": "offboard_loss_action",
    "COM_DISARM_LAND": "disarm_land_s",
    "COM_DISARM_PRFLT": "disarm_preflight_s",
    "MPC_LAND_SPEED": "land_speed_mps",
}


def make_table(
    cfg: ExperimentConfig, dt: float, on_change: Callable[[str, float], None]
) -> ParamTable:
    """The vehicle's table, the config's ``vehicle.px4_params`` applied."""
    v, p = cfg.vehicle, cfg.plant
    t = ParamTable(on_change=on_change)
    t.add("MAV_SYS_ID", INT32, v.sysid, 1, 250, "system id", readonly=True)
    t.add("MAV_COMP_ID", INT32, v.compid, 1, 250, "component id", readonly=True)
    t.add("MAV_TYPE", INT32, 2, 0, 50, "vehicle type (quadrotor)", readonly=True)
    t.add("SYS_AUTOSTART", INT32, 4001, 0, 1e7, "airframe", readonly=True)
    t.add("COM_OF_LOSS_T", REAL32, v.offboard_loss_s, 0.1, 60.0, "offboard loss timeout (s)")
    t.add("COM_OBL_RC_ACT", INT32, v.offboard_loss_action, 0, 7, "offboard loss action")
    t.add("COM_DISARM_LAND", REAL32, v.disarm_land_s, -1.0, 20.0, "disarm after land (s)")
    t.add("COM_DISARM_PRFLT", REAL32, v.disarm_preflight_s, -1.0, 60.0, "preflight disarm (s)")
    t.add("MPC_LAND_SPEED", REAL32, v.land_speed_mps, 0.1, 3.0, "landing speed (m/s)")
    for name, ptype, default, lo, hi, doc in PX4_SPECS:
        t.add(name, ptype, default, lo, hi, doc)
    for i, ax in enumerate(("ROLL", "PITCH", "YAW")):
        t.add(f"MC_{ax}_P", REAL32, v.attitude_p[i], 0.0, 20.0, "attitude P gain (1/s)")
    # Not PX4's rate PID: the simulated rate loop is first order (docs/vehicle.md).
    for i, ax in enumerate(("ROLL", "PITCH", "YAW")):
        t.add(f"MC_{ax}RATE_P", REAL32, v.rate_p[i], 0.0, 200.0, "rate loop 1/τ (1/s)")
    t.add("SIM_MASS", REAL32, p.mass_kg, 0.1, 20.0, "plant mass (kg)")
    t.add("SIM_JX", REAL32, p.jx_kgm2, 1e-4, 1.0, "plant inertia Jx (kg m2)")
    t.add("SIM_JY", REAL32, p.jy_kgm2, 1e-4, 1.0, "plant inertia Jy (kg m2)")
    t.add("SIM_JZ", REAL32, p.jz_kgm2, 1e-4, 1.0, "plant inertia Jz (kg m2)")
    t.add("SIM_ARM_L", REAL32, p.arm_m, 0.01, 2.0, "arm length (m)", readonly=True)
    t.add("SIM_THRUST_MAX", REAL32, v.thrust_max_n, 1.0, 500.0, "full thrust (N)", readonly=True)
    t.add(
        "SIM_NOISE_ANG",
        REAL32,
        cfg.sensor.angle_std_rad,
        0,
        1,
        "angle noise std (rad)",
        readonly=True,
    )
    t.add("SIM_DT", REAL32, dt, 1e-5, 0.01, "physics step (s)", readonly=True)
    apply_overrides(t, v.px4_params)
    return t


def apply_overrides(t: ParamTable, items: tuple[str, ...]) -> None:
    """``NAME=VALUE`` strings onto the table; ValueError naming the bad entry."""
    for i, item in enumerate(items):
        field = f"vehicle.px4_params[{i}]"
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or name not in t:
            raise ValueError(f"{field}: {item!r} is not NAME=VALUE with a known parameter name")
        p = t.get(name)
        if p.readonly:
            raise ValueError(f"{field}: {name} is read-only")
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"{field}: {text.strip()!r} is not a number") from None
        if not math.isfinite(value) or not p.lo <= value <= p.hi:
            raise ValueError(f"{field}: {name} = {text.strip()} outside [{p.lo:g}, {p.hi:g}]")
        if p.ptype == INT32 and value != int(value):
            raise ValueError(f"{field}: {name} is an integer parameter")
        p.value = value
