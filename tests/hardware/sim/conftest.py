from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from flamectl.config import Config, load_config
from flamectl.hardware.interfaces import Robot
from flamectl.hardware.registry import open_robot


@pytest.fixture(autouse=True)
def _private_state_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # the torch lockout file must not leak between tests (or into the user's home)
    monkeypatch.setenv("FLAMECTL_STATE_DIR", str(tmp_path / "state"))


@pytest.fixture(scope="session")
def config() -> Config:
    return load_config()


@pytest.fixture
def robot(config: Config) -> Iterator[Robot]:
    r = open_robot(config, seed=7)
    try:
        yield r
    finally:
        r.close()
