"""Closing a robot whose devices are gone (issue 20), against fake devices: every failing device is
collected (not just the first), one line each, a ``close_failed`` event, the traceback only in the
debug log; for the torch, whether the gas is known closed and by what."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flamectl.errors import HardwareError
from flamectl.hardware.interfaces import CloseFailure, DeviceCloseError, Robot
from flamectl.io.events import EventLog
from flamectl.mission.closing import close_robot, gas_status


class Dev:
    def __init__(self, fail: str | None = None, gas_readback: bool | None = None) -> None:
        self.fail, self.gas_readback, self.closed = fail, gas_readback, False
        self.hardware_watchdog = False

    def _maybe_fail(self) -> None:
        if self.fail:
            raise HardwareError(self.fail)

    def close_gas(self) -> None:
        self._maybe_fail()

    def gas_is_open(self) -> bool:
        if self.gas_readback is None:
            raise HardwareError("no answer")
        return self.gas_readback

    def stop(self) -> None:
        self._maybe_fail()

    def close(self) -> None:
        self.closed = True
        self._maybe_fail()


def robot(**fail: str) -> Robot:
    return Robot(
        clock=None,  # type: ignore[arg-type]
        base=Dev(fail.get("base")),  # type: ignore[arg-type]
        arm=Dev(fail.get("arm")),  # type: ignore[arg-type]
        torch=Dev(fail.get("torch")),  # type: ignore[arg-type]
        thermal={"cam0": Dev(fail.get("cam0"))},  # type: ignore[dict-item]
        rgbd=None,
        extrinsics={"T": np.eye(4)},
    )


def test_robot_close_collects_every_failure_and_closes_the_rest() -> None:
    r = robot(torch="torch relay: board disconnected", arm="arm: fault\n(motors off)")
    with pytest.raises(DeviceCloseError) as info:
        r.close()
    got = [(f.device, f.step) for f in info.value.failures]
    assert got == [("torch", "close_gas"), ("arm", "stop"), ("torch", "close"), ("arm", "close")]
    assert info.value.failures[0].gas_open_readback is None  # the torch cannot be read either
    assert info.value.failures[1].reason == "arm: fault (motors off)"  # one line
    assert r.thermal["cam0"].closed and r.base.closed  # type: ignore[attr-defined]


def test_close_robot_one_line_per_device_event_and_debug_log(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    ev = EventLog(tmp_path / "events.jsonl", now=lambda: 3.0)
    ev.emit("gas_open", state="ignition_trial")
    ev.emit("gas_closed", reason="trip", confirmed=False, errors=["close_gas: x"])
    with caplog.at_level(logging.WARNING):
        recs = close_robot(robot(cam0="cam0: gone"), ev, tmp_path / "debug.log")
    assert recs == [{"device": "thermal cam0", "step": "close", "reason": "cam0: gone"}]
    (line,) = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert line == "could not close the thermal cam0 (close): cam0: gone"
    assert all(r.exc_info is None for r in caplog.records if r.levelno >= logging.WARNING)
    assert ev.of("close_failed")[0]["summary"] == line
    log = (tmp_path / "debug.log").read_text()
    assert "Traceback" in log and "HardwareError: cam0: gone" in log
    assert close_robot(robot(), ev, tmp_path / "debug.log") == []


def _failure(readback: bool | None) -> CloseFailure:
    return CloseFailure("torch", "close_gas", HardwareError("gone"), readback)


@pytest.mark.parametrize(
    ("readback", "events", "watchdog", "expect"),
    [
        (False, [], False, "gas known closed: the torch reads back closed"),
        (True, [], False, "gas reads back OPEN"),
        (None, [], False, "never opened this trial"),
        (
            None,
            [{"event": "gas_open", "t": 1.0}],
            False,
            "gas NOT known closed: opened at t = 1.000",
        ),
        (
            None,
            [{"event": "gas_open", "t": 1.0}, {"event": "gas_closed", "t": 2.5}],
            False,
            "gas known closed: by the torch controller at t = 2.500 s (acknowledged",
        ),
        (
            None,
            [
                {"event": "gas_open", "t": 1.0},
                {"event": "gas_closed", "t": 2.5, "confirmed": False},
            ],
            False,
            "not acknowledged; only the relay board's loss of power (normally-closed valve)",
        ),
        (
            None,
            [
                {"event": "gas_open", "t": 1.0},
                {"event": "gas_closed", "t": 2.5, "confirmed": False},
            ],
            True,
            "the control unit's dead-man timer closes it",
        ),
    ],
)
def test_gas_status_says_whether_and_by_what(
    readback: bool | None, events: list[dict[str, Any]], watchdog: bool, expect: str
) -> None:
    assert expect in gas_status(_failure(readback), events, watchdog)
