"""The batch across SIMD lanes (issue 23): the polynomial sine and cosine against libm,
that LLVM vectorises it, and the lane kernel's metrics against the scalar kernel's."""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pytest
from numba import njit

from quadmrac_offboard.common.config import ExperimentConfig, load_config
from quadmrac_offboard.common.lane_math import EXACT_REDUCTION_MAX, sincos, sincos_into
from quadmrac_offboard.experiments.lane_check import max_scaled_difference, scaled_difference
from quadmrac_offboard.experiments.lane_kernel import LANES
from quadmrac_offboard.experiments.simulate import simulate_batch

TOL = 1e-12


def _ulps(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    return np.abs(got - want) / np.spacing(np.abs(want))


@pytest.mark.parametrize(
    "limit",
    [0.5, 4.0 * math.pi, 1e3, EXACT_REDUCTION_MAX * math.pi / 2],
    ids=["0.5", "4pi", "1e3", "2^20*pi/2"],
)
def test_sincos_within_one_ulp_of_libm(limit: float) -> None:
    """200 000 seeded points per range; libm (math.sin, math.cos) is the reference."""
    x = np.random.default_rng(23).uniform(-limit, limit, 200_000)
    s = np.empty_like(x)
    c = np.empty_like(x)
    sincos_into(x, s, c)
    want_s = np.array([math.sin(v) for v in x])
    want_c = np.array([math.cos(v) for v in x])
    assert _ulps(s, want_s).max() <= 1.0
    assert _ulps(c, want_c).max() <= 1.0
    # and libm's result itself in nearly all points
    assert np.mean(s == want_s) > 0.95 and np.mean(c == want_c) > 0.95


def test_sincos_special_values() -> None:
    x = np.array([0.0, 5e-324, 1e-300, 1e-8, math.pi / 2, math.pi, -math.pi, np.nan, np.inf])
    s = np.empty_like(x)
    c = np.empty_like(x)
    sincos_into(x, s, c)
    for v, sv, cv in zip(x, s, c, strict=True):
        if not math.isfinite(v):
            assert math.isnan(sv) and math.isnan(cv)
        else:
            assert abs(sv - math.sin(v)) <= np.spacing(abs(math.sin(v)))
            assert abs(cv - math.cos(v)) <= np.spacing(abs(math.cos(v)))


# numba's stubs do not list its private _nrt option: the options as a dict (and the
# signature None, its default, to pick the decorator-factory overload)
NO_CACHE: dict[str, Any] = {"cache": False, "_nrt": False}


@njit(None, **NO_CACHE)
def _lane_loop(a: np.ndarray, n: int) -> None:
    for _ in range(n):
        for j in range(8):
            s, c = sincos(a[j])
            a[j] = a[j] + 1e-3 * s * c


def test_a_lane_loop_of_sincos_is_vectorised() -> None:
    """The inner loop over lanes compiles to packed AVX double arithmetic (ymm with AVX2,
    zmm with AVX-512: LLVM compiles for the host CPU) and no libm call; compiled here
    without the cache (numba does not show cached code)."""
    a = np.linspace(0.0, 1.0, 8)
    _lane_loop(a, 2)
    asm = _lane_loop.inspect_asm(_lane_loop.signatures[0])
    if "ymm" not in asm and "zmm" not in asm:
        pytest.skip("no AVX on this CPU: nothing to vectorise into")
    assert len(re.findall(r"\bvmulpd\b.*[yz]mm", asm)) >= 10
    # the quadrant's selects: AVX2 blends by a vector mask, AVX-512 by a mask register
    # (vblendmpd, or an operation masked by {%k1} ... {%k7})
    selects = re.findall(r"\bvblendvpd\b|\bv\w+pd\b.*\{%k[1-7]\}", asm)
    assert len(selects) >= 2
    assert not re.search(r"call\w*\s+\S*(sin|cos)", asm)


def test_scaled_difference() -> None:
    assert scaled_difference(1.0, 1.0, 0.0) == 0.0
    assert scaled_difference(math.nan, math.nan, 0.0) == 0.0
    assert scaled_difference(math.nan, 1.0, 0.0) == math.inf
    assert scaled_difference(1.0, 1.0 + 1e-12, 0.0) == pytest.approx(1e-12, rel=1e-3)
    assert scaled_difference(1e-5, 1e-5 + 1e-16, 0.1) == pytest.approx(1e-15, rel=1e-3)


def _base(seconds: float = 3.0) -> ExperimentConfig:
    return load_config().replace(
        run__dt_s=0.001, run__control_period_s=0.001, run__duration_s=seconds
    )


LAWS: dict[str, dict[str, Any]] = {
    "mrac": {"mrac__law": "mrac", "mrac__sigma": 0.0},
    "sigma": {"mrac__law": "sigma", "mrac__sigma": 0.01},
    "emod": {"mrac__law": "emod"},
    "emod_implicit": {"mrac__law": "emod", "mrac__leakage": "implicit"},
    "deadzone": {"mrac__law": "deadzone", "mrac__deadzone_e0": 0.05},
    "smooth_deadzone": {"mrac__law": "smooth_deadzone", "mrac__deadzone_e0": 0.08},
    "projection": {"mrac__law": "projection", "mrac__theta_max": 0.03},
    "none": {"mrac__law": "none"},
}
NOISE: dict[str, dict[str, Any]] = {
    "sensor": {},
    "quiet": {"sensor__angle_std_rad": 0.0},
    "process": {"perturbation__angle_std": 0.5, "perturbation__rate_std": 2.0},
}


def _compare(cfgs: list[ExperimentConfig], truth: bool = True) -> float:
    ref = simulate_batch(cfgs, truth=truth)
    got = simulate_batch(cfgs, truth=truth, lanes=True)
    worst, where = max_scaled_difference(ref, got)
    assert worst <= TOL, where
    return worst


@pytest.mark.parametrize("noise", sorted(NOISE))
def test_lanes_equal_scalar_kernel_every_law(noise: str) -> None:
    """Every update law, LANES + 3 seeds each (a padded group), in one batch: the laws
    go to groups of their own."""
    cfgs = [
        _base().replace(run__seed=s, **LAWS[law], **NOISE[noise])
        for law in sorted(LAWS)
        for s in range(LANES + 3)
    ]
    _compare(cfgs)


def test_lanes_equal_scalar_kernel_mixed_batch() -> None:
    """Runs of different commands, plants, noise and rates in one group, the decentralized
    model, a slower control rate, truth off; and a run with motor lag (not lane-eligible:
    the scalar kernel) among them."""
    b = _base()
    cfgs = [
        b.replace(run__seed=1),
        # no sensor noise in the first group of noisy runs: its draws run per run
        # (lane_draws.uniform_noise); the second group's across lanes
        b.replace(run__seed=10, sensor__angle_std_rad=0.0),
        b.replace(run__seed=2, command__roll__amplitude=0.1, command__yaw__kind="sine"),
        b.replace(run__seed=3, plant__model="decentralized"),
        b.replace(run__seed=4, plant__gyroscopic=False, plant__mass_kg=2.2),
        b.replace(run__seed=5, plant__motor_tau_s=0.02),
        b.replace(run__seed=6, initial__attitude_rad=(0.2, -0.1, 3.0)),
        b.replace(run__seed=7, command__pitch__kind="step", command__pitch__delay_s=1.0),
        b.replace(run__seed=8, mrac__adapt_dt_max_s=0.0005),
        b.replace(run__seed=9, command__yaw__amplitude=3.0, command__yaw__kind="sine"),
    ]
    _compare(cfgs)
    _compare(cfgs, truth=False)
    slow = [c.replace(run__control_period_s=0.004, metrics__sample_period_s=0.004) for c in cfgs]
    _compare(slow)


def test_lanes_diverged_runs_stop_as_the_scalar_kernel_does() -> None:
    """A Γ far too large for 1 kHz: the runs blow up; when and the flag agree."""
    cfgs = [_base(2.0).replace(run__seed=s, mrac__gamma=(3e6, 3e6, 3e6)) for s in range(LANES)]
    ref = simulate_batch(cfgs)
    got = simulate_batch(cfgs, lanes=True)
    assert any(m.diverged for m in ref)
    for a, b in zip(ref, got, strict=True):
        assert a.diverged == b.diverged
        assert a.t_end_s == pytest.approx(b.t_end_s, abs=0.0021)


def test_lanes_equal_scalar_kernel_long_runs() -> None:
    """bench_lanes.py's run length: 50 s at 1 kHz, 96 runs (three laws, two noise models,
    16 seeds each); a few seconds once compiled."""
    cfgs = [
        _base(50.0).replace(run__seed=s, **LAWS[law], **NOISE[noise])
        for law in ("emod", "smooth_deadzone", "projection")
        for noise in ("sensor", "process")
        for s in range(16)
    ]
    _compare(cfgs)
