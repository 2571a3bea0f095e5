"""Shared test fixtures: where the shared data lives, a seeded RNG."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("FLAMECTL_SHARED", REPO_ROOT.parent / "shared"))
FLAME_SAMPLE = SHARED / "data" / "flame-sample"
FLAME_SAMPLE_GT = SHARED / "data" / "flame-sample-gt"
CHESSBOARD = SHARED / "data" / "chessboard-stereo"


def need_shared(path: Path) -> Path:
    """Skip (saying why) only where ../shared is absent; CI always has it."""
    if not path.exists():
        if os.environ.get("CI"):
            pytest.fail(f"{path} is missing in CI")
        pytest.skip(f"{path} not present (the shared data folder beside the repo is absent)")
    return path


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
def _isolated_state_dir(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """No test reads or writes the user's torch lockout state (~/.local/state/flamectl)."""
    if "FLAMECTL_STATE_DIR" not in os.environ:
        monkeypatch.setenv("FLAMECTL_STATE_DIR", str(tmp_path_factory.mktemp("state")))
