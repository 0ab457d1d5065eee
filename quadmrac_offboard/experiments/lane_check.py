"""How far the lane kernel's metrics are from the scalar kernel's (issue 23's 1e-12).

Every named value of :class:`~quadmrac_offboard.control.scoring.RunMetrics` is compared
relative to its scale: its own size, except for the signed values that pass through zero
(the final Θ̂ and the lowest and highest estimates), whose scale is the axis's largest
|Θ̂| over the run. Relative to their own size those would measure nothing but the
distance of the run's end from a zero crossing: the yaw's ideal Θ is 0 (Jx = Jy), so its
final Θ̂ is a few 1e-5 and a difference of 1e-16 in it is 1e-12 "relative".
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import fields

from quadmrac_offboard.control.scoring import RunMetrics

_SIGNED = ("theta_hat_final",)


def named_values(m: RunMetrics) -> Iterator[tuple[str, float, float]]:
    """(name, value, scale floor) of every number in a RunMetrics."""
    for axis, am in m.axes.items():
        peak = am.theta_hat_max_abs
        for f in fields(am):
            v = float(getattr(am, f.name))
            yield f"{axis}.{f.name}", v, peak if f.name in _SIGNED else 0.0
    peaks = [am.theta_hat_max_abs for am in m.axes.values()]
    for label, est in (("estimates_min", m.estimates_min), ("estimates_max", m.estimates_max)):
        for i, row in enumerate(est or ()):
            for j, v in enumerate(row):
                yield f"{label}[{i}][{j}]", float(v), peaks[i]
    for name in ("altitude_e_rms", "z_final_m", "t_end_s", "sample_period_s"):
        yield name, float(getattr(m, name)), 0.0
    yield "diverged", float(m.diverged), 0.0


def scaled_difference(a: float, b: float, floor: float) -> float:
    """|a - b| over max(|a|, |b|, floor); 0 for equal values (NaN included), inf where
    only one is NaN."""
    if a == b or (math.isnan(a) and math.isnan(b)):
        return 0.0
    if math.isnan(a) or math.isnan(b):
        return math.inf
    return abs(a - b) / max(abs(a), abs(b), floor)


def max_scaled_difference(
    ref: Sequence[RunMetrics], other: Sequence[RunMetrics]
) -> tuple[float, str]:
    """The largest :func:`scaled_difference` over runs and named values, and where."""
    if len(ref) != len(other):
        raise ValueError("the two batches have different lengths")
    worst, where = 0.0, "all equal"
    for k, (ma, mb) in enumerate(zip(ref, other, strict=True)):
        for (name, a, floor), (_, b, _) in zip(named_values(ma), named_values(mb), strict=True):
            d = scaled_difference(a, b, floor)
            if d > worst:
                worst, where = d, f"run {k}: {name} {a!r} vs {b!r}"
    return worst, where


__all__ = ["max_scaled_difference", "named_values", "scaled_difference"]
