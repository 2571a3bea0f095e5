"""Shared test fixtures: where the shared data lives, a seeded RNG; the files' order for xdist."""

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


def pytest_configure(config: pytest.Config) -> None:
    # xdist's loadfile hands out files by descending test count by default, which puts the long
    # end-to-end files (few tests, minutes each) last: one worker ends minutes after the other.
    # The order below (slow files first) is kept instead.
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Files holding a ``slow`` test run first (longest job first: the many short files after them
    even out the two workers' ends); the order within each group, and within a file, is kept."""
    slow_files = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow_files)
