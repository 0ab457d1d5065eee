"""Issue 21's numbers as tests (slow: about 70 s). The same measurements as
benchmarks/bench_extended_law.py, which prints them with the paper's law and the
non-adaptive baseline beside; docs/extended_mrac.md records them.

True attitude error: rms of (true angle - reference model angle), the worst of roll,
pitch and yaw, median over seeds 101-108 (none of them used to choose the gains)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.control.build import controller_for
from quadmrac_offboard.control.layout import AXES, N_EXT, P_X_HI, P_X_LO
from quadmrac_offboard.experiments.simulate import BATCH_OUTPUT, simulate_batch
from quadmrac_offboard.faults.airframe_cases import (
    BASE_CONFIG,
    CASES,
    LAWS,
    median_row,
    run_case,
    with_full_controller,
)

pytestmark = pytest.mark.slow
SEEDS = tuple(range(101, 109))


def _rows(case: str) -> dict[str, dict[str, Any]]:
    return {law: median_row([run_case(case, law, s) for s in SEEDS]) for law in LAWS}


@pytest.mark.parametrize("case", list(CASES))
def test_extended_law_meets_the_target_and_beats_the_paper_law(case: str) -> None:
    rows = _rows(case)
    ext, paper, none = rows["extended"], rows["paper"], rows["none"]
    med = ext["true_angle_rms_max_median"]
    assert isinstance(med, float)
    assert med <= CASES[case].target_rad, rows
    assert ext["inside_bounds"] and not ext["crashed"]
    assert med < paper["true_angle_rms_max_median"]
    assert med < none["true_angle_rms_max_median"]
    if case == "rotor1_70":
        # what the issue reported: nothing of the paper's structure absorbs the offset
        assert paper["true_angle_rms_max_median"] > 0.3


@pytest.mark.parametrize("sigma", [0.01, 0.1])
def test_paper_scenario_no_worse_than_the_paper_law(sigma: float) -> None:
    """The reproduction's perturbed e-mod cell (5 kHz, 0.1 rad noise, seeds 1-16): the
    extended law's true attitude error within 5 % of the paper's law on every axis."""
    base = load_config()
    med = {}
    for law, (name, structure) in LAWS.items():
        if law == "none":
            continue
        cfgs = [
            base.replace(
                mrac__law=name, mrac__structure=[structure] * 3, mrac__sigma=sigma, run__seed=s
            )
            for s in range(1, 17)
        ]
        ms = simulate_batch(cfgs)
        med[law] = np.median([[m.axes[a].e_true_angle_rms for a in AXES] for m in ms], axis=0)
    assert np.all(med["extended"] <= 1.05 * med["paper"]), med


def test_noise_soak_keeps_every_estimate_in_its_box() -> None:
    """200 s of Table 1's scenario (0.1 rad noise, e-mod σ = 0.01), seeds 1-8."""
    cfg = load_config().replace(
        mrac__sigma=0.01, mrac__structure=["extended"] * 3, run__duration_s=200.0
    )
    ms = simulate_batch([cfg.replace(run__seed=s) for s in range(1, 9)])
    v = controller_for(cfg, BATCH_OUTPUT)
    lo_box = v.axp[:, P_X_LO : P_X_LO + N_EXT]
    hi_box = v.axp[:, P_X_HI : P_X_HI + N_EXT]
    for m in ms:
        assert not m.diverged
        assert m.estimates_min is not None and m.estimates_max is not None
        assert np.all(np.array(m.estimates_min) >= lo_box)
        assert np.all(np.array(m.estimates_max) <= hi_box)


# The extended law with the gyro-aided angle and the actuators identified in flight: one
# config for every case, nothing of any airframe in it (docs/extended_mrac.md).
GYRO = load_config(bundled_config_path(BASE_CONFIG)).replace(mrac__angle_filter_k=[1.0] * 3)
FULL = with_full_controller(GYRO)


@pytest.mark.parametrize("case", list(CASES))
def test_the_full_controller_meets_every_target_on_the_state_error(case: str) -> None:
    """‖x − xm‖ (angle and rate), the stricter measure: median over seeds 101-108 of the
    worst axis within the case's target, every estimate in its box, beside the paper's
    law with the same sensing (the actuator model needs the extended structure)."""
    ext = median_row([run_case(case, "extended", s, FULL) for s in SEEDS])
    paper = median_row([run_case(case, "paper", s, GYRO) for s in SEEDS])
    med = ext["true_e_rms_max_median"]
    assert isinstance(med, float)
    assert med <= CASES[case].target_rad, ext
    assert ext["inside_bounds"] and not ext["crashed"]
    assert med < paper["true_e_rms_max_median"]
