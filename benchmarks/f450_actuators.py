"""Why the F450's (angle, rate) error stays above issue 21's 0.02: its actuators, measured.

Run: python benchmarks/f450_actuators.py [--seeds N] (about 2 min). Exploration, not a
product feature: nothing here is in the controller. Prints

1. step responses from hover (3 s of hover first; no controller): the roll command's
   differential thrust (time to 63 % of its value at 400 ms) and the yaw command's yaw
   acceleration over time;
2. the rotors' lag identified in flight from the controller's own data (the extended law
   with the gyro-aided angle, seed 1): per axis, for lags τ of 0-100 ms, a least-squares
   fit of the measured angular acceleration to the lagged torque command (forgetting over
   20 s); the τ of the smallest residual, and that residual over τ = 0's;
3. the F450 case (extended law, gyro-aided angle, the demo's noise) with a lead-lag
   (τs + 1)/(τf s + 1) between the controller and the plant, τ from item 2, τf = 10 ms,
   against the same flights without it: ‖x − xm‖ rms per axis, median of seeds 101-108.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

import numpy as np

from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.faults.airframe_cases import (
    BASE_CONFIG,
    FLIGHT_STREAM,
    case_config,
    run_case,
)
from sim_bridge.inner_loops import SP_ACTUATOR
from sim_bridge.jsbsim_plant import LBF, JsbsimPlant
from sim_bridge.server import warm_up

H = 0.004  # the demo's control period
TAUS = np.round(np.arange(0.0, 0.1001, 0.01), 3)
MEASURED = (1, 3, 5)  # the rates in the measurement vector: roll, pitch, yaw
BASE = load_config(bundled_config_path(BASE_CONFIG)).replace(mrac__angle_filter_k=[1.0] * 3)


def _hovering_f450() -> JsbsimPlant:
    cfg = case_config(BASE.replace(sensor__angle_std_rad=0.0), "none", 1)
    p = JsbsimPlant(cfg)
    warm_up(p)
    p.reset(FLIGHT_STREAM)
    for _ in range(750):
        p.step(SP_ACTUATOR, np.array([p.hover_thrust_n(), 0.0, 0.0, 0.0]), 4)
    return p


def step_responses() -> None:
    p = _hovering_f450()
    f = p.hover_thrust_n()
    diff = []
    for _ in range(100):
        p.step(SP_ACTUATOR, np.array([f, 0.5, 0.0, 0.0]), 4)
        th = [float(p.fdm[f"propulsion/engine[{i}]/thrust-lbs"]) * LBF for i in range(4)]
        diff.append(th[1] + th[2] - th[0] - th[3])
    d = np.array(diff)
    k63 = int(np.argmax(d >= 0.632 * d[-1]))
    print(
        f"roll 0.5 N step: differential thrust {d[-1]:.3f} N at 400 ms, 63 % at {(k63 + 1) * 4} ms"
    )
    p = _hovering_f450()
    prev = p.truth()[5]
    acc = []
    for _ in range(40):
        p.step(SP_ACTUATOR, np.array([f, 0.0, 0.0, 0.05]), 4)
        r = p.truth()[5]
        acc.append((r - prev) / H)
        prev = r
    at = ", ".join(f"{(k + 1) * 4} ms {acc[k]:.2f}" for k in (1, 4, 9, 19, 39))
    print(f"yaw 0.05 N·m step: yaw acceleration (rad/s²) {at}")


class LagIdentifier:
    """Per axis and per candidate τ: the commanded torque through a first-order lag τ, and
    the least-squares sums of the fit acc = λ T + c, with exponential forgetting."""

    def __init__(self, forget_s: float = 20.0) -> None:
        self.a = np.where(TAUS > 0, np.exp(-H / np.maximum(TAUS, 1e-9)), 0.0)
        self.t = np.zeros((3, len(TAUS)))
        self.s = np.zeros((3, len(TAUS), 6))
        self.lam = math.exp(-H / forget_s)
        self.prev_rate: np.ndarray | None = None
        self.u_prev = np.zeros(3)

    def __call__(self, u: np.ndarray, meas: np.ndarray) -> None:
        rate = meas[list(MEASURED)]
        t_new = self.a * self.t + (1.0 - self.a) * self.u_prev[:, None]
        if self.prev_rate is not None:
            acc = (rate - self.prev_rate) / H
            x = 0.5 * (self.t + t_new)  # the torque over the interval the rate changed in
            y = acc[:, None]
            self.s *= self.lam
            for q, v in enumerate((x * x, x, np.ones_like(x), x * y, y + 0 * x, y * y + 0 * x)):
                self.s[:, :, q] += v
        self.t = t_new
        self.prev_rate = rate
        self.u_prev = u[1:4].copy()

    def residuals(self) -> np.ndarray:
        stt, st, s1, sty, sy, syy = (self.s[:, :, q] for q in range(6))
        det = stt * s1 - st * st
        return syy - (s1 * sty * sty - 2.0 * st * sty * sy + stt * sy * sy) / det


def identify(case: str) -> list[float]:
    ident = LagIdentifier()
    run_case(case, "extended", 1, BASE, shape_output=ident)
    res = ident.residuals()
    best = np.argmin(res, axis=1)
    out = []
    for i, ax in enumerate(("roll", "pitch", "yaw")):
        ratio = res[i, best[i]] / res[i, 0]
        print(f"  {case} {ax}: τ = {TAUS[best[i]] * 1e3:.0f} ms (residual {ratio:.3f} of τ = 0's)")
        out.append(float(TAUS[best[i]]) if ratio < 0.8 else 0.0)  # else: not identifiable
    return out


def lead_lag(taus: list[float], tf_s: float = 0.01) -> Callable[[np.ndarray, np.ndarray], None]:
    """u -> the command whose first-order-lagged torque (τ per axis) is u lagged by τf:
    T_f+ = αf T_f + (1 − αf) u, then u' = (T_f+ − α T̂)/(1 − α), T̂+ = α T̂ + (1 − α) u'."""
    a = [math.exp(-H / t) if t > 0 else 0.0 for t in taus]
    af = math.exp(-H / tf_s)
    state: dict[str, np.ndarray] = {}

    def shape(u: np.ndarray, meas: np.ndarray) -> None:
        if not state:
            state["tf"] = u[1:4].copy()
            state["t"] = u[1:4].copy()
        tf, t = state["tf"], state["t"]
        for i in range(3):
            if a[i] == 0.0:
                continue
            tf[i] = af * tf[i] + (1.0 - af) * u[1 + i]
            v = (tf[i] - a[i] * t[i]) / (1.0 - a[i])
            t[i] = a[i] * t[i] + (1.0 - a[i]) * v
            u[1 + i] = v

    return shape


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=8)
    args = ap.parse_args()
    step_responses()
    print("lag identified in flight (extended law, gyro-aided angle, seed 1):")
    taus = identify("airframe_f450")
    identify("rotor1_70")
    seeds = range(101, 101 + args.seeds)
    for label, fn in (("without", None), (f"lead-lag τ = {taus}", "lead")):
        rows = []
        for s in seeds:
            shape = lead_lag(taus) if fn else None
            r = run_case("airframe_f450", "extended", s, BASE, shape_output=shape)
            rows.append([r["true_e_rms"][ax] for ax in ("roll", "pitch", "yaw")])
        med = np.median(rows, axis=0)
        print(
            f"F450 ‖x − xm‖ rms, median of {args.seeds} seeds, {label}: "
            f"roll {med[0]:.4f}, pitch {med[1]:.4f}, yaw {med[2]:.4f}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
