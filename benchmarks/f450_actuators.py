"""The F450's actuators, measured, and the actuator model of the one step on the F450.

Run: python benchmarks/f450_actuators.py [--seeds N] (about 1 min). Prints

1. step responses from hover (3 s of hover first; no controller): the roll command's
   differential thrust (time to 63 % of its value at 400 ms) and the yaw command's yaw
   acceleration over time;
2. the F450 case (extended law, gyro-aided angle, the demo's noise) with the actuator
   model of the one step (mrac.actuator.identify, control/actuator_model.py) off and on:
   ‖x − xm‖ rms per axis, median of seeds 101-108, and the models it compensated at the
   end of each flight.
"""

from __future__ import annotations

import argparse

import numpy as np

from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.control.layout import AXES
from quadmrac_offboard.faults.airframe_cases import (
    BASE_CONFIG,
    FLIGHT_STREAM,
    case_config,
    run_case,
    with_full_controller,
)
from sim_bridge.inner_loops import SP_ACTUATOR
from sim_bridge.jsbsim_plant import LBF, JsbsimPlant
from sim_bridge.server import warm_up

H = 0.004  # the demo's control period
BASE = with_full_controller(load_config(bundled_config_path(BASE_CONFIG)))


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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=8)
    args = ap.parse_args()
    step_responses()
    seeds = range(101, 101 + args.seeds)
    for identify in (False, True):
        base = BASE.replace(mrac__actuator__identify=[identify] * 3)  # gyro-aided either way
        runs = [run_case("airframe_f450", "extended", s, base) for s in seeds]
        med = np.median([[r["true_e_rms"][ax] for ax in AXES] for r in runs], axis=0)
        label = "actuators identified" if identify else "law's torque sent"
        print(
            f"F450 ‖x − xm‖ rms, median of {args.seeds} seeds, {label}: "
            + ", ".join(f"{ax} {v:.4f}" for ax, v in zip(AXES, med, strict=True)),
            flush=True,
        )
        if identify:
            for ax in AXES:
                ms = [r["actuator_models"][ax] for r in runs]
                taus = sorted({round(m["tau_s"] * 1e3) for m in ms if m["active"]})
                betas = sorted({m["beta"] for m in ms if m["active"]})
                n = sum(m["active"] for m in ms)
                print(f"  {ax}: compensated in {n} of {len(ms)} flights, τ {taus} ms, β {betas}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
