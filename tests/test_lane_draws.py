"""The random draws across lanes (issue 23): bit for bit the scalar kernel's draws.

Each lane must draw from its own generator exactly what sim_bridge.stepping.draws_at
draws for that run, in the same order (rejections, the normal's tail and ζ's clipping
included), and a lane that has stopped must not draw at all."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from quadmrac_offboard.experiments.lane_draws import LANES, draws_lanes, uniform_noise
from sim_bridge.disturbances import N_DR, N_NM, NM_SENS_HOLD, NM_SENS_STD, noise_model
from sim_bridge.rng import new_state
from sim_bridge.stepping import draws_at

NM_ROW = 0
DR_ROW = N_NM
N_ROWS = N_NM + N_DR


@njit(cache=False)
def _lanes(
    nm: np.ndarray, rngs: np.ndarray, steps: int, stop_at: np.ndarray, out: np.ndarray
) -> None:
    """draws_lanes for ``steps`` steps; lane j stops drawing from step stop_at[j]; out
    (steps, N_DR, LANES) the draws after each step."""
    g = np.zeros(N_ROWS * LANES)
    ctr = np.zeros(LANES, np.uint64)
    live = np.zeros(LANES, np.uint64)
    left = np.zeros(2, np.int64)
    for j in range(LANES):
        ctr[j] = rngs[j, 0]
        for q in range(N_NM):
            g[(NM_ROW + q) * LANES + j] = nm[j, q]
    for k in range(steps):
        for j in range(LANES):
            live[j] = 1 if k < stop_at[j] else 0
        draws_lanes(k, g, NM_ROW, DR_ROW, ctr, live, rngs, left)
        for q in range(N_DR):
            for j in range(LANES):
                out[k, q, j] = g[(DR_ROW + q) * LANES + j]
    for j in range(LANES):
        rngs[j, 0] = ctr[j]


@njit(cache=False)
def _scalar(
    nm: np.ndarray, rngs: np.ndarray, steps: int, stop_at: np.ndarray, out: np.ndarray
) -> None:
    dr = np.zeros((LANES, N_DR))
    for k in range(steps):
        for j in range(LANES):
            if k < stop_at[j]:
                draws_at(k, rngs[j], nm[j], dr[j])
            for q in range(N_DR):
                out[k, q, j] = dr[j, q]


def _models(zeta_std: float, zeta_max: float, zeta_hold: int, sens_hold: int) -> np.ndarray:
    nm = np.zeros((LANES, N_NM))
    for j in range(LANES):
        scale = 1.0 + 0.1 * j  # per-lane deviations differ; the structure does not
        zeta = np.array([zeta_std, 4 * zeta_std, 0.0, 2 * zeta_std, zeta_std, 0.0]) * scale
        sens = np.array([0.1, 0.0, 0.1, 0.02, 0.05, 0.0, 0.01, 0.0]) * scale
        nm[j] = noise_model(zeta, zeta_max, zeta_hold, sens, sens_hold)
    return nm


@pytest.mark.parametrize(
    ("zeta_std", "zeta_max", "zeta_hold", "sens_hold"),
    [(0.0, 0.25, 1, 1), (0.5, 0.25, 1, 1), (2.0, 0.25, 3, 5), (0.3, 10.0, 2, 1)],
    ids=["sensor-only", "zeta-clipped", "holds", "zeta-unclipped"],
)
def test_lane_draws_equal_scalar_draws_bit_for_bit(
    zeta_std: float, zeta_max: float, zeta_hold: int, sens_hold: int
) -> None:
    nm = _models(zeta_std, zeta_max, zeta_hold, sens_hold)
    assert uniform_noise(nm)
    steps = 4000
    stop_at = np.array([steps, steps, 17, steps, 0, 2500, steps, 1], dtype=np.int64)
    r1 = np.stack([new_state(42, j) for j in range(LANES)])
    r2 = r1.copy()
    got = np.zeros((steps, N_DR, LANES))
    want = np.zeros((steps, N_DR, LANES))
    _lanes(nm, r1, steps, stop_at, got)
    _scalar(nm, r2, steps, stop_at, want)
    for j in range(LANES):
        live = slice(0, int(stop_at[j]))  # a stopped lane's rows are not read
        np.testing.assert_array_equal(got[live, :, j], want[live, :, j])
    np.testing.assert_array_equal(r1, r2)  # every generator left where the scalar's is
    # the draws went through the slow paths too: 4000 steps x 4-5 normals x 8 lanes
    # reject about 1.2 %; and ζ clipped where asked
    if zeta_max < 1.0 and zeta_std > 0:
        a, b = want[:, 0, 0], want[:, 1, 0]
        assert np.max(np.hypot(a, b)) == pytest.approx(zeta_max, rel=1e-12)


def test_uniform_noise_tells_a_mixed_group() -> None:
    nm = _models(0.5, 0.25, 1, 1)
    assert uniform_noise(nm)
    other = nm.copy()
    other[3, NM_SENS_STD] = 0.0  # one lane without noise on a channel the others have
    assert not uniform_noise(other)
    other = nm.copy()
    other[5, NM_SENS_HOLD] = 2.0  # another sensor hold
    assert not uniform_noise(other)
