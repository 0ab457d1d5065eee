"""The experiment/controller configuration: frozen dataclasses, one unit and doc per field.

Loaded from TOML by :func:`load_config`; an unknown key, a wrong type or an out-of-range
value raises :class:`~quadmrac_offboard.common.errors.ConfigError` naming the field and the file.
``configs/paper.toml`` holds the calibrated setup of the paper's experiments.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from quadmrac_offboard.common.configfile import from_mapping, merge, param, read_toml
from quadmrac_offboard.common.errors import ConfigError

LawName = Literal["mrac", "sigma", "emod", "deadzone", "smooth_deadzone", "projection", "none"]
CommandKind = Literal["constant", "square", "sine", "step"]
StructureName = Literal["paper", "extended"]


@dataclass(frozen=True)
class PlantConfig:
    """The quadrotor of PAPER.md §1 (b, κ, Jr, rotor limits are this project's choice)."""

    mass_kg: float = param(1.79, unit="kg", doc="vehicle mass m", gt=0)
    arm_m: float = param(0.2, unit="m", doc="arm length l", gt=0)
    jx_kgm2: float = param(0.03, unit="kg·m²", doc="inertia Jx", gt=0)
    jy_kgm2: float = param(0.03, unit="kg·m²", doc="inertia Jy", gt=0)
    jz_kgm2: float = param(0.04, unit="kg·m²", doc="inertia Jz", gt=0)
    g_mps2: float = param(9.81, unit="m/s²", doc="gravity", gt=0)
    thrust_coeff: float = param(1.1e-5, unit="N·s²/rad²", doc="b in F = b ϖ²", gt=0)
    drag_coeff: float = param(2.5e-7, unit="N·m·s²/rad²", doc="κ in τ = κ ϖ²", gt=0)
    rotor_inertia_kgm2: float = param(6e-5, unit="kg·m²", doc="Jr (gyroscopic term)", ge=0)
    rotor_min_rad_s: float = param(0.0, unit="rad/s", doc="lowest rotor speed", ge=0)
    rotor_max_rad_s: float = param(1100.0, unit="rad/s", doc="highest rotor speed", gt=0)
    motor_tau_s: float = param(0.0, unit="s", doc="first-order motor lag (0 = none)", ge=0)
    model: Literal["full", "decentralized"] = param(
        "full", doc="full: (9)-(12) through mixing (8); decentralized: (18)-(20)"
    )
    gyroscopic: bool = param(True, doc="include the rotor gyroscopic term Jr ϖr")
    ground: bool = param(True, doc="keep z >= 0 (a floor at z = 0)")
    # Translation (x north, y east): driven by the same thrust vector, never fed back into
    # the attitude and altitude equations (so the paper's path is unchanged).
    drag_xy_ns_m: float = param(
        0.0, unit="N·s/m", doc="linear horizontal drag on the airspeed (velocity - wind)", ge=0
    )
    wind_ned_mps: tuple[float, ...] = param(
        (0.0, 0.0), unit="m/s", doc="steady wind towards north, east", length=2
    )
    gust_std_mps: float = param(
        0.0, unit="m/s", doc="gusts: std of a first-order Gauss-Markov wind per axis", ge=0
    )
    gust_tau_s: float = param(2.0, unit="s", doc="gusts: correlation time", gt=0)

    def validate(self, path: str) -> None:
        if self.rotor_min_rad_s >= self.rotor_max_rad_s:
            raise ConfigError(path, "plant.rotor_min_rad_s", "must be < rotor_max_rad_s")


@dataclass(frozen=True)
class ReferenceConfig:
    """Second-order reference model (23)."""

    xi: float = param(0.7, doc="damping ratio ξ", gt=0)
    omega_n_sq: float = param(32.653, unit="rad²/s²", doc="ωn²", gt=0)


@dataclass(frozen=True)
class ExtendedLawConfig:
    """The extended law (docs/extended_mrac.md): Kx and Kr adapted as well as Θ, and a bias
    d for constant disturbances, each estimate kept in a box from physical limits. Used by
    the axes whose ``mrac.structure`` is "extended"; Θ̂'s gain is ``mrac.gamma``, and the
    modification (e-mod, σ-mod, ...) and σ are ``mrac.law`` and ``mrac.sigma``."""

    gamma_kx_angle: tuple[float, ...] = param(
        (0.0, 0.0, 0.0),
        unit="N/rad² s (yaw N·m/rad² s)",
        doc="adaptation gain of the angle feedback gain Kx0 (roll, pitch, yaw). 0 by "
        "default: its regressor is the measured angle, whose noise biases the gradient "
        "(E[x0 eᵀPB] = pb0 σn²: the gain stiffens under noise; docs/extended_mrac.md)",
        ge=0,
        le=1e6,
        length=3,
    )
    gamma_kx_rate: tuple[float, ...] = param(
        (40.0, 40.0, 40.0),
        unit="N s/rad² (yaw N·m s/rad²)",
        doc="adaptation gain of the rate feedback gain Kx1 (roll, pitch, yaw)",
        ge=0,
        le=1e6,
        length=3,
    )
    gamma_kr: tuple[float, ...] = param(
        (400.0, 400.0, 400.0),
        unit="N/rad² s (yaw N·m/rad² s)",
        doc="adaptation gain of the feedforward gain Kr (roll, pitch, yaw)",
        ge=0,
        le=1e6,
        length=3,
    )
    gamma_bias: tuple[float, ...] = param(
        (10.0, 10.0, 1.0),
        unit="N²/rad s (yaw N²·m²/rad s)",
        doc="adaptation gain of the bias d (roll, pitch, yaw)",
        ge=0,
        le=1e6,
        length=3,
    )
    q_diag: tuple[float, ...] = param(
        (30.0, 10.0),
        doc="Q = diag(q) of the extended law's Lyapunov equation PAm + AmᵀP = -Q; eᵀPB "
        "weighs the angle error pb0/pb1 = q0·2ξωn/(ωn²q1 + q0) against the rate error "
        "(the paper's (1, 10): 0.024 rad/s, which leaves a constant offset to decay over "
        "about 40 s)",
        gt=0,
        length=2,
    )
    lambda_range: tuple[float, ...] = param(
        (0.33, 3.0),
        doc="the true Λ lies within these factors of the nominal Λ (lowest, highest): the "
        "projection boxes of Kx, Kr and Θ follow from it",
        gt=0,
        length=2,
    )
    bias_max: tuple[float, ...] = param(
        (13.3, 13.3, 0.6),
        unit="N, N, N·m",
        doc="|d| bound per axis: the largest constant offset the rotors can produce (one "
        "rotor's full thrust b ϖmax², and 2 κ ϖmax² on yaw, of the nominal plant)",
        gt=0,
        length=3,
    )

    def validate(self, path: str) -> None:
        lo, hi = self.lambda_range
        if not lo <= 1.0 <= hi:
            why = f"must bracket 1 (the nominal Λ), got {lo}, {hi}"
            raise ConfigError(path, "mrac.extended.lambda_range", why)


@dataclass(frozen=True)
class ActuatorModelConfig:
    """The actuators identified in flight and compensated (control/actuator_model.py,
    docs/extended_mrac.md "The actuator model"): per axis a lag or lead of the rotors is
    fitted to the measured angular acceleration and inverted. Torque outputs only."""

    identify: tuple[bool, ...] = param(
        (False, False, False),
        doc="per axis (roll, pitch, yaw): identify the actuators in flight and compensate "
        "them (off: the law's torque is sent as it is, as in the paper)",
        length=3,
    )
    forget_s: float = param(
        20.0, unit="s", doc="forgetting time of the fit: older samples weigh e^(-age/this)", gt=0
    )
    lead_filter_s: float = param(
        0.01,
        unit="s",
        doc="time constant the compensated lag is left with: the inverse's gain is about "
        "lag/this, so smaller is faster and noisier",
        gt=0,
    )
    tau_step_s: float = param(
        0.01,
        unit="s",
        doc="step of the grid of candidate lags (0 to 10 steps)",
        gt=0,
        le=0.1,
    )


@dataclass(frozen=True)
class MracConfig:
    """Per-axis MRAC and its update law (PAPER.md §3)."""

    law: LawName = param("emod", doc="update law")
    sigma: float = param(0.1, doc="σ of σ-mod and e-mod", ge=0)
    gamma: tuple[float, ...] = param(
        (9500.0, 9430.0, 9500.0), doc="adaptation gains Γ (roll, pitch, yaw)", ge=0, length=3
    )
    q_diag: tuple[float, ...] = param((1.0, 10.0), doc="Q = diag(q) of (35)", gt=0, length=2)
    deadzone_e0: float = param(0.01, doc="dead-zone size e0 of (50)-(52)", gt=0)
    deadzone_delta: float = param(0.9, doc="smooth dead-zone ratio δ of (52)", ge=0, lt=1)
    theta_max: float = param(0.2, doc="projection ball radius θmax", gt=0)
    projection_eps: float = param(0.1, doc="projection tolerance ε", gt=0, le=1)
    theta0: tuple[float, ...] = param((0.0, 0.0, 0.0), doc="initial Θ̂ per axis", length=3)
    u_limit: tuple[float, ...] = param(
        (50.0, 50.0, 5.0), unit="N, N, N·m", doc="|u| limit per axis", gt=0, length=3
    )
    leakage: Literal["explicit", "implicit"] = param(
        "explicit",
        doc="integration of the leakage -kΘ̂ of σ-mod (k = Γσ) and e-mod (k = Γσ|eᵀPB|): "
        "explicit Euler (the paper's digital form; unstable once kh > 2) or implicit "
        "(stable for any kh; the same law as h -> 0)",
    )
    adapt_dt_max_s: float = param(
        0.0,
        unit="s",
        doc="longest interval one adaptation step integrates (0: no limit). Online, after "
        "lost samples: the reference model integrates the whole gap, Θ̂ at most this",
        ge=0,
    )
    angle_filter_k: tuple[float, ...] = param(
        (0.0, 0.0, 0.0),
        unit="rad/s",
        doc="per axis (roll, pitch, yaw): crossover of the gyro-aided angle estimate the law "
        "feeds back (the measured rate integrated, pulled toward the measured angle at this "
        'rate); 0 = the measured angle, as in the paper (docs/extended_mrac.md, "Noise")',
        ge=0,
        le=1000,
        length=3,
    )
    structure: tuple[StructureName, ...] = param(
        ("paper", "paper", "paper"),
        doc="per axis (roll, pitch, yaw): the paper's law (Θ adapted, Kx and Kr fixed), or "
        "extended: Kx, Kr, Θ and a bias adapted ([mrac.extended], docs/extended_mrac.md)",
        length=3,
    )
    extended: ExtendedLawConfig = field(default_factory=ExtendedLawConfig)
    actuator: ActuatorModelConfig = field(default_factory=ActuatorModelConfig)


@dataclass(frozen=True)
class AltitudeConfig:
    """Altitude PID with anti-windup; thrust = m (g + PID) / (cosφ cosθ)."""

    kp: float = param(4.0, unit="1/s²", doc="proportional gain", ge=0)
    ki: float = param(1.0, unit="1/s³", doc="integral gain", ge=0)
    kd: float = param(3.0, unit="1/s", doc="derivative gain (on measured ż)", ge=0)
    integrator_limit: float = param(2.0, unit="m·s", doc="|∫e dt| limit", gt=0)
    thrust_min_n: float = param(0.0, unit="N", doc="lowest total thrust", ge=0)
    thrust_max_n: float = param(40.0, unit="N", doc="highest total thrust", gt=0)
    min_tilt_cos: float = param(0.5, doc="floor on cosφcosθ in tilt compensation", gt=0, le=1)


@dataclass(frozen=True)
class AxisCommand:
    """A reference signal r(t) = offset + shape(t - delay) (0 before delay)."""

    kind: CommandKind = param("constant", doc="signal shape")
    amplitude: float = param(0.0, unit="rad or m", doc="amplitude")
    period_s: float = param(10.0, unit="s", doc="period (square, sine)", gt=0)
    offset: float = param(0.0, unit="rad or m", doc="constant added")
    delay_s: float = param(0.0, unit="s", doc="start time of the shape", ge=0)


@dataclass(frozen=True)
class CommandConfig:
    """Commands of the four channels."""

    roll: AxisCommand = field(default_factory=AxisCommand)
    pitch: AxisCommand = field(default_factory=AxisCommand)
    yaw: AxisCommand = field(default_factory=AxisCommand)
    altitude: AxisCommand = field(default_factory=lambda: AxisCommand(offset=1.0))
    csv: str = param(
        "",
        doc="a CSV of commands (columns t_s, roll, pitch, yaw, altitude; rad, m) flown by "
        "quadmrac fly instead of the shapes above; relative to this config file",
    )
    csv_interp: Literal["linear", "hold"] = param(
        "linear", doc="between CSV rows: linear interpolation or hold the last row"
    )


@dataclass(frozen=True)
class PerturbationConfig:
    """Process perturbation ζ(t) of (18): Gaussian, held for hold_s, clipped at ‖ζi‖ ≤ ζmax."""

    angle_std: float = param(0.0, unit="rad/s", doc="std of ζ on each angle row", ge=0)
    rate_std: float = param(0.0, unit="rad/s²", doc="std of ζ on each rate row", ge=0)
    zeta_max: float = param(0.25, doc="ζmax: bound of ‖ζi‖ (also used in c1, c2)", gt=0)
    hold_s: float = param(0.001, unit="s", doc="sample-and-hold period of the noise", gt=0)


@dataclass(frozen=True)
class SensorConfig:
    """Gaussian measurement noise (what the controller sees, not the plant)."""

    angle_std_rad: float = param(0.0, unit="rad", doc="noise on φ, θ, ψ", ge=0)
    angle_axis_scale: tuple[float, ...] = param(
        (1.0, 1.0, 1.0),
        doc="factor on angle_std_rad per axis (φ, θ, ψ): sensors of unequal quality",
        ge=0,
        length=3,
    )
    rate_std_rad_s: float = param(0.0, unit="rad/s", doc="noise on φ̇, θ̇, ψ̇", ge=0)
    z_std_m: float = param(0.0, unit="m", doc="noise on z", ge=0)
    vz_std_mps: float = param(0.0, unit="m/s", doc="noise on ż", ge=0)
    hold_s: float = param(0.001, unit="s", doc="sample-and-hold period of the noise", gt=0)


@dataclass(frozen=True)
class InitialConfig:
    """Initial plant state."""

    attitude_rad: tuple[float, ...] = param(
        (0.0, 0.0, 0.0), unit="rad", doc="φ, θ, ψ at t = 0", length=3
    )
    rates_rad_s: tuple[float, ...] = param(
        (0.0, 0.0, 0.0), unit="rad/s", doc="φ̇, θ̇, ψ̇ at t = 0", length=3
    )
    # A quadrotor's ceiling: the start is within a few km of home (JSBSim's atmosphere and
    # the rotors' thrust are modelled for the lower troposphere).
    z_m: float = param(0.0, unit="m", doc="altitude at t = 0 (z up)", ge=0, le=5000)
    vz_mps: float = param(0.0, unit="m/s", doc="vertical speed at t = 0")
    hover_rotors: bool = param(True, doc="rotors start at hover speed (matters with lag)")


@dataclass(frozen=True)
class RunConfig:
    """Time base and seed."""

    duration_s: float = param(50.0, unit="s", doc="simulated time", gt=0)
    dt_s: float = param(0.001, unit="s", doc="physics (RK4) step", gt=0)
    control_period_s: float = param(0.001, unit="s", doc="controller sample period", gt=0)
    seed: int = param(1, doc="seed of every random source", ge=0)

    def validate(self, path: str) -> None:
        ratio = self.control_period_s / self.dt_s
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(path, "run.control_period_s", "must be a whole multiple of run.dt_s")


@dataclass(frozen=True)
class MetricsConfig:
    """How the tables' norms are sampled."""

    sample_period_s: float = param(
        0.001, unit="s", doc="sample period of the discrete norms ‖e‖ = norm(e(:))", gt=0
    )
    sup_after_s: float = param(5.0, unit="s", doc="sup norms taken over t >= this", ge=0)
    record_period_s: float = param(
        0.01, unit="s", doc="sample period of recorded traces (figures)", gt=0
    )


@dataclass(frozen=True)
class VehicleConfig:
    """The MAVLink vehicle of ``quadmrac sim`` (PX4 parameter names in brackets)."""

    sysid: int = param(1, doc="MAVLink system id of the vehicle", ge=1, le=255)
    compid: int = param(1, doc="component id of the autopilot", ge=1, le=255)
    torque_max: tuple[float, ...] = param(
        (50.0, 50.0, 5.0),
        unit="N, N, N·m",
        doc="full scale of actuator controls 0-2 (τx, τy, τz of (8))",
        gt=0,
        length=3,
    )
    thrust_max_n: float = param(40.0, unit="N", doc="full scale of normalised thrust", gt=0)
    offboard_loss_s: float = param(1.0, unit="s", doc="[COM_OF_LOSS_T] setpoint timeout", gt=0)
    offboard_loss_action: int = param(
        0,
        doc="[COM_OBL_RC_ACT] 0 Position, 1 Altitude, 3 Return, 4 Land, 5 Hold, 7 Disarm",
        choices=(0, 1, 2, 3, 4, 5, 6, 7),
    )
    disarm_land_s: float = param(2.0, unit="s", doc="[COM_DISARM_LAND] auto-disarm after landing")
    disarm_preflight_s: float = param(
        10.0, unit="s", doc="[COM_DISARM_PRFLT] disarm if no take-off (<0: never)"
    )
    land_speed_mps: float = param(0.7, unit="m/s", doc="[MPC_LAND_SPEED]", gt=0)
    attitude_p: tuple[float, ...] = param(
        (6.5, 6.5, 2.8), unit="1/s", doc="[MC_ROLL_P, MC_PITCH_P, MC_YAW_P]", ge=0, length=3
    )
    rate_p: tuple[float, ...] = param(
        (20.0, 20.0, 10.0),
        unit="1/s",
        doc="rate loop: angular acceleration per rate error (1/τ of the closed rate loop)",
        ge=0,
        length=3,
    )
    rate_i: tuple[float, ...] = param(
        (0.0, 0.0, 0.0), unit="1/s²", doc="rate loop integral gains", ge=0, length=3
    )
    rate_max: tuple[float, ...] = param(
        (3.84, 3.84, 3.49),
        unit="rad/s",
        doc="[MC_ROLLRATE_MAX...] rate set-point limits",
        gt=0,
        length=3,
    )
    inner_period_s: float = param(
        0.001, unit="s", doc="period of the simulated PX4 attitude/rate loops", gt=0
    )
    battery_cells: int = param(4, doc="series cells", ge=1, le=14)
    battery_capacity_mah: float = param(5000.0, unit="mAh", doc="capacity", gt=0)
    home_lat_deg: float = param(47.397742, unit="deg", doc="home latitude", ge=-90, le=90)
    home_lon_deg: float = param(8.545594, unit="deg", doc="home longitude", ge=-180, le=180)
    # From the Dead Sea shore to Everest's summit: what a multirotor's home can be (the
    # altitude telemetry's int32 mm and JSBSim's atmosphere hold far more).
    home_alt_m: float = param(488.0, unit="m", doc="home altitude AMSL", ge=-450, le=9000)
    lockstep_idle_s: float = param(
        0.5, unit="s", doc="lockstep: advance anyway after this long with no setpoint", gt=0
    )
    rate_attitude_hz: float = param(250.0, unit="Hz", doc="ATTITUDE rate", ge=0, le=1000)
    rate_attitude_quaternion_hz: float = param(50.0, unit="Hz", doc="ATTITUDE_QUATERNION", ge=0)
    rate_local_position_hz: float = param(250.0, unit="Hz", doc="LOCAL_POSITION_NED", ge=0)
    rate_global_position_hz: float = param(10.0, unit="Hz", doc="GLOBAL_POSITION_INT", ge=0)
    rate_altitude_hz: float = param(10.0, unit="Hz", doc="ALTITUDE", ge=0)
    rate_highres_imu_hz: float = param(50.0, unit="Hz", doc="HIGHRES_IMU", ge=0)
    rate_gps_raw_hz: float = param(10.0, unit="Hz", doc="GPS_RAW_INT (the GPS's fix rate)", ge=0)
    rate_vfr_hud_hz: float = param(4.0, unit="Hz", doc="VFR_HUD", ge=0)
    rate_odometry_hz: float = param(0.0, unit="Hz", doc="ODOMETRY (PX4 onboard link: 30)", ge=0)
    rate_sys_status_hz: float = param(1.0, unit="Hz", doc="SYS_STATUS", ge=0)
    rate_extended_sys_state_hz: float = param(1.0, unit="Hz", doc="EXTENDED_SYS_STATE", ge=0)
    rate_battery_hz: float = param(1.0, unit="Hz", doc="BATTERY_STATUS", ge=0)
    rate_position_target_hz: float = param(
        0.0, unit="Hz", doc="POSITION_TARGET_LOCAL_NED (PX4 onboard link: 10)", ge=0
    )
    position_period_s: float = param(
        0.004,
        unit="s",
        doc="period of the simulated mc_pos_control (position/velocity PID)",
        gt=0,
    )
    px4_params: tuple[str, ...] = param(
        (),
        doc='PX4 parameters at boot, "NAME=VALUE" each (e.g. "MPC_XY_P=0.8"); any name of '
        "the vehicle's parameter table (docs/vehicle.md)",
    )


@dataclass(frozen=True)
class OffboardConfig:
    """The online controller of ``quadmrac fly``."""

    sysid: int = param(1, doc="our MAVLink system id (PX4 companion convention)", ge=1, le=255)
    compid: int = param(191, doc="our component id (MAV_COMP_ID_ONBOARD_COMPUTER)", ge=1, le=255)
    target_sysid: int = param(0, doc="vehicle to fly (0: the first autopilot heard)", ge=0, le=255)
    output: Literal["auto", "actuator", "rates", "attitude"] = param(
        "auto",
        doc="setpoint kind: actuator (SET_ACTUATOR_CONTROL_TARGET: PX4 <= 1.13 and this "
        "project's simulator), rates or attitude (SET_ATTITUDE_TARGET); auto: from the "
        "vehicle's AUTOPILOT_VERSION, rates on PX4 >= 1.14",
    )
    rate_loop_tau_s: tuple[float, ...] = param(
        (0.05, 0.05, 0.1),
        unit="s",
        doc="rates output: time constant τ of the autopilot's closed rate loop per axis "
        "(1 / MC_*RATE_P of the simulated PX4: 20, 20, 10)",
        length=3,
        gt=0,
    )
    rate_limit_rad_s: tuple[float, ...] = param(
        (3.84, 3.84, 3.49),
        unit="rad/s",
        doc="rates output: largest commanded rate per axis (PX4's MC_*RATE_MAX 220/220/200 °/s)",
        length=3,
        gt=0,
    )
    telemetry_timeout_s: float = param(0.2, unit="s", doc="watchdog timeout", gt=0)
    connect_timeout_s: float = param(
        30.0, unit="s", doc="give up when no autopilot heartbeat arrives in this long", gt=0
    )
    busy_poll_s: float = param(
        0.0,
        unit="s",
        doc="after each datagram, poll the socket this long for the next one instead of "
        "sleeping (a lockstep vehicle answers within it; costs CPU: 0 against a real PX4)",
        ge=0,
        le=0.01,
    )
    loss_policy: Literal["hold_last", "level_hover", "stop"] = param(
        "hold_last", doc="what to send while telemetry is lost"
    )
    failsafe_recovery: Literal["end", "resume"] = param(
        "end",
        doc="when the vehicle leaves OFFBOARD in flight (its offboard-loss failsafe): end "
        "the flight, or resume: stream level-hover setpoints for prestream_s, ask for "
        "OFFBOARD again and fly on with the adaptation state kept",
    )
    dt_min_s: float = param(0.0005, unit="s", doc="smallest accepted sample interval", gt=0)
    dt_max_s: float = param(0.05, unit="s", doc="largest interval integrated in one step", gt=0)
    prestream_s: float = param(1.2, unit="s", doc="setpoints streamed before OFFBOARD", ge=0)
    command_timeout_s: float = param(1.0, unit="s", doc="wait for a COMMAND_ACK", gt=0)
    command_retries: int = param(3, doc="tries per command", ge=1)
    land_at_end: bool = param(
        True,
        doc="switch to LAND when the flight ends; else hand back: POSCTL, then HOLD, then "
        "LAND if the vehicle refuses each (the controller flies until one is confirmed)",
    )
    interrupt_action: Literal["land", "hold"] = param(
        "land", doc="what Ctrl-C or SIGTERM asks of the vehicle before fly exits"
    )
    interrupt_wait_s: float = param(
        5.0,
        unit="s",
        doc="longest wait, after Ctrl-C or SIGTERM, for the vehicle to confirm that action",
        gt=0,
    )
    min_rate_hz: float = param(
        50.0,
        unit="Hz",
        doc="refuse to fly when the attitude telemetry measured before OFFBOARD is slower",
        ge=0,
    )
    rate_tolerance: float = param(
        0.1,
        doc="warn once when the measured telemetry rate differs from the requested one by "
        "more than this fraction",
        gt=0,
    )
    identify_timeout_s: float = param(
        3.0,
        unit="s",
        doc="wait this long for the vehicle's AUTOPILOT_VERSION (asked for once a second)",
        gt=0,
    )
    diagnostics_hz: float = param(10.0, unit="Hz", doc="NAMED_VALUE_FLOAT/DEBUG rate", ge=0)
    gcs_allow: tuple[int, ...] = param(
        (),
        doc="systems allowed to change the MRAC's parameters in flight (empty: the first "
        "ground station heard)",
        ge=1,
        le=255,
    )
    stall_timeout_s: float = param(
        3.0,
        unit="s",
        doc="no ATTITUDE for this long ends the flight (in the air: the hand over, LAND)",
        gt=0,
    )


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything a batch run needs."""

    run: RunConfig = field(default_factory=RunConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    mrac: MracConfig = field(default_factory=MracConfig)
    altitude: AltitudeConfig = field(default_factory=AltitudeConfig)
    command: CommandConfig = field(default_factory=CommandConfig)
    perturbation: PerturbationConfig = field(default_factory=PerturbationConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    initial: InitialConfig = field(default_factory=InitialConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    offboard: OffboardConfig = field(default_factory=OffboardConfig)

    def replace(self, **sections: Any) -> ExperimentConfig:
        """A copy with sections (or dotted fields: ``mrac__sigma=0.01``) replaced."""
        data = dataclasses.asdict(self)
        for key, value in sections.items():
            parts = key.split("__")
            node = data
            for part in parts[:-1]:
                node = node[part]
            node[parts[-1]] = value
        return from_mapping(ExperimentConfig, _tuples_to_lists(data), "<overrides>")


def _tuples_to_lists(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _tuples_to_lists(x) for k, x in v.items()}
    if isinstance(v, tuple | list):
        return [_tuples_to_lists(x) for x in v]
    return v


def bundled_dir() -> Path:
    """The bundled configurations and fault profiles: ``configs/`` of a source checkout
    (an editable install reads them there), else the copy the wheel ships inside the
    package (setup.py maps ``configs/`` to ``quadmrac_offboard/configs``). One source:
    the repository's ``configs/``."""
    package = Path(__file__).resolve().parent.parent
    repo = package.parent / "configs"
    return repo if (repo / "paper.toml").is_file() else package / "configs"


def bundled_names() -> list[str]:
    """Names of the bundled configurations (``paper.toml``, ``demo.toml``, ...)."""
    return sorted(p.name for p in bundled_dir().glob("*.toml"))


def bundled_config_path(name: str) -> Path:
    """A bundled configuration (or, with ``faults``, the profile folder) by name."""
    return bundled_dir() / name


def default_paper_config_path() -> Path:
    return bundled_config_path("paper.toml")


def resolve_config(text: str | Path, what: str = "--config") -> Path:
    """A config file the user named: the path if it exists, else the bundled config of
    that name (``demo`` or ``demo.toml``); else a ConfigError naming both and the list."""
    p = Path(text)
    if p.is_file():
        return p
    if p.is_dir():
        raise ConfigError(str(p), what, "is a directory, expected a TOML file")
    if p.parent == Path("."):
        for name in (p.name, p.name + ".toml"):
            b = bundled_dir() / name
            if b.is_file():
                return b
    raise ConfigError(
        str(p),
        what,
        f"no such file, and no bundled config of that name (bundled: {', '.join(bundled_names())})",
    )


def _read_with_extends(p: Path, depth: int) -> dict[str, Any]:
    """A TOML table; ``extends = "other.toml"`` (beside the file, else a bundled config of
    that name) is read first and this file's keys override it."""
    table = read_toml(p)
    base = table.pop("extends", None)
    if base is None:
        return table
    if not isinstance(base, str):
        raise ConfigError(str(p), "extends", "must be a file name (string)")
    if depth > 8:
        raise ConfigError(str(p), "extends", "chain deeper than 8 files (a cycle?)")
    parent = (p.parent / base).resolve()
    if not parent.is_file():
        bundled = bundled_dir() / base
        if not bundled.is_file():
            raise ConfigError(
                str(p),
                "extends",
                f"{base!r}: no such file beside this one and no bundled config of that "
                f"name (bundled: {', '.join(bundled_names())})",
            )
        parent = bundled  # a copy of a bundled config, extending its bundled base
    return merge(_read_with_extends(parent, depth + 1), table)


def load_config(
    path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> ExperimentConfig:
    """Read an ExperimentConfig from TOML (default: the paper's calibrated setup)."""
    p = Path(path) if path is not None else default_paper_config_path()
    table = _read_with_extends(p, depth=0)
    table.pop("experiments", None)  # the paper's run list, read by experiments.paper
    if overrides:
        table = merge(table, overrides)
    cmd = table.get("command")
    if isinstance(cmd, dict) and isinstance(cmd.get("csv"), str) and cmd["csv"]:
        cmd["csv"] = str((p.parent / cmd["csv"]).resolve())  # relative to the config file
    return from_mapping(ExperimentConfig, table, str(p))
