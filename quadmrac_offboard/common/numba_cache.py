"""Where numba keeps the compiled kernels: a directory named after the kernels' sources.

numba checks a cached kernel against its own file's timestamp only: a kernel whose callee
in another file changed is loaded stale, and computes with the old callee (it happened
here: a changed control law gave wrong results until the cache was deleted). So every
kernel is cached under a key made of all the compiled modules' sources: any change to any
of them starts a fresh cache (numba's own index already tells numba and Python versions
apart). A ``NUMBA_CACHE_DIR``
set by the user is left alone. Runs before numba is imported (the packages' __init__).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path

KEEP = 3  # older cache directories kept beside the current one (switching branches)
_ROOT = Path(__file__).resolve().parent.parent.parent
PACKAGES = ("quadmrac_offboard", "sim_bridge")


def _compiled_sources() -> list[Path]:
    """The modules that compile kernels (they import numba or the house's jit options)."""
    out = []
    for pkg in PACKAGES:
        for p in sorted((_ROOT / pkg).rglob("*.py")):
            text = p.read_bytes()
            if b"numba" in text or b"common.jit import" in text:
                out.append(p)
    return out


def source_key() -> str:
    h = hashlib.sha256()
    for p in _compiled_sources():
        h.update(p.relative_to(_ROOT).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def cache_root() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "quadmrac" / "numba"


configured: Path | None = None  # the directory chosen here (None: the user's or numba's)


def configure() -> None:
    """Point numba at this source tree's cache directory (unless the user chose one)."""
    global configured
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    try:
        where = cache_root() / source_key()
        where.mkdir(parents=True, exist_ok=True)
    except OSError:  # no writable home: numba's default (beside the sources) it is
        return
    os.environ["NUMBA_CACHE_DIR"] = str(where)
    configured = where
    if "numba" in sys.modules:  # imported before us: its config was read already
        sys.modules["numba"].config.CACHE_DIR = str(where)
    _prune(where)


def _prune(current: Path) -> None:
    others = sorted(
        (p for p in current.parent.iterdir() if p.is_dir() and p != current),
        key=lambda p: p.stat().st_mtime,
        reverse=True,
    )
    for old in others[KEEP:]:
        shutil.rmtree(old, ignore_errors=True)
    os.utime(current)  # the current one is the newest


configure()
