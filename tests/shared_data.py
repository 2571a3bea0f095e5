"""Where the shared data lives (``../shared`` beside the repo), for tests to read in place."""

from __future__ import annotations

import os
from pathlib import Path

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
