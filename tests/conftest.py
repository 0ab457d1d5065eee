from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from quadmrac_offboard.config import ExperimentConfig, load_config
from tests.sim_process import SimProcess

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def paper_cfg() -> ExperimentConfig:
    return load_config(REPO / "configs" / "paper.toml")


@pytest.fixture
def sim_proc(tmp_path: Path) -> Iterator[SimProcess]:
    """``quadmrac sim`` (real time, paper plant) as a process on free loopback ports."""
    s = SimProcess(tmp_path)
    try:
        yield s
    finally:
        s.kill()
