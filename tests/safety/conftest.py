"""Fixtures of the safety tests: a private lockout state dir, fake robots, an in-memory event log."""

from __future__ import annotations

from pathlib import Path

import pytest
from safety_fakes import FakeRobot

from flamectl.config.schema import SafetyConfig
from flamectl.io.events import EventLog
from flamectl.safety.controller import TorchController


@pytest.fixture(autouse=True)
def state_dir_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    d = tmp_path / "state"
    monkeypatch.setenv("FLAMECTL_STATE_DIR", str(d))
    return d


@pytest.fixture
def robot() -> FakeRobot:
    return FakeRobot()


@pytest.fixture
def events(robot: FakeRobot) -> EventLog:
    return EventLog(None, robot.clock.now)


@pytest.fixture
def safety() -> SafetyConfig:
    # a generous wall-time watchdog: the fakes run much faster than real time anyway
    return SafetyConfig(watchdog_timeout_s=2.0)


@pytest.fixture
def controller(robot: FakeRobot, safety: SafetyConfig, events: EventLog) -> TorchController:
    with TorchController(robot, safety, events) as c:
        yield c
