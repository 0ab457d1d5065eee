"""The hot kernels' compile options: numba's private ``_nrt`` is used only where it
exists, and a kernel compiled without it (the fallback) computes the same bits."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numba import njit

from quadmrac_offboard.common import jit
from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.control.build import controller_for
from quadmrac_offboard.control.layout import N_CMD, N_DIAG, N_MEAS, N_STATE, N_U
from quadmrac_offboard.control.step import control_step_into, reset_state

if TYPE_CHECKING:
    from numba.core.dispatcher import Dispatcher


def test_options_follow_what_numba_offers() -> None:
    assert jit.compile_options(True) == {"cache": True, "_nrt": False}
    assert jit.compile_options(False) == {"cache": True}
    assert jit.compile_options(jit.has_nrt_option()) == jit.OPTIONS
    # the numba this project pins has it (pyproject bounds the version)
    assert jit.has_nrt_option()


def test_fallback_compilation_gives_the_same_step() -> None:
    """control_step_into compiled with reference counting (what a numba without ``_nrt``
    gets) against the hot kernel, over 500 noisy steps."""
    # hot() types the kernel as the function it compiles: the Dispatcher has py_func
    kernel = cast("Dispatcher[Any]", control_step_into)
    fallback = njit(**jit.compile_options(False))(kernel.py_func)
    c = controller_for(load_config(bundled_config_path("demo.toml")))
    rng = np.random.default_rng(5)
    states = [np.zeros(N_STATE), np.zeros(N_STATE)]
    us = [np.zeros(N_U), np.zeros(N_U)]
    diags = [np.zeros(N_DIAG), np.zeros(N_DIAG)]
    meas = np.zeros(N_MEAS)
    for s in states:
        reset_state(s, meas, c.theta0)
    cmd = np.zeros(N_CMD)
    cmd[:3] = 0.1
    cmd[3] = 1.0
    for _ in range(500):
        meas = rng.normal(0.0, 0.1, N_MEAS)
        control_step_into(c.axp, c.alt, states[0], meas, cmd, 0.004, us[0], diags[0])
        fallback(c.axp, c.alt, states[1], meas, cmd, 0.004, us[1], diags[1])
        assert np.array_equal(us[0], us[1])
    assert np.array_equal(states[0], states[1]) and np.array_equal(diags[0], diags[1])


def test_entry_for_is_the_kernel_for_those_types() -> None:
    """The entry point computes what the dispatcher computes, for arguments of the types it
    was taken for."""
    import numpy as np

    from quadmrac_offboard.common.jit import entry_for
    from quadmrac_offboard.offboard.signals import OUT_RATES, limits_row, setpoint_fields

    u = np.array([12.0, 0.3, -0.2, 0.1])
    meas = np.array([0.1, 0.0, -0.2, 0.0, 0.3, 0.0, 1.0, 0.0])
    diag = np.zeros(60)
    lim = limits_row((2.0, 2.0, 1.0), 30.0, (3.0, 3.0, 1.5))
    a, b = np.zeros(8), np.zeros(8)
    call = entry_for(setpoint_fields, (OUT_RATES, u, meas, diag, lim, a))
    assert call is not setpoint_fields  # this numba has the overloads
    call(OUT_RATES, u, meas, diag, lim, a)
    setpoint_fields(OUT_RATES, u, meas, diag, lim, b)
    assert a.tolist() == b.tolist() and a[7] == 0.4
