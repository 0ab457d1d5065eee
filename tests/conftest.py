from __future__ import annotations

from pathlib import Path

import pytest

from quadmrac_offboard.config import ExperimentConfig, load_config

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def paper_cfg() -> ExperimentConfig:
    return load_config(REPO / "configs" / "paper.toml")
