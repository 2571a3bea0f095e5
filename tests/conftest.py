"""Shared test fixtures: where the shared data lives, a seeded RNG."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from shared_data import CHESSBOARD, FLAME_SAMPLE, FLAME_SAMPLE_GT, need_shared


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


@pytest.fixture
def flame_sample() -> Path:
    return need_shared(FLAME_SAMPLE)


@pytest.fixture
def flame_sample_gt() -> Path:
    return need_shared(FLAME_SAMPLE_GT)


@pytest.fixture
def chessboard() -> Path:
    return need_shared(CHESSBOARD)


@pytest.fixture(autouse=True)
def _isolated_state_dir(
    tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No test reads or writes the user's torch lockout state (~/.local/state/flamectl)."""
    if "FLAMECTL_STATE_DIR" not in os.environ:
        monkeypatch.setenv("FLAMECTL_STATE_DIR", str(tmp_path_factory.mktemp("state")))
