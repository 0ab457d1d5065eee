"""From configuration to the numeric vectors the compiled step function uses.

Takes the config dataclasses (imported for typing only: this module reads no files) and
the nominal vehicle model the controller believes in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from quadmrac_offboard.common.errors import ConfigError
from quadmrac_offboard.control.design import AxisDesign, Bounds, design_axis, ultimate_bounds
from quadmrac_offboard.control.laws import LAW_CODES
from quadmrac_offboard.control.layout import (
    A_F_MAX,
    A_F_MIN,
    A_G,
    A_I_MAX,
    A_I_MIN,
    A_KD,
    A_KI,
    A_KP,
    A_MASS,
    A_MIN_COS,
    AXES,
    N_ALTP,
    N_AXP,
    P_ACT_FORGET_S,
    P_ACT_G_HI,
    P_ACT_G_LO,
    P_ACT_ON,
    P_ACT_TAU_STEP,
    P_ACT_TF_S,
    P_ADAPT_DT_MAX,
    P_AM00,
    P_AM01,
    P_AM10,
    P_AM11,
    P_ANGLE_K,
    P_BM0,
    P_BM1,
    P_DELTA,
    P_E0,
    P_EPS,
    P_G_BIAS,
    P_G_KR,
    P_G_KX0,
    P_G_KX1,
    P_GAMMA,
    P_KR,
    P_KX0,
    P_KX1,
    P_LAW,
    P_LEAK_IMPLICIT,
    P_PB0,
    P_PB1,
    P_SGN_LAM,
    P_SIGMA,
    P_STRUCT,
    P_THETA_MAX,
    P_U_MAX,
    P_U_MIN,
    P_X_HI,
    P_X_LO,
    STRUCT_CODES,
    STRUCT_PAPER,
)

if TYPE_CHECKING:
    from quadmrac_offboard.common.config import (
        AltitudeConfig,
        ExperimentConfig,
        ExtendedLawConfig,
        MracConfig,
        PlantConfig,
        ReferenceConfig,
    )

# Outputs the controller is built for, and those that design each axis against the
# autopilot's closed rate loop instead of the paper's torque-driven double integrator.
BUILT_OUTPUTS = ("actuator", "rates", "attitude")
RATE_OUTPUTS = ("rates",)


def nominal_lambda(plant: PlantConfig) -> np.ndarray:
    """Λ = (l/Jx, l/Jy, 1/Jz) of the decentralized model."""
    return np.array([plant.arm_m / plant.jx_kgm2, plant.arm_m / plant.jy_kgm2, 1.0 / plant.jz_kgm2])


def nominal_theta(plant: PlantConfig) -> np.ndarray:
    """Ideal Θ = ((Jy-Jz)/l, (Jz-Jx)/l, Jx-Jy)."""
    return np.array(
        [
            (plant.jy_kgm2 - plant.jz_kgm2) / plant.arm_m,
            (plant.jz_kgm2 - plant.jx_kgm2) / plant.arm_m,
            plant.jx_kgm2 - plant.jy_kgm2,
        ]
    )


@dataclass(frozen=True)
class ControllerVectors:
    """The compiled step's parameters plus the design they came from."""

    axp: np.ndarray  # (3, N_AXP)
    alt: np.ndarray  # (N_ALTP,)
    theta0: np.ndarray  # (3,)
    designs: tuple[AxisDesign, AxisDesign, AxisDesign]
    theta_ideal: np.ndarray  # (3,)


def axis_vector(
    design: AxisDesign,
    law: str,
    gamma: float,
    sigma: float,
    e0: float,
    delta: float,
    theta_max: float,
    eps: float,
    u_limit: float,
    adapt_dt_max: float = 0.0,
    leak_implicit: bool = False,
) -> np.ndarray:
    """One row of the per-axis parameter matrix."""
    v = np.zeros(N_AXP)
    v[P_KX0], v[P_KX1] = design.kx
    v[P_KR] = design.kr
    v[P_PB0], v[P_PB1] = design.pb
    v[P_GAMMA] = gamma
    v[P_SIGMA] = sigma
    v[P_LAW] = LAW_CODES[law]
    v[P_E0] = e0
    v[P_DELTA] = delta
    v[P_THETA_MAX] = theta_max
    v[P_EPS] = eps
    v[P_AM00], v[P_AM01] = design.am[0]
    v[P_AM10], v[P_AM11] = design.am[1]
    v[P_BM0], v[P_BM1] = design.bm
    v[P_U_MIN] = -u_limit
    v[P_U_MAX] = u_limit
    v[P_ADAPT_DT_MAX] = adapt_dt_max
    v[P_LEAK_IMPLICIT] = 1.0 if leak_implicit else 0.0
    return v


@dataclass(frozen=True)
class ExtendedAxis:
    """One axis's extended-law parameters: gains of (ΔKx0, ΔKx1, ΔKr, d) and the boxes."""

    gamma: tuple[float, float, float, float]
    lo: tuple[float, float, float, float, float]  # ΔKx0, ΔKx1, ΔKr, Θ, d (layout.EXT_ESTIMATES)
    hi: tuple[float, float, float, float, float]


def extended_bounds(
    design: AxisDesign, lambda_range: tuple[float, ...], bias_max: float, eps: float
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Projection boxes of (ΔKx0, ΔKx1, ΔKr, Θ, d) from physical limits
    (docs/extended_mrac.md, "Bounds").

    - Λ lies within ``lambda_range`` = (f_lo, f_hi) of the nominal: the matching gains of
      Λ' = fΛ are Kx/f, Kr/f (A is known), so ΔKx* = Kx(1/f - 1), ΔKr* = Kr(1/f - 1).
    - Θ* = c/Λ with |c| <= 1 (the triangle inequality of a rigid body's principal
      inertias, |Jy - Jz| <= Jx and its turns): |Θ*| <= 1/(f_lo |Λ|).
    - |d*| <= ``bias_max`` (what the rotors can produce).

    Lavretsky-Wise projection keeps the estimate in the box of half-width R but needs the
    ideal inside the inner box R/sqrt(1+ε): each box is the ideal's range widened by
    sqrt(1+ε) about its centre."""
    f_lo, f_hi = lambda_range
    grow = math.sqrt(1.0 + eps)
    ideal_lo: list[float] = []
    ideal_hi: list[float] = []
    for k in (float(design.kx[0]), float(design.kx[1]), float(design.kr)):
        a, b = k * (1.0 / f_hi - 1.0), k * (1.0 / f_lo - 1.0)
        ideal_lo.append(min(a, b))
        ideal_hi.append(max(a, b))
    th = 1.0 / (f_lo * abs(design.lam))
    ideal_lo += [-th, -bias_max]
    ideal_hi += [th, bias_max]
    lo, hi = [], []
    for a, b in zip(ideal_lo, ideal_hi, strict=True):
        c, r = 0.5 * (a + b), 0.5 * (b - a) * grow
        lo.append(c - r)
        hi.append(c + r)
    return tuple(lo), tuple(hi)


def with_extended(v: np.ndarray, design: AxisDesign, ext: ExtendedAxis) -> np.ndarray:
    """Make an axis row of :func:`axis_vector` the extended law's."""
    v = v.copy()
    v[P_STRUCT] = STRUCT_CODES["extended"]
    v[P_SGN_LAM] = 1.0 if design.lam > 0 else -1.0
    v[P_G_KX0], v[P_G_KX1], v[P_G_KR], v[P_G_BIAS] = ext.gamma
    v[P_X_LO : P_X_LO + 5] = ext.lo
    v[P_X_HI : P_X_HI + 5] = ext.hi
    return v


def extended_axis(
    design: AxisDesign, cfg: ExtendedLawConfig, axis: int, eps: float
) -> ExtendedAxis:
    """The extended law's parameters of one axis from its config section."""
    lo, hi = extended_bounds(design, cfg.lambda_range, cfg.bias_max[axis], eps)
    return ExtendedAxis(
        gamma=(
            cfg.gamma_kx_angle[axis],
            cfg.gamma_kx_rate[axis],
            cfg.gamma_kr[axis],
            cfg.gamma_bias[axis],
        ),
        lo=(lo[0], lo[1], lo[2], lo[3], lo[4]),
        hi=(hi[0], hi[1], hi[2], hi[3], hi[4]),
    )


def rate_loop_plant(tau: float) -> tuple[np.ndarray, float]:
    """A and Λ of one axis seen through an autopilot's closed rate loop of time constant τ:
    ẋ1 = x2, ẋ2 = (u - x2)/τ + ΘΦ, u the commanded rate (docs/architecture.md derives the
    matching gains Kx = [-τωn², 1 - 2ξωnτ], Kr = τωn² from A + BΛKxᵀ = Am, BΛKr = Bm)."""
    return np.array([[0.0, 1.0], [0.0, -1.0 / tau]]), 1.0 / tau


def build_controller(
    plant: PlantConfig,
    reference: ReferenceConfig,
    mrac: MracConfig,
    altitude: AltitudeConfig,
    rate_loop_tau: tuple[float, ...] | None = None,
    rate_limit: tuple[float, ...] | None = None,
) -> ControllerVectors:
    """Design every axis by the matching conditions and pack the step's parameters.

    By default each axis is the paper's double integrator driven by a torque. With
    ``rate_loop_tau`` (the ``rates`` output) each axis is the autopilot's closed rate loop
    driven by a rate command, limited to ``rate_limit``; its ideal Θ is taken as 0, the
    rate loop rejecting the coupling terms the paper's Θ stands for."""
    q = (mrac.q_diag[0], mrac.q_diag[1])
    if rate_loop_tau is None:
        lam = nominal_lambda(plant)
        designs = tuple(
            design_axis(float(lam[i]), reference.xi, reference.omega_n_sq, q) for i in range(3)
        )
        u_limit = mrac.u_limit
        theta_ideal = nominal_theta(plant)
    else:
        if rate_limit is None:
            raise ValueError("rate_loop_tau needs rate_limit")
        axes = [rate_loop_plant(t) for t in rate_loop_tau]
        designs = tuple(
            design_axis(lam_i, reference.xi, reference.omega_n_sq, q, a=a_i) for a_i, lam_i in axes
        )
        u_limit = rate_limit
        theta_ideal = np.zeros(3)
    axp = np.stack(
        [
            axis_vector(
                designs[i],
                mrac.law,
                mrac.gamma[i],
                mrac.sigma,
                mrac.deadzone_e0,
                mrac.deadzone_delta,
                mrac.theta_max,
                mrac.projection_eps,
                u_limit[i],
                mrac.adapt_dt_max_s,
                mrac.leakage == "implicit",
            )
            for i in range(3)
        ]
    )
    # The extended axes: their own Q (so P, eᵀPB and the bounds c1, c2 are the extended
    # law's), the boxes and gains of [mrac.extended].
    structure = getattr(mrac, "structure", ("paper",) * 3)
    ds = list(designs)
    for i in range(3):
        if STRUCT_CODES[structure[i]] != STRUCT_PAPER:
            xq = (mrac.extended.q_diag[0], mrac.extended.q_diag[1])
            d = ds[i]
            ds[i] = design_axis(d.lam, reference.xi, reference.omega_n_sq, xq, a=d.a, b=d.b)
            ext = extended_axis(ds[i], mrac.extended, i, mrac.projection_eps)
            row = axis_vector(
                ds[i],
                mrac.law,
                mrac.gamma[i],
                mrac.sigma,
                mrac.deadzone_e0,
                mrac.deadzone_delta,
                mrac.theta_max,
                mrac.projection_eps,
                u_limit[i],
                mrac.adapt_dt_max_s,
                mrac.leakage == "implicit",
            )
            axp[i] = with_extended(row, ds[i], ext)
    designs = (ds[0], ds[1], ds[2])
    axp[:, P_ANGLE_K] = mrac.angle_filter_k
    act = mrac.actuator
    if any(act.identify) and rate_loop_tau is not None:
        # the rates output's plant is the autopilot's rate loop, not torque -> acceleration
        raise ConfigError(
            "<config>",
            "mrac.actuator.identify",
            "needs a torque output (offboard.output actuator); the rates output has none",
        )
    for i in range(3):
        if act.identify[i] and STRUCT_CODES[structure[i]] == STRUCT_PAPER:
            # measured: the paper's law's Θ̂ jumps at the command edges fooled the fit on a
            # vehicle with 50 ms motors, and the flight diverged (docs/extended_mrac.md)
            raise ConfigError(
                "<config>",
                "mrac.actuator.identify",
                f"{AXES[i]}: needs mrac.structure 'extended' on that axis, not 'paper'",
            )
    axp[:, P_ACT_ON] = [1.0 if on else 0.0 for on in act.identify]
    axp[:, P_ACT_FORGET_S] = act.forget_s
    axp[:, P_ACT_TF_S] = act.lead_filter_s
    axp[:, P_ACT_TAU_STEP] = act.tau_step_s
    lo_f, hi_f = mrac.extended.lambda_range
    for i in range(3):
        lam_i = designs[i].lam
        axp[i, P_ACT_G_LO], axp[i, P_ACT_G_HI] = sorted((lam_i * lo_f, lam_i * hi_f))
    alt = np.zeros(N_ALTP)
    alt[A_MASS] = plant.mass_kg
    alt[A_G] = plant.g_mps2
    alt[A_KP] = altitude.kp
    alt[A_KI] = altitude.ki
    alt[A_KD] = altitude.kd
    alt[A_I_MIN] = -altitude.integrator_limit
    alt[A_I_MAX] = altitude.integrator_limit
    alt[A_F_MIN] = altitude.thrust_min_n
    alt[A_F_MAX] = altitude.thrust_max_n
    alt[A_MIN_COS] = altitude.min_tilt_cos
    return ControllerVectors(
        axp=axp,
        alt=alt,
        theta0=np.asarray(mrac.theta0, dtype=float),
        designs=(designs[0], designs[1], designs[2]),
        theta_ideal=theta_ideal,
    )


def built_output(output: str) -> str:
    """The output a controller is built for: ``auto`` is the rates output (what a PX4 >=
    1.14 gets); ValueError for one no controller is built for."""
    out = "rates" if output == "auto" else output
    if out not in BUILT_OUTPUTS:
        raise ValueError(f"output {out!r}: expected one of {list(BUILT_OUTPUTS)}")
    return out


def controller_for(cfg: ExperimentConfig, output: str | None = None) -> ControllerVectors:
    """The controller a config describes, for ``output`` (default ``cfg.offboard.output``):
    the rates output designs each axis against the autopilot's closed rate loop, the
    torque and attitude outputs against the paper's model (``auto`` is the rates output,
    what a PX4 >= 1.14 gets). The flight, replay and the batch simulator all build their
    controller here."""
    out = built_output(cfg.offboard.output if output is None else output)
    rates = out in RATE_OUTPUTS
    o = cfg.offboard
    return build_controller(
        cfg.plant,
        cfg.reference,
        cfg.mrac,
        cfg.altitude,
        rate_loop_tau=o.rate_loop_tau_s if rates else None,
        rate_limit=o.rate_limit_rad_s if rates else None,
    )


def axis_bounds(vectors: ControllerVectors, sigma: float, zeta_max: float) -> dict[str, Bounds]:
    """c1, c2 per axis for this σ and ζmax."""
    return {
        name: ultimate_bounds(vectors.designs[i], vectors.theta_ideal[i], sigma, zeta_max)
        for i, name in enumerate(AXES)
    }
