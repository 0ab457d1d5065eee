from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

from quadmrac_offboard.common.config import ExperimentConfig, load_config
from tests.sim_process import SimProcess

REPO = Path(__file__).resolve().parent.parent

# No per-example deadline: the first example of a property test that calls a compiled
# kernel includes numba's compilation of it (CI on a fresh clone failed one at 342 ms
# against hypothesis's 200 ms). Speed is measured in benchmarks/, not in tests.
settings.register_profile("quadmrac", deadline=None)
settings.load_profile("quadmrac")


@pytest.fixture(scope="session")
def paper_cfg() -> ExperimentConfig:
    return load_config(REPO / "configs" / "paper.toml")


@pytest.fixture
def sim_proc(tmp_path: Path) -> Iterator[SimProcess]:
    """``quadmrac sim`` (real time, its default vehicle: configs/px4.toml) as a process on
    free loopback ports."""
    s = SimProcess(tmp_path)
    try:
        yield s
    finally:
        s.kill()
