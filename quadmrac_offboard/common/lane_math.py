"""Sine and cosine that LLVM can vectorise: no libm call, no branch.

numba's llvmlite here has no SVML, so a loop over SIMD lanes that calls ``math.sin`` is
either not vectorised or calls libm once per lane. ``sincos`` is written in plain
arithmetic and selects only (``a if c else b`` of two computed values, which LLVM turns
into a blend), so a loop over lanes that inlines it becomes packed AVX2 code.

Method (fdlibm's, without its branches):

- Range reduction by Cody-Waite: n = round(x·2/π) by the 1.5·2⁵² trick (exact rounding
  to nearest, no conversion to an integer), x - n·π/2 with π/2 split in two parts of 33
  bits (P1, P2) and the rest (P2T), kept as a head y0 and a tail y1 (fdlibm's second
  reduction step, taken always); n·P1 and n·P2 are exact for |n| < 2²⁰.
- On [-π/4, π/4]: fdlibm's minimax polynomials __kernel_sin (degree 13) and
  __kernel_cos (degree 14, with its correction for the 1 - z/2 part), with the tail y1;
  both are within 2⁻⁵⁸ of sin and cos on that interval.
- The quadrant n mod 4 picks ±sin r or ±cos r.

Measured error against libm's sin and cos (tests/test_lane_kernel.py, 200 000 seeded
points per range): at most 1 ulp of the result over |x| ≤ 0.5, 4π (the plant's angles
stay within a radian unless a run tumbles), 10³ and 2²⁰·π/2 (about 1.6·10⁶ rad), and
equal to libm's result in 97 % of the points. Beyond 2²⁰·π/2 the reduction is no longer
exact and the error grows (for such an angle the run has long diverged); NaN and ±Inf
give NaN, as libm does; sin(-0.0) is +0.0.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# round-to-nearest by adding and subtracting 1.5 * 2**52 (valid for |v| < 2**51)
_ROUND = 6755399441055744.0
_TWO_OVER_PI = 6.36619772367581382433e-01
# π/2 = P1 + P2 + P2T (fdlibm's pio2_1, pio2_2 of 33 bits each, pio2_2t the rest)
_P1 = 1.57079632673412561417e00
_P2 = 6.07710050630396597660e-11
_P2T = 2.02226624879595063154e-21
# __kernel_sin
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
# __kernel_cos
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11

# the tested range (see the module docstring)
EXACT_REDUCTION_MAX = 2.0**20


@njit(cache=True, inline="always")
def sincos(x: float) -> tuple[float, float]:
    """(sin x, cos x), branch-free; within 1 ulp of libm for |x| ≤ 2²⁰·π/2 (module docstring)."""
    t = x * _TWO_OVER_PI + _ROUND
    n = t - _ROUND
    # x - n·π/2 as y0 + y1 (fdlibm's second reduction step, taken always)
    r1 = x - n * _P1  # exact
    w = n * _P2  # exact
    r = r1 - w
    w = n * _P2T - ((r1 - r) - w)
    y0 = r - w
    y1 = (r - y0) - w
    z = y0 * y0
    # sin(y0 + y1): fdlibm __kernel_sin
    v = z * y0
    ps = _S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))
    s = y0 - ((z * (0.5 * y1 - v * ps) - y1) - v * _S1)
    # cos(y0 + y1): fdlibm __kernel_cos
    pc = z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + (z * pc - y0 * y1))
    # quadrant: n mod 4 as a float in {0, 1, 2, 3} (n is a whole number below 2**51)
    q = n - 4.0 * _floor_quarter(n)
    odd = (q == 1.0) | (q == 3.0)
    sin_v = c if odd else s
    cos_v = s if odd else c
    sin_neg = q >= 2.0
    cos_neg = (q == 1.0) | (q == 2.0)
    return (-sin_v if sin_neg else sin_v), (-cos_v if cos_neg else cos_v)


@njit(cache=True, inline="always")
def _floor_quarter(n: float) -> float:
    """floor(n / 4) for a whole number n (|n| < 2**50), without a libm floor: n/4 is exact,
    rounding it to nearest and stepping down where that went up gives the floor."""
    a = n * 0.25
    b = (a + _ROUND) - _ROUND
    return b - 1.0 if b > a else b


@njit(cache=True)
def sincos_into(x: np.ndarray, s_out: np.ndarray, c_out: np.ndarray) -> None:
    """Elementwise :func:`sincos` over 1-D float64 arrays (for tests and callers outside
    compiled code)."""
    for i in range(x.shape[0]):
        s, c = sincos(x[i])
        s_out[i] = s
        c_out[i] = c


__all__ = ["EXACT_REDUCTION_MAX", "sincos", "sincos_into"]
