"""quadmrac: decentralized robust MRAC (e-modification) for quadrotors over MAVLink.

The notebook API is one import (quadmrac_offboard/api.py)::

    from quadmrac_offboard import load_config, simulate, fly_virtual, replay

Its names are loaded on first use, so ``quadmrac --version`` stays fast.
"""

from __future__ import annotations

from typing import Any

import quadmrac_offboard.common.numba_cache  # noqa: F401  (before numba: the kernels' cache)

__version__ = "0.2.0"
_API = (
    "TRACE_COLUMNS",
    "fly_virtual",
    "load_config",
    "replay",
    "simulate",
    "simulate_batch",
    "table",
)


def __getattr__(name: str) -> Any:
    if name in _API:
        from quadmrac_offboard import api

        return getattr(api, name)
    raise AttributeError(f"module 'quadmrac_offboard' has no attribute {name!r}")


__all__ = list(_API)
