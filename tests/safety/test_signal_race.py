"""Issue 19 item 1: two signals 1–2 ms apart during a burn must not hang the process with the gas
open. The signal handler takes no lock and blocks on nothing; the gas-closing path (the watchdog
thread) never waits on a lock a signal handler can hold.

Deterministic tests deliver a second signal at *every* line boundary of the first handler's call
tree, and of the main thread's unwinding after it (``burn``, the guard's, the controller's and the
run's exits: "race 96" of the last CI, where the run's handler, put back by the guard before the
controller's exit, raised before its ``close_gas`` and the process exited with the gas open), and a
first signal inside the controller's exit; then 200 seeded double-signal races against forked
burning processes (gas closed within 0.5 s, the process exits).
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
import pytest
from safety_fakes import FakeRobot

import flamectl
from flamectl.config.schema import SafetyConfig
from flamectl.io.events import EventLog
from flamectl.mission.runner import RunSignals
from flamectl.safety.controller import TorchController, TorchState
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


FIRST_WHERE = ("burn_loop", "after_ignite")


def _hold_off_the_watchdog(robot: FakeRobot) -> threading.Event:
    """The watchdog thread's gas close waits (up to 1 s: a descheduled thread) until the main
    thread has closed the open gas itself; the event says it has."""
    main_closed = threading.Event()
    ft = robot.ftorch
    orig_close = ft.close_gas

    def close_gas() -> None:
        main = threading.current_thread() is threading.main_thread()
        if not main:
            main_closed.wait(1.0)
        was_open = ft.gas
        orig_close()
        if main and was_open and not ft.gas:
            main_closed.set()

    ft.close_gas = close_gas  # type: ignore[method-assign]
    return main_closed


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_landing_in_the_controllers_exit_is_raised_after_the_gas_closed(
    signum: int,
) -> None:
    """The first signal at the first line of ``TorchController.__exit__`` (the gas still open, no
    signal before): deferred until the exit has closed the gas, then raised."""
    assert threading.current_thread() is threading.main_thread()
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    robot = FakeRobot()
    main_closed = _hold_off_the_watchdog(robot)
    events = EventLog(None, robot.clock.now)
    exit_fn = TorchController.__exit__
    exit_code = getattr(exit_fn, "__wrapped__", exit_fn).__code__  # its body, not a wrapper's
    landed: list[tuple[bool, object]] = []

    def in_exit(frame: Any, event: str, arg: object) -> Any:
        if event == "line" and not landed:
            handler = signal.getsignal(signum)
            landed.append((robot.ftorch.gas, handler))
            if callable(handler):
                handler(signum, frame)  # the signal, here
        return in_exit

    def tracer(frame: Any, event: str, arg: object) -> Any:
        return in_exit if event == "call" and frame.f_code is exit_code else None

    try:
        with (  # noqa: PT012
            pytest.raises(KeyboardInterrupt) as ei,
            TorchController(robot, SafetyConfig(watchdog_timeout_s=2.0), events) as c,
            install_signal_handlers(c),
        ):
            c.arm(robot.arm.T)
            c.ignite()
            sys.settrace(tracer)
        gas_open = robot.ftorch.gas  # at once: a process exits right here
    finally:
        sys.settrace(None)
        main_closed.set()
    assert landed and landed[0][0], "the signal did not land in __exit__ with the gas open"
    handler = landed[0][1]
    assert callable(handler), f"handler {handler} there: the process ends with the gas open"
    assert not gas_open
    assert isinstance(ei.value, TerminatedBySignal)
    assert ei.value.signum == signum
    assert c.state == TorchState.IDLE
    assert {s: signal.getsignal(s) for s in before} == before


def test_a_signal_between_burns_guarded_calls_closes_the_gas_before_burn_returns() -> None:
    """A signal in ``burn()``'s loop outside ``tick()`` and ``on_frames`` (its clock read): the
    main thread closes the gas before the exception leaves ``burn()`` — not only when the
    unwinding reaches the controller's exit, through the mission's own ``finally`` blocks (the
    watchdog thread is held off here)."""
    robot = FakeRobot()
    main_closed = _hold_off_the_watchdog(robot)
    events = EventLog(None, robot.clock.now)
    armed = [False]
    clock = robot.clock
    clock_now = clock.now

    def now() -> float:
        caller = sys._getframe(1)
        if armed[0] and caller.f_code is TorchController.burn.__code__:
            armed[0] = False
            handler = signal.getsignal(signal.SIGTERM)
            assert callable(handler)
            handler(signal.SIGTERM, caller)  # lands in burn(), between guarded calls
        return clock_now()

    clock.now = now  # type: ignore[method-assign]
    gas_after_burn: list[bool] = []
    try:
        with (  # noqa: PT012
            pytest.raises(TerminatedBySignal),
            TorchController(robot, SafetyConfig(watchdog_timeout_s=2.0), events) as c,
            install_signal_handlers(c),
        ):
            c.arm(robot.arm.T)
            try:
                c.burn(5.0, on_frames=lambda frames: armed.__setitem__(0, True))
            finally:
                gas_after_burn.append(robot.ftorch.gas)
    finally:
        main_closed.set()
    assert gas_after_burn == [False], "the gas was still open when the signal left burn()"


class _Cleanup:
    """One burn in this (the main) thread with the run's and the controller's real handlers; the
    first signal lands at ``where`` (a line of ``burn()`` between its guarded calls, or the
    mission's line after ``ignite()``), the second at the ``k``-th line traced after it (each
    line once per call site) — every line of the unwinding: ``burn``'s handlers,
    ``SignalGuard.__exit__``, ``TorchController.__exit__`` and what it calls,
    ``RunSignals.__exit__``, the ``with`` statement between them. The watchdog thread
    is held off (a descheduled thread) until this thread has closed the gas, so what is checked is
    the main thread's own close: the state a process is in when it exits (``os._exit``, the
    interpreter's exit) right after the ``with`` blocks let go."""

    def __init__(self, where: str, k: int | None) -> None:
        self.where, self.k = where, k
        self.robot = FakeRobot()
        self.sites: set[tuple[Any, ...]] = set()  # (line, call site) traced after the first signal
        self.second_at: str | None = None
        self.armed = False
        self.main_closed = _hold_off_the_watchdog(self.robot)
        clock = self.robot.clock
        clock_now = clock.now

        def now() -> float:
            caller = sys._getframe(1)
            if self.armed and caller.f_code is TorchController.burn.__code__:
                self.armed = False
                self._signal(signal.SIGTERM, caller)  # lands in burn(), between guarded calls
            return clock_now()

        clock.now = now  # type: ignore[method-assign]

    def _traced(self, frame: Any) -> bool:
        code = frame.f_code
        return code.co_filename.startswith(FLAMECTL_DIR) or code is self.mission.__code__

    def _tracer(self, frame: Any, event: str, arg: object) -> Any:
        if event == "line" and self.second_at is None and self._traced(frame):
            back = frame.f_back
            site = (frame.f_code, frame.f_lineno, back and back.f_code, back and back.f_lineno)
            if site in self.sites:
                return self._tracer  # a loop's later rounds: the same line, the same call site
            if len(self.sites) == self.k:
                self.second_at = f"{frame.f_code.co_qualname}:{frame.f_lineno}"
                handler = signal.getsignal(signal.SIGINT)
                assert callable(handler)
                handler(signal.SIGINT, frame)  # the second signal, here (may raise, here)
            self.sites.add(site)
        return self._tracer

    def _signal(self, signum: int, frame: Any) -> None:
        """The first signal: its installed handler, called at ``frame``; tracing from here."""
        sys.settrace(self._tracer)
        f = frame
        while f is not None:  # the frames already running are traced too
            f.f_trace = self._tracer
            f = f.f_back
        handler = signal.getsignal(signum)
        assert callable(handler)
        handler(signum, frame)

    def on_frames(self, frames: object) -> None:
        self.armed = True  # the next clock read of burn() gets the signal

    def mission(self) -> None:
        robot = self.robot
        events = EventLog(None, robot.clock.now)
        safety = SafetyConfig(watchdog_timeout_s=2.0, max_burn_s=60.0)
        with (
            RunSignals(),
            TorchController(robot, safety, events) as c,
            install_signal_handlers(c),
        ):
            self.controller = c
            c.arm(robot.arm.T)
            c.ignite()
            if self.where == "after_ignite":
                self._signal(signal.SIGTERM, sys._getframe())
            c.burn(50.0, on_frames=self.on_frames)

    def run(self) -> BaseException | None:
        try:
            self.mission()
        except BaseException as err:  # what unwound the mission
            return err
        finally:
            sys.settrace(None)
        return None


FLAMECTL_DIR = os.path.dirname(flamectl.__file__)


@pytest.mark.parametrize("where", FIRST_WHERE)
def test_a_second_signal_at_any_line_of_the_unwinding_cannot_leave_the_gas_open(
    where: str,
) -> None:
    """Issue 19, "race 96": a second signal in the main thread's cleanup (after the first
    signal's handler returned) must not skip the gas close, nor leave stale handlers."""
    assert threading.current_thread() is threading.main_thread()
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    dry = _Cleanup(where, None)
    assert isinstance(dry.run(), TerminatedBySignal)
    assert not dry.robot.ftorch.gas
    total = len(dry.sites)
    assert total >= 50, f"only {total} lines traced after the first signal"
    bad: list[str] = []
    for k in range(total):
        case = _Cleanup(where, k)
        err = case.run()
        gas_open = case.robot.ftorch.gas  # at once: a process exits right here
        handlers = {s: signal.getsignal(s) for s in before}
        c = case.controller
        problems = []
        if gas_open:
            problems.append("GAS OPEN")
        if not isinstance(err, KeyboardInterrupt):
            problems.append(f"unwound by {err!r}")
        if handlers != before:
            problems.append("handlers not restored")
        if c.state != TorchState.IDLE:
            problems.append(f"state {c.state}")
        if not c.watchdog.stopped:
            problems.append("watchdog not stopped")
        for s, h in before.items():  # whatever happened, the next case starts clean
            signal.signal(s, h)
        case.main_closed.set()
        c.watchdog.stop()
        if problems:
            bad.append(f"second signal at {case.second_at} (line {k}): {', '.join(problems)}")
    assert not bad, f"{len(bad)} of {total} lines:\n" + "\n".join(bad[:40])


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
            # a loaded host from here on, the race window (the signals come after "open"):
            # another Python thread competes for the GIL and the interpreter switches threads
            # often, so a handler's few bytecodes can be spread over many switches (a wider
            # window for the second signal), as with the simulator's render threads. (Not during
            # the set-up above: there it only made each race's start-up ~3x slower.)
            sys.setswitchinterval(1e-5)
            threading.Thread(target=_busy, daemon=True).start()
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


@pytest.mark.slow  # ~30 s: the file runs among the first (tests/conftest.py)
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
