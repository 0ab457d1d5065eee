"""Compile options of the hot kernels (the step, the plant, the noise).

``hot`` is numba's ``njit`` with the on-disk cache and without reference counting. A
compiled function increfs every array argument on entry and decrefs it on exit, and each
view it takes; those are atomic instructions, and in the 1 kHz loop they were 60 % of the
control step's time (210 ns -> 60 ns without them). A function compiled this way cannot
allocate or return arrays, which none of these does: they write into arrays they are given.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

from numba import njit

F = TypeVar("F", bound=Callable[..., Any])

# ``_nrt`` is numba's own (underscored) option, absent from its type stubs.
_OPTIONS: dict[str, Any] = {"cache": True, "_nrt": False}
_hot = njit(**_OPTIONS)


def hot(fn: F) -> F:
    """Compile ``fn`` as a hot kernel (typed for mypy as the function it wraps)."""
    return cast(F, _hot(fn))


__all__ = ["hot"]
