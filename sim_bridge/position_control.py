"""PX4's multicopter position controller, compiled: the structure and the parameters of
``src/modules/mc_pos_control/PositionControl/PositionControl.cpp`` and
``ControlMath.cpp`` (v1.14).

P on position -> velocity setpoint (horizontal limit with priority to the P part along the
position error, ``constrainXY``; vertical limits) -> PID on velocity (D on the measured,
low-passed velocity derivative; vertical anti-windup while the thrust is saturated,
horizontal tracking anti-windup) -> acceleration -> thrust vector (tilt limited, collective
thrust projected, vertical priority with a horizontal margin) -> attitude and collective
thrust for the inner loops (``thrustToAttitude``).

The trajectory setpoint (``TS_*``, NED, z down) may hold NaN in any element: NaN means "not
controlled at this level", as in PX4's ``trajectory_setpoint``. Gains are PX4's ``_ACC``
parameters, already in acceleration units (PX4 scaled the old thrust gains by g/T_hover
once, in the parameter migration; the controller multiplies no further).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit

# Trajectory setpoint (NED, m, m/s, m/s², rad, rad/s) and a tilt limit override.
TS_POS, TS_VEL, TS_ACC, TS_YAW, TS_YAWRATE, TS_TILT = 0, 3, 6, 9, 10, 11
N_TS = 12
# Parameter vector (PX4 names in comments; angles in rad).
(
    PC_XY_P,  # MPC_XY_P
    PC_Z_P,  # MPC_Z_P
    PC_XY_VEL_P,  # MPC_XY_VEL_P_ACC
    PC_XY_VEL_I,  # MPC_XY_VEL_I_ACC
    PC_XY_VEL_D,  # MPC_XY_VEL_D_ACC
    PC_Z_VEL_P,  # MPC_Z_VEL_P_ACC
    PC_Z_VEL_I,  # MPC_Z_VEL_I_ACC
    PC_Z_VEL_D,  # MPC_Z_VEL_D_ACC
    PC_THR_HOVER,  # MPC_THR_HOVER or the hover thrust estimate
    PC_THR_MIN,  # MPC_THR_MIN
    PC_THR_MAX,  # MPC_THR_MAX
    PC_THR_XY_MARG,  # MPC_THR_XY_MARG
    PC_TILT_MAX,  # MPC_TILTMAX_AIR (rad)
    PC_VEL_XY_MAX,  # MPC_XY_VEL_MAX
    PC_VEL_UP_MAX,  # MPC_Z_VEL_MAX_UP
    PC_VEL_DN_MAX,  # MPC_Z_VEL_MAX_DN
    PC_VELD_LP,  # MPC_VELD_LP (Hz)
    PC_F_MAX,  # thrust at 1.0 (N)
    PC_YAW_P,  # MC_YAW_P (to turn a yaw-rate feed-forward into a yaw setpoint)
) = range(19)
N_PC = 19
G = 9.80665  # CONSTANTS_ONE_G
# Controller state: velocity integral (3), last velocity (3), filtered derivative (3),
# started flag, last output: thrust vector (3).
PS_INT, PS_VPREV, PS_VDOT, PS_STARTED, PS_THR = 0, 3, 6, 9, 10
N_PS = 13


@njit(cache=True)
def _constrain_xy(v0x: float, v0y: float, v1x: float, v1y: float, mx: float) -> tuple[float, float]:
    """ControlMath::constrainXY: v0 + v1 limited to ``mx``, v0 (the P part) first."""
    sx, sy = v0x + v1x, v0y + v1y
    if math.hypot(sx, sy) <= mx:
        return sx, sy
    n0 = math.hypot(v0x, v0y)
    if n0 >= mx:
        return v0x / n0 * mx, v0y / n0 * mx
    if math.hypot(v1x - v0x, v1y - v0y) < 0.001:
        return v0x / n0 * mx, v0y / n0 * mx
    if n0 < 0.001:
        n1 = math.hypot(v1x, v1y)
        return v1x / n1 * mx, v1y / n1 * mx
    n1 = math.hypot(v1x, v1y)
    ux, uy = v1x / n1, v1y / n1
    m = ux * v0x + uy * v0y
    c = v0x * v0x + v0y * v0y - mx * mx
    s = -m + math.sqrt(m * m - c)
    return v0x + ux * s, v0y + uy * s


@njit(cache=True)
def position_control(
    ts: np.ndarray,
    pos: np.ndarray,
    vel: np.ndarray,
    yaw: float,
    pc: np.ndarray,
    ps: np.ndarray,
    h: float,
    att_out: np.ndarray,
) -> None:
    """One PositionControl::update over ``h`` seconds: writes [φ, θ, ψ, F (N)] into
    ``att_out`` (the inner loops' SP_ATTITUDE vector). ``pos``/``vel``: NED estimate."""
    if pc[PC_THR_HOVER] <= 0.0 or pc[PC_XY_VEL_P] <= 0.0 or h <= 0.0:
        att_out[0], att_out[1], att_out[2], att_out[3] = 0.0, 0.0, yaw, 0.0  # not set up
        return
    # Velocity derivative, low-passed (MPC_VELD_LP), reset when the controller starts.
    if ps[PS_STARTED] == 0.0:
        for i in range(3):
            ps[PS_VPREV + i] = vel[i]
            ps[PS_VDOT + i] = 0.0
        ps[PS_STARTED] = 1.0
    fc = pc[PC_VELD_LP]
    alpha = 1.0 if fc <= 0.0 else h / (h + 1.0 / (2.0 * math.pi * fc))
    for i in range(3):
        raw = (vel[i] - ps[PS_VPREV + i]) / h
        ps[PS_VDOT + i] += alpha * (raw - ps[PS_VDOT + i])
        ps[PS_VPREV + i] = vel[i]

    # --- _positionControl: P on position plus the velocity feed-forward
    kp0 = pc[PC_XY_P]
    kp = (kp0, kp0, pc[PC_Z_P])
    vsp = np.empty(3)
    vpos = np.empty(3)
    for i in range(3):
        p_sp = ts[TS_POS + i]
        vp = kp[i] * (p_sp - pos[i])
        v_ff = ts[TS_VEL + i]
        if math.isnan(vp):
            vsp[i] = v_ff
            vpos[i] = 0.0
        else:
            vsp[i] = vp + v_ff if not math.isnan(v_ff) else vp
            vpos[i] = vp
    # Horizontal limit, the P part first (only where there is a velocity setpoint).
    if not (math.isnan(vsp[0]) or math.isnan(vsp[1])):
        vx, vy = _constrain_xy(
            vpos[0], vpos[1], vsp[0] - vpos[0], vsp[1] - vpos[1], pc[PC_VEL_XY_MAX]
        )
        vsp[0] = vx
        vsp[1] = vy
    if not math.isnan(vsp[2]):
        vsp[2] = min(max(vsp[2], -pc[PC_VEL_UP_MAX]), pc[PC_VEL_DN_MAX])

    # --- _velocityControl: PID, output acceleration
    ps[PS_INT + 2] = min(max(ps[PS_INT + 2], -G), G)
    kv = (pc[PC_XY_VEL_P], pc[PC_XY_VEL_P], pc[PC_Z_VEL_P])
    kd = (pc[PC_XY_VEL_D], pc[PC_XY_VEL_D], pc[PC_Z_VEL_D])
    ev = np.empty(3)
    acc = np.empty(3)
    for i in range(3):
        ev[i] = vsp[i] - vel[i]
        a_v = kv[i] * ev[i] + ps[PS_INT + i] - kd[i] * ps[PS_VDOT + i]
        a_ff = ts[TS_ACC + i]
        if math.isnan(a_v):
            acc[i] = a_ff
        else:
            acc[i] = a_v + a_ff if not math.isnan(a_ff) else a_v
        if math.isnan(acc[i]):
            acc[i] = 0.0  # neither velocity nor acceleration controlled: no demand

    # --- _accelerationControl: acceleration -> thrust vector
    thr_hover = pc[PC_THR_HOVER]
    bx, by, bz = -acc[0], -acc[1], G  # body z (up) from the horizontal acceleration
    n = math.sqrt(bx * bx + by * by + bz * bz)
    bx, by, bz = bx / n, by / n, bz / n
    tilt_max = ts[TS_TILT] if not math.isnan(ts[TS_TILT]) else pc[PC_TILT_MAX]
    dot = min(max(bz, -1.0), 1.0)
    ang = math.acos(dot)
    if ang > tilt_max:  # ControlMath::limitTilt
        rx, ry = bx, by
        rn = math.hypot(rx, ry)
        if rn < 1e-7:
            rx, ry, rn = 1.0, 0.0, 1.0
        bx = math.sin(tilt_max) * rx / rn
        by = math.sin(tilt_max) * ry / rn
        bz = math.cos(tilt_max)
    thrust_ned_z = acc[2] * (thr_hover / G) - thr_hover
    collective = min(thrust_ned_z / bz, -pc[PC_THR_MIN])
    # body_z here points up (-thrust direction): thrust vector = -body_up * |collective|
    tx, ty, tz = bx * collective, by * collective, bz * collective

    # Vertical anti-windup: no integration into a saturated direction.
    if (tz >= -pc[PC_THR_MIN] and ev[2] >= 0.0) or (tz <= -pc[PC_THR_MAX] and ev[2] <= 0.0):
        ev[2] = 0.0
    # Vertical priority with a horizontal margin.
    txy = math.hypot(tx, ty)
    tmax2 = pc[PC_THR_MAX] * pc[PC_THR_MAX]
    alloc = min(txy, pc[PC_THR_XY_MARG])
    tz = max(tz, -math.sqrt(max(tmax2 - alloc * alloc, 0.0)))
    txy_max2 = tmax2 - tz * tz
    txy_max = math.sqrt(txy_max2) if txy_max2 > 0.0 else 0.0
    if txy > txy_max:
        tx = tx / txy * txy_max
        ty = ty / txy * txy_max
    # Horizontal tracking anti-windup.
    ax_p, ay_p = tx * (G / thr_hover), ty * (G / thr_hover)
    arw = 2.0 / pc[PC_XY_VEL_P]
    if acc[0] * acc[0] + acc[1] * acc[1] > ax_p * ax_p + ay_p * ay_p:
        lim_x, lim_y = ax_p, ay_p
    else:
        lim_x, lim_y = acc[0], acc[1]
    ev[0] -= arw * (acc[0] - lim_x)
    ev[1] -= arw * (acc[1] - lim_y)
    ki = (pc[PC_XY_VEL_I], pc[PC_XY_VEL_I], pc[PC_Z_VEL_I])
    for i in range(3):
        if not math.isnan(ev[i]):
            ps[PS_INT + i] += ev[i] * ki[i] * h
    ps[PS_THR] = tx
    ps[PS_THR + 1] = ty
    ps[PS_THR + 2] = tz

    # --- thrustToAttitude: body z = -thrust, body x from the yaw setpoint
    yaw_sp = ts[TS_YAW]
    if math.isnan(yaw_sp):
        yaw_sp = yaw  # PX4: no yaw setpoint -> hold the current heading
    r_ff = ts[TS_YAWRATE]
    if not math.isnan(r_ff) and pc[PC_YAW_P] > 0.0:
        # the yaw-rate feed-forward as a yaw lead the attitude P turns into that rate
        yaw_sp = yaw_sp + r_ff / pc[PC_YAW_P]
    tn = math.sqrt(tx * tx + ty * ty + tz * tz)
    if tn < 1e-9:
        zx, zy, zz = 0.0, 0.0, 1.0
    else:
        zx, zy, zz = -tx / tn, -ty / tn, -tz / tn
    ycx, ycy = -math.sin(yaw_sp), math.cos(yaw_sp)  # y_C, zero z
    # body_x = y_C × body_z
    xx = ycy * zz
    xy = -ycx * zz
    xz = ycx * zy - ycy * zx
    if zz < 0.0:
        xx, xy, xz = -xx, -xy, -xz
    xn = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / xn, xy / xn, xz / xn
    # body_y = body_z × body_x
    yz = zx * xy - zy * xx
    # R = [x y z] columns; ZYX Euler: φ = atan2(R21, R22), θ = -asin(R20), ψ = atan2(R10, R00)
    att_out[0] = math.atan2(yz, zz)
    att_out[1] = -math.asin(min(max(xz, -1.0), 1.0))
    att_out[2] = math.atan2(xy, xx)
    # Keep the yaw setpoint continuous with the vehicle's (unwrapped) heading.
    att_out[2] = yaw + ((att_out[2] - yaw + math.pi) % (2.0 * math.pi) - math.pi)
    att_out[3] = tn * pc[PC_F_MAX]


def new_state() -> np.ndarray:
    return np.zeros(N_PS)


# PC_* entries read from the vehicle's parameter table (PX4 names); angles in degrees there.
PARAM_OF = {
    PC_XY_P: "MPC_XY_P",
    PC_Z_P: "MPC_Z_P",
    PC_XY_VEL_P: "MPC_XY_VEL_P_ACC",
    PC_XY_VEL_I: "MPC_XY_VEL_I_ACC",
    PC_XY_VEL_D: "MPC_XY_VEL_D_ACC",
    PC_Z_VEL_P: "MPC_Z_VEL_P_ACC",
    PC_Z_VEL_I: "MPC_Z_VEL_I_ACC",
    PC_Z_VEL_D: "MPC_Z_VEL_D_ACC",
    PC_THR_MIN: "MPC_THR_MIN",
    PC_THR_MAX: "MPC_THR_MAX",
    PC_THR_XY_MARG: "MPC_THR_XY_MARG",
    PC_TILT_MAX: "MPC_TILTMAX_AIR",
    PC_VEL_XY_MAX: "MPC_XY_VEL_MAX",
    PC_VEL_UP_MAX: "MPC_Z_VEL_MAX_UP",
    PC_VEL_DN_MAX: "MPC_Z_VEL_MAX_DN",
    PC_VELD_LP: "MPC_VELD_LP",
    PC_YAW_P: "MC_YAW_P",
}


def params_vector(
    value: Callable[[str], float], f_max_n: float, hover_estimate: float
) -> np.ndarray:
    """The PC_* vector from parameter values; the hover thrust is the estimate when
    MPC_USE_HTE = 1 (PX4's hover thrust estimator; here the plant's true hover thrust, an
    ideal estimator), else MPC_THR_HOVER."""
    pc = np.zeros(N_PC)
    for i, name in PARAM_OF.items():
        pc[i] = value(name)
    pc[PC_TILT_MAX] = math.radians(pc[PC_TILT_MAX])
    use_hte = value("MPC_USE_HTE") == 1
    pc[PC_THR_HOVER] = min(max(hover_estimate, 0.05), 0.95) if use_hte else value("MPC_THR_HOVER")
    pc[PC_F_MAX] = f_max_n
    return pc
