"""The kernels' cache is keyed by every compiled module's source: a kernel whose callee
changed in another file is never loaded stale."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from quadmrac_offboard.common import numba_cache


def test_the_key_follows_every_compiled_source(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    for pkg in numba_cache.PACKAGES:
        (tmp_path / pkg).mkdir()
    callee = tmp_path / "sim_bridge" / "callee.py"
    callee.write_text("from numba import njit\n@njit\ndef f(x):\n    return x + 1\n")
    (tmp_path / "quadmrac_offboard" / "caller.py").write_text(
        "from quadmrac_offboard.common.jit import hot\n"
    )
    plain = tmp_path / "quadmrac_offboard" / "plain.py"
    plain.write_text("X = 1\n")
    monkeypatch.setattr(numba_cache, "_ROOT", tmp_path)
    k0 = numba_cache.source_key()
    plain.write_text("X = 2\n")  # no kernel in it: the cache stays
    assert numba_cache.source_key() == k0
    callee.write_text(callee.read_text().replace("+ 1", "+ 2"))
    assert numba_cache.source_key() != k0


def test_the_process_uses_it_and_a_users_choice_wins(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import numba

    if numba_cache.configured is None:
        pytest.skip("NUMBA_CACHE_DIR was set by the user for this run")
    assert numba_cache.configured.name == numba_cache.source_key()
    # numba.config sets its options at run time: its stubs do not have them
    assert str(numba_cache.configured) == numba.config.CACHE_DIR  # type: ignore[attr-defined]
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    numba_cache.configure()
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path)


def test_old_directories_are_pruned(tmp_path: Path) -> None:
    dirs = []
    for i in range(6):
        d = tmp_path / f"k{i}"
        d.mkdir()
        os.utime(d, (1000 + i, 1000 + i))
        dirs.append(d)
    numba_cache._prune(dirs[0])
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == ["k0", "k3", "k4", "k5"]
