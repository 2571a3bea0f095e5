"""Issue 19 item 1: two signals 1–2 ms apart during a burn must not hang the process with the gas
open. The signal handler takes no lock and blocks on nothing; the gas-closing path (the watchdog
thread) never waits on a lock a signal handler can hold.

Two tests: a deterministic one that delivers a second signal at *every* line boundary of the first
handler's call tree (what a real second signal can do), and 200 seeded double-signal races against
forked burning processes (gas closed within 0.5 s, the process exits).
"""

from __future__ import annotations

import os
import select
import signal
import sys
import threading
import time
from typing import Any

import numpy as np
from safety_fakes import FakeRobot

from flamectl.config.schema import SafetyConfig
from flamectl.io.events import EventLog
from flamectl.mission.runner import RunSignals
from flamectl.safety.controller import TorchController
from flamectl.safety.signals import SignalGuard, TerminatedBySignal, install_signal_handlers

LIMIT_S = 0.5
RACES = 200


def test_a_second_signal_at_any_line_of_the_first_handler_cannot_hang() -> None:
    robot = FakeRobot()
    events = EventLog(None, robot.clock.now)
    with TorchController(robot, SafetyConfig(watchdog_timeout_s=2.0), events) as c:
        c.arm(robot.arm.T)
        c.start_ignition()
        assert robot.ftorch.gas
        guard = SignalGuard(c, ())  # handlers not installed: called directly below
        nested: set[tuple[Any, int]] = set()
        done = threading.Event()
        state = {"depth": 0, "nested_calls": 0}

        def tracer(frame, event, arg):
            if event == "line" and state["depth"] == 0:
                key = (frame.f_code, frame.f_lineno)
                if key not in nested:
                    nested.add(key)
                    state["depth"] += 1
                    state["nested_calls"] += 1
                    try:
                        guard._handler(signal.SIGINT, None)  # the second signal, here
                    except TerminatedBySignal:
                        pass
                    finally:
                        state["depth"] -= 1
            return tracer

        def first_signal() -> None:
            sys.settrace(tracer)
            try:
                guard._handler(signal.SIGTERM, None)
            except TerminatedBySignal:
                pass
            finally:
                sys.settrace(None)
                done.set()

        t0 = time.monotonic()
        worker = threading.Thread(target=first_signal, daemon=True)
        worker.start()
        assert done.wait(3.0), "the signal handler hung when a second signal re-entered it"
        assert state["nested_calls"] >= 2
        # the watchdog thread closed the gas at once
        while robot.ftorch.gas and time.monotonic() - t0 < 2.0:
            time.sleep(0.005)
        assert not robot.ftorch.gas
        assert time.monotonic() - t0 <= LIMIT_S


def _child(wfd: int, seed: int) -> None:
    """A burning process: reports when the gas opened and when (monotonic) it closed."""
    robot = FakeRobot()
    ft = robot.ftorch
    orig_close = ft.close_gas
    reported = []

    def close_gas() -> None:
        was = ft.gas
        orig_close()
        if was and not ft.gas and not reported:
            reported.append(1)
            os.write(wfd, f"closed {time.monotonic()}\n".encode())

    ft.close_gas = close_gas  # type: ignore[method-assign]
    rng = np.random.default_rng(seed)
    # a loaded host: another Python thread competes for the GIL and the interpreter switches
    # threads often, so a handler's few bytecodes can be spread over many switches (a wider window
    # for the second signal), as with the simulator's render threads
    sys.setswitchinterval(1e-5)
    threading.Thread(target=_busy, daemon=True).start()

    def work(frames: object) -> None:
        time.sleep(0.002)  # interruptible, like a camera wait
        np.sort(rng.random(20_000))  # C code between bytecodes, like a render

    safety = SafetyConfig(watchdog_timeout_s=2.0, max_burn_s=60.0)
    events = EventLog(None, robot.clock.now)
    # as `flamectl run-trial` does: run-level handlers around the controller's own
    with RunSignals():
        with TorchController(robot, safety, events) as c, install_signal_handlers(c):
            c.arm(robot.arm.T)
            c.ignite()
            os.write(wfd, f"open {time.monotonic()}\n".encode())
            c.burn(50.0, on_frames=work)
        os.write(wfd, b"burn completed without the signal\n")


def _busy() -> None:
    x = 0
    while True:
        x = (x + 1) % 1000


def _read_line(fd: int, timeout_s: float, buf: list[bytes]) -> str | None:
    end = time.monotonic() + timeout_s
    while b"\n" not in b"".join(buf):
        left = end - time.monotonic()
        if left <= 0:
            return None
        r, _, _ = select.select([fd], [], [], left)
        if r:
            chunk = os.read(fd, 256)
            if not chunk:
                return None
            buf.append(chunk)
    data = b"".join(buf)
    line, _, rest = data.partition(b"\n")
    buf[:] = [rest]
    return line.decode()


def _wait_exit(pid: int, timeout_s: float) -> int | None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        time.sleep(0.005)
    return None


def test_200_double_signal_races_during_a_burn() -> None:
    rng = np.random.default_rng(19)
    worst = 0.0
    for race in range(RACES):
        first = int(rng.choice([signal.SIGINT, signal.SIGTERM]))
        second = int(rng.choice([signal.SIGINT, signal.SIGTERM]))
        lead_s = float(rng.uniform(0.0, 0.05))
        gap_s = float(rng.uniform(0.001, 0.002))
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child
            os.close(r)
            try:
                _child(w, race)
            finally:
                os._exit(0)  # whatever unwound it (the signals): exit
        os.close(w)
        buf: list[bytes] = []
        code: int | None = None
        try:
            line = _read_line(r, 30.0, buf)
            assert line and line.startswith("open"), f"race {race}: child did not burn ({line})"
            time.sleep(lead_s)
            t_sig = time.monotonic()
            os.kill(pid, first)
            time.sleep(gap_s)
            os.kill(pid, second)
            line = _read_line(r, 3.0, buf)
            assert line and line.startswith("closed"), f"race {race}: the gas never closed"
            latency = float(line.split()[1]) - t_sig
            worst = max(worst, latency)
            assert latency <= LIMIT_S, f"race {race}: gas closed {latency:.3f} s after the signal"
            code = _wait_exit(pid, 5.0)
            assert code is not None, f"race {race}: the process did not exit"
            # 0: unwound by the first signal; -second: the second arrived after every handler
            # had been restored (the gas already closed, asserted above) and ended the process
            assert code in (0, -second), f"race {race}: exit {code}"
        finally:
            os.close(r)
            if code is None:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
    print(f"worst gas-close latency over {RACES} races: {worst * 1000:.1f} ms")
