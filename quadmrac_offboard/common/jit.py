"""Compile options of the hot kernels (the step, the plant, the noise).

``hot`` is numba's ``njit`` with the on-disk cache and without reference counting. A
compiled function increfs every array argument on entry and decrefs it on exit, and each
view it takes; those are atomic instructions, and in the 1 kHz loop they were 60 % of the
control step's time (210 ns -> 60 ns without them). A function compiled this way cannot
allocate or return arrays, which none of these does: they write into arrays they are given.

``_nrt`` is numba's own, underscored option: a numba without it gets the kernels compiled
with reference counting (the same results, slower; tests/test_jit.py compiles a kernel both
ways). pyproject.toml bounds numba to the versions this was measured with.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

from numba import njit

F = TypeVar("F", bound=Callable[..., Any])


def has_nrt_option() -> bool:
    """Whether this numba accepts ``_nrt`` (an internal option: its home may move)."""
    try:
        from numba.core.cpu import CPUTargetOptions
    except ImportError:  # pragma: no cover - a numba that reorganised its internals
        return False
    return hasattr(CPUTargetOptions, "_nrt")


def compile_options(nrt_option: bool) -> dict[str, Any]:
    """njit options for the hot kernels: cached, and without reference counting when the
    option exists."""
    return {"cache": True, "_nrt": False} if nrt_option else {"cache": True}


OPTIONS = compile_options(has_nrt_option())
_hot = njit(**OPTIONS)


def hot(fn: F) -> F:
    """Compile ``fn`` as a hot kernel (typed for mypy as the function it wraps)."""
    return cast(F, _hot(fn))


def entry_for(kernel: Any, args: tuple[Any, ...]) -> Callable[..., Any]:
    """The compiled entry point of ``kernel`` for the types of ``args`` (compiled now if
    it is not yet): a caller that passes arguments of these same types on every call
    skips the dispatcher's matching of types, which for the twenty arguments of the
    in-flight period cost 2 µs against 0.5 µs of the call itself. numba's
    ``overloads`` (keyed by the argument types) is public but not promised: without it
    the dispatcher itself is returned."""
    from numba import typeof

    try:
        sig = tuple(typeof(a) for a in args)  # type: ignore[no-untyped-call]
        res = kernel.overloads.get(sig)
        if res is None:
            kernel.compile(sig)
            res = kernel.overloads[sig]
        return cast(Callable[..., Any], res.entry_point)
    except (AttributeError, KeyError, TypeError):  # pragma: no cover - another numba
        return cast(Callable[..., Any], kernel)


__all__ = ["OPTIONS", "compile_options", "entry_for", "has_nrt_option", "hot"]
