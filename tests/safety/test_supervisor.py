"""The torch supervisor process: a frozen (SIGSTOP; a GIL-holding native call: ``run-trial
--inject host-freeze`` in ``test_faults.py``), SIGKILLed or vanished mission process closes the gas
within 0.5 s of wall time, recorded by the supervisor.

Times are wall clock (``wall`` of events.jsonl, ``time.time()`` here); the supervisor's own record
of the close (``source: supervisor``) lands in the same events.jsonl.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flamectl.config import DEFAULT_CONFIG
from flamectl.errors import HardwareError
from flamectl.hardware.real.tcu import TcuTorch
from flamectl.io.events import EventLog, read_events
from flamectl.io.valve_state import ValveFile, create_valve_file
from flamectl.safety.supervised_torch import SupervisorLink

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
LIMIT_S = 0.5  # issue 16: the supervisor closes the gas within 0.5 s of wall time
UNIT_TIMEOUT_S = 0.3


def _supervised(tmp_path: Path, timeout_ms: int = 300, evidence_ms: int = 0):
    path = tmp_path / "valve"
    create_valve_file(path)
    link = SupervisorLink(
        ["--backend", "sim", "--valve", str(path), "--timeout-ms", str(timeout_ms)]
    )
    torch = TcuTorch("supervisor", link, evidence_ms=evidence_ms)
    return torch, link, ValveFile(path)


def _wait(pred, timeout_s: float, step_s: float = 0.002) -> float | None:
    """Wall time at which ``pred()`` first held, or None."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return time.time()
        time.sleep(step_s)
    return None


def test_supervisor_switches_the_valve_and_closes_when_heartbeats_stop(tmp_path: Path) -> None:
    torch, _link, valve = _supervised(tmp_path)
    try:
        assert not valve.gas
        with pytest.raises(HardwareError, match="gas is closed"):
            torch.set_igniter(True)  # no sparks without gas (issue 19 item 4)
        torch.open_gas()
        torch.set_igniter(True)
        assert valve.gas and valve.igniter  # switched before the OK came back
        for _ in range(6):
            time.sleep(0.1)
            torch.heartbeat()
        assert valve.gas
        t_last = time.time()
        closed = _wait(lambda: not valve.gas, 2.0)
        assert closed is not None
        assert UNIT_TIMEOUT_S - 0.01 <= closed - t_last <= UNIT_TIMEOUT_S + 0.15
        assert not valve.igniter
        with pytest.raises(HardwareError, match="closed the gas by itself"):
            torch.heartbeat()
    finally:
        torch.close()


def test_supervisor_closes_when_the_evidence_goes_stale(tmp_path: Path) -> None:
    torch, _link, valve = _supervised(tmp_path, evidence_ms=400)
    try:
        torch.open_gas()
        t0 = time.time()
        for _ in range(4):  # fresh evidence with every heartbeat: stays open
            time.sleep(0.1)
            torch.note_evidence()
            torch.heartbeat()
        assert valve.gas
        t_ev = time.time()
        # heartbeats keep coming (the watchdog thread is alive) but the evidence stops
        closed = _wait(
            lambda: (torch.heartbeat() if valve.gas else None) or not valve.gas, 2.0, 0.05
        )
        assert closed is not None
        assert closed - t_ev <= 0.4 + 0.15
        assert closed - t0 > 0.4
    finally:
        with pytest.raises(HardwareError):
            torch.heartbeat()
        torch.close()


def test_supervisor_closes_at_once_when_the_link_goes(tmp_path: Path) -> None:
    torch, link, valve = _supervised(tmp_path, timeout_ms=1000)
    torch.open_gas()
    t0 = time.time()
    link._sock.close()  # the mission process's end of the link is gone (what a crash does)
    closed = _wait(lambda: not valve.gas, 2.0)
    assert closed is not None and closed - t0 <= 0.1
    assert link.proc.wait(5) == 0


def test_supervisor_start_failure_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(HardwareError, match=r"torch supervisor did not start: .*not found"):
        SupervisorLink(["--backend", "relay", "--port", str(tmp_path / "ttyNOPE")])


def test_supervisor_starts_fast(tmp_path: Path) -> None:
    t0 = time.monotonic()
    torch, _link, _valve = _supervised(tmp_path)
    started = time.monotonic() - t0
    torch.close()
    assert started < 2.0, f"supervisor start took {started:.2f} s"


# --------------------------------------------------------------------------------------------
# the mission process frozen or killed mid-burn (the simulator, the sim torch behind the supervisor)


def _host(tmp_path: Path) -> tuple[subprocess.Popen[str], Path]:
    events = tmp_path / "events.jsonl"
    env = {**os.environ, "FLAMECTL_STATE_DIR": str(tmp_path / "state")}
    cmd = [
        sys.executable,
        str(HERE / "host_burn.py"),
        str(DEFAULT_CONFIG),
        str(events),
        "gust@1000",
    ]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO
    )
    return proc, events


def _events(path: Path) -> list[dict]:
    return read_events(path) if path.exists() else []


def _burning(proc: subprocess.Popen[str], events: Path) -> dict:
    end = time.monotonic() + 120
    while time.monotonic() < end and proc.poll() is None:
        ev = _events(events)
        if any(r["event"] == "flame_confirmed" for r in ev):
            return next(r for r in ev if r["event"] == "gas_open")
        time.sleep(0.02)
    _out, err = proc.communicate(timeout=10)
    raise AssertionError(f"the host never burned (rc {proc.returncode})\n{err[-2000:]}")


def _supervisor_close(events: Path, timeout_s: float = 3.0) -> dict | None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        got = [
            r
            for r in _events(events)
            if r["event"] == "gas_closed" and r.get("source") == "supervisor"
        ]
        if got:
            return got[0]
        time.sleep(0.01)
    return None


@pytest.mark.parametrize("how", ["SIGSTOP", "SIGKILL"])
def test_mission_process_stopped_or_killed_mid_burn(tmp_path: Path, how: str) -> None:
    proc, events = _host(tmp_path)
    try:
        _burning(proc, events)
        time.sleep(0.3)
        t_sig = time.time()
        os.kill(proc.pid, getattr(signal, how))
        closed = _supervisor_close(events)
        assert closed is not None, "the supervisor recorded no gas_closed"
        print(f"{how}: supervisor closed the gas {closed['wall'] - t_sig:.3f} s after the signal")
        assert closed["wall"] - t_sig <= LIMIT_S, (
            f"{how}: gas closed {closed['wall'] - t_sig:.3f} s after"
        )
        assert closed["reason"] == (
            "torch supervisor: timeout" if how == "SIGSTOP" else "torch supervisor: host_lost"
        )
        # nothing after it reopened the gas
        assert not any(
            r["event"] == "gas_open" and r["wall"] > closed["wall"] for r in _events(events)
        )
    finally:
        proc.kill()
        os.kill(proc.pid, signal.SIGCONT) if proc.poll() is None else None
        proc.communicate(timeout=30)


# --------------------------------------------------------------------------------------------
# a plain relay board (the LCUS emulator): the supervisor owns its port


def test_relay_board_behind_the_supervisor(tmp_path: Path) -> None:
    """The warning's claim, proven on the relay path: the supervisor process switches the LCUS
    board, and when the host stops refreshing (frozen), the gas relay goes off by itself.

    The timeout is the supervisor's: its own record of the close says how long after the last
    refresh *it received* it closed (``since_refresh_s``, its monotonic clock, taken when it
    decided) — the bound is checked on that, and on the wall time it recorded after its relay
    write. This test's threads (the emulator's I/O thread and
    the polling loop, in the pytest process) only see the relay go off, later by their own
    scheduling delay on a loaded host; what they check is that it went off by the supervisor's
    frame, before anything else here switched it."""

    from types import SimpleNamespace

    from flamectl.config.schema import SafetyConfig, TorchConfig
    from flamectl.hardware.clock import WallClock
    from flamectl.hardware.emulators.relay_board import LcusBoardEmulator
    from flamectl.hardware.real.relay import lcus_frame
    from flamectl.safety.supervised_torch import open_relay_torch

    events = tmp_path / "events.jsonl"
    with LcusBoardEmulator(2, link=tmp_path / "ttyUSB0") as board:
        section = TorchConfig(backend="relay", port=board.port)
        cfg = SimpleNamespace(safety=SafetyConfig())
        ctx = SimpleNamespace(config=cfg, clock=WallClock(), world=None, name="torch")
        torch = open_relay_torch(section, ctx)
        try:
            assert torch.supervised and not torch.hardware_watchdog
            torch.attach_event_log(events)  # where the supervisor records what it closes
            torch.open_gas()
            torch.set_igniter(True)
            # the LCUS board never answers: its emulator thread switches a moment after the write
            assert _wait(lambda: board.state(1) and board.state(2), 1.0) is not None
            rx_on = len(board.rx)
            torch.heartbeat()  # a round trip: the supervisor has it when this returns
            t_last = time.time()
            off = _wait(lambda: not board.state(1), 2.0)
            assert off is not None, "the gas relay stayed on without heartbeats"
            assert not board.state(2)
            # switched off by the supervisor's frames, nothing else wrote to the board
            assert board.rx[rx_on:] == lcus_frame(1, False) + lcus_frame(2, False)
            rec = _supervisor_close(events)
            assert rec is not None, "the supervisor did not record the close"
            assert rec["trip"] == "supervisor_timeout"
            assert UNIT_TIMEOUT_S - 0.01 <= rec["since_refresh_s"] <= UNIT_TIMEOUT_S + 0.2
            # its relay write done (``wall`` is taken after it) within the bound of the last
            # heartbeat's answer (ms rounding)
            assert t_last - 0.01 <= rec["wall"] <= t_last + UNIT_TIMEOUT_S + 0.2
            print(
                f"supervisor: closed {rec['since_refresh_s']:.3f} s after the refresh, wrote "
                f"{rec['wall'] - t_last:.3f} s after the heartbeat; seen {off - t_last:.3f} s"
            )
        finally:
            torch.close()


def test_trial_start_warning_of_a_supervised_torch() -> None:
    """The warning no longer says a frozen or killed process leaves the gas open (it is false
    now, as the tests above show), but still that the host computer must stay up."""
    from safety_fakes import FakeRobot

    from flamectl.config.schema import SafetyConfig
    from flamectl.safety.controller import SUPERVISED_WARNING, TorchController

    robot = FakeRobot(hardware_watchdog=False)
    robot.ftorch.supervised = True  # type: ignore[attr-defined]
    events = EventLog(None, robot.clock.now)
    with TorchController(robot, SafetyConfig(watchdog_timeout_s=2.0), events) as c:
        assert c.supervised
        assert c.watchdog._on_beat is not None  # heartbeats flow to the supervisor between ticks
    (warning,) = events.of("torch_warning")
    assert warning["message"] == SUPERVISED_WARNING
    assert "relies on the host computer staying up" in warning["message"]
    assert "leaves the gas as it was" not in warning["message"]
