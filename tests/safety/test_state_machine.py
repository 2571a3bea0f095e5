"""The torch state machine, exhaustively: every state × every input (the table), every state × every
stimulus (the controller on fakes), and random sequences (hypothesis). The gas is never open outside
``ignition_trial`` / ``burning`` — checked after *every* call into the torch, not just at the end.
"""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import Callable

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from safety_fakes import FakeRobot

from flamectl.config.schema import SafetyConfig
from flamectl.errors import FlamectlError
from flamectl.io.events import EventLog
from flamectl.safety.controller import (
    GAS_STATES,
    TRANSITIONS,
    TorchController,
    TorchInput,
    TorchState,
    next_state,
)

S, In = TorchState, TorchInput

# The whole table, written out: None = the input is refused in that state.
_ = None
EXPECTED: dict[TorchState, dict[TorchInput, TorchState | None]] = {
    #                arm_ok    disarm   ignite            flame_confirmed  ignition_timeout  trip        max_burn    stop        closed  lockout    reset
    S.IDLE:           dict(zip(In, [S.ARMED, S.IDLE, _, _, _, S.IDLE, _, S.IDLE, _, S.LOCKOUT, _], strict=True)),
    S.ARMED:          dict(zip(In, [S.ARMED, S.IDLE, S.IGNITION_TRIAL, _, _, S.IDLE, _, S.IDLE, _, S.LOCKOUT, _], strict=True)),
    S.IGNITION_TRIAL: dict(zip(In, [_, _, _, S.BURNING, S.SHUTDOWN, S.SHUTDOWN, _, S.SHUTDOWN, _, S.LOCKOUT, _], strict=True)),
    S.BURNING:        dict(zip(In, [_, _, _, _, _, S.SHUTDOWN, S.SHUTDOWN, S.SHUTDOWN, _, S.LOCKOUT, _], strict=True)),
    S.SHUTDOWN:       dict(zip(In, [_, _, _, _, _, S.SHUTDOWN, _, S.SHUTDOWN, S.IDLE, S.LOCKOUT, _], strict=True)),
    S.LOCKOUT:        dict(zip(In, [_, _, _, _, _, S.LOCKOUT, _, S.LOCKOUT, _, S.LOCKOUT, S.IDLE], strict=True)),
}  # fmt: skip


def test_input_order_matches_the_table_header() -> None:
    assert [i.value for i in In] == [
        "arm_ok", "disarm", "ignite", "flame_confirmed", "ignition_timeout", "trip",
        "max_burn", "stop", "closed", "lockout", "reset",
    ]  # fmt: skip


@pytest.mark.parametrize(("state", "inp"), list(itertools.product(S, In)))
def test_transition_table(state: TorchState, inp: TorchInput) -> None:
    assert next_state(state, inp) == EXPECTED[state][inp]


def test_table_properties() -> None:
    for (s, i), new in TRANSITIONS.items():
        # the gas states are entered only by ignite (armed) and flame_confirmed (trial)
        if new in GAS_STATES:
            assert (s, i) in {(S.ARMED, In.IGNITE), (S.IGNITION_TRIAL, In.FLAME_CONFIRMED)}
        # lockout is left only by a manual reset
        if s == S.LOCKOUT and new != S.LOCKOUT:
            assert i == In.RESET
    for s in S:
        assert next_state(s, In.LOCKOUT) == S.LOCKOUT
        assert next_state(s, In.TRIP) not in GAS_STATES
        assert next_state(s, In.STOP) not in GAS_STATES
    # from every state but lockout, idle is reachable without a reset
    for s in S:
        if s != S.LOCKOUT:
            seen, todo = {s}, [s]
            while todo:
                x = todo.pop()
                for i in In:
                    y = next_state(x, i)
                    if y is not None and y not in seen and i != In.RESET:
                        seen.add(y)
                        todo.append(y)
            assert S.IDLE in seen


# -- the controller on fakes -----------------------------------------------------------------------


class Watched:
    """A controller on a fake robot whose torch checks the invariant after every call."""

    def __init__(self) -> None:
        self.robot = FakeRobot()
        self.events = EventLog(None, self.robot.clock.now)
        self.c = TorchController(
            self.robot, SafetyConfig(watchdog_timeout_s=2.0, purge_s=0.2), self.events
        )
        self.c.__enter__()
        self.violations: list[str] = []
        t = self.robot.ftorch
        for name in ("open_gas", "close_gas", "set_igniter", "heartbeat", "gas_is_open"):
            self._wrap(t, name)

    def _wrap(self, torch: object, name: str) -> None:
        fn = getattr(torch, name)

        def wrapped(*a: object) -> object:
            if name == "open_gas" and self.c.state not in GAS_STATES:
                self.violations.append(f"open_gas called in state {self.c.state}")
            try:
                return fn(*a)
            finally:
                self.check(f"after {name}")

        setattr(torch, name, wrapped)

    def check(self, where: str = "") -> None:
        if self.robot.ftorch.gas and self.c.state not in GAS_STATES:
            self.violations.append(f"gas open in state {self.c.state} {where}")

    def close(self) -> None:
        self.c.__exit__(None, None, None)
        self.check("after exit")
        assert not self.robot.ftorch.gas


def _boom(frames: dict) -> None:
    raise RuntimeError("boom")


STIMULI: dict[str, Callable[[Watched], object]] = {
    "arm": lambda w: w.c.arm(w.robot.arm.T),
    "disarm": lambda w: w.c.disarm(),
    "ignite": lambda w: w.c.ignite(),
    "start_ignition": lambda w: w.c.start_ignition(),
    "tick": lambda w: w.c.tick(),
    "burn": lambda w: w.c.burn(0.5),
    "shutdown": lambda w: w.c.shutdown("test"),
    "reset": lambda w: w.c.reset("test"),
    "no_ignition": lambda w: (setattr(w.robot.world, "ignites", False), w.c.ignite()),
    "flame_out": lambda w: (setattr(w.robot.world, "flame_out", True), w.c.tick(), w.c.tick()),
    "estop": lambda w: (setattr(w.robot.base, "estop", True), w.c.tick()),
    "person": lambda w: (w.robot.world.person.__setitem__("cam1", True), w.c.tick()),
    "dropout": lambda w: (setattr(w.robot.thermal["cam0"], "dropout", True), w.c.tick()),
    "ffc": lambda w: (w.robot.thermal["cam1"].run_ffc(), w.c.tick()),
    "arm_fault": lambda w: (setattr(w.robot.arm, "fault", True), w.c.tick()),
    "torch_unplugged": lambda w: (w.robot.ftorch.unplug(), w.c.tick()),
    "watchdog_trip": lambda w: w.c._watchdog_trip(1.0),
    "signal": lambda w: w.c.close_gas_now("signal"),
    "on_frames_raises": lambda w: w.c.burn(0.5, on_frames=_boom),
    "clear_faults": lambda w: _clear(w),
}


def _clear(w: Watched) -> None:
    r = w.robot
    r.world.ignites, r.world.flame_out, r.world.person = True, False, {}
    r.base.estop = False
    r.arm.fault = False
    r.ftorch.disconnected = False
    for cam in r.thermal.values():
        cam.dropout = False


def _into(w: Watched, state: TorchState) -> None:
    c, r = w.c, w.robot
    if state == S.ARMED:
        c.arm(r.arm.T)
    elif state == S.IGNITION_TRIAL:
        r.world.ignition_delay_s = 10.0  # stays in the trial until we tick
        c.arm(r.arm.T)
        c.start_ignition()
        r.world.ignition_delay_s = 0.3
    elif state == S.BURNING:
        c.arm(r.arm.T)
        c.ignite()
    elif state == S.SHUTDOWN:
        c._state = S.SHUTDOWN  # transient in practice: forced (gas closed) to test it too
    elif state == S.LOCKOUT:
        c._lockout("test")
    assert c.state == state


def _apply(w: Watched, name: str) -> None:
    with contextlib.suppress(FlamectlError, RuntimeError):
        STIMULI[name](w)
    w.check(f"after stimulus {name}")


@pytest.mark.parametrize(("state", "stimulus"), list(itertools.product(S, STIMULI)))
def test_every_state_times_every_stimulus(state: TorchState, stimulus: str) -> None:
    w = Watched()
    try:
        _into(w, state)
        w.check("after setup")
        _apply(w, stimulus)
        assert not w.violations, w.violations
        # whatever happened, it can always be brought back to a closed, consistent state
        w.c.shutdown("end")
        assert w.c.state in (S.IDLE, S.LOCKOUT)
        assert not w.robot.ftorch.gas
        # every gas_open has its gas_closed
        assert len(w.events.of("gas_open")) == len(w.events.of("gas_closed"))
    finally:
        w.close()
    assert not w.violations, w.violations


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.sampled_from(sorted(STIMULI)), min_size=1, max_size=14))
def test_random_sequences_never_leave_the_gas_open(seq: list[str]) -> None:
    w = Watched()
    try:
        for name in seq:
            _apply(w, name)
            assert not w.violations, (seq, w.violations)
        assert w.robot.ftorch.calls.count("open_gas") == len(w.events.of("gas_open"))
    finally:
        w.close()
    assert not w.violations, (seq, w.violations)


def test_only_the_controller_opens_the_gas() -> None:
    """No module but the controller (and torch backends delegating to their base) calls open_gas."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "flamectl"
    calls = []
    for path in root.rglob("*.py"):
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            code = line.split("#", 1)[0]
            if (
                re.search(r"\.open_gas\(\)", code)
                and "super().open_gas()" not in code
                and "``" not in code
            ):
                calls.append(f"{path.relative_to(root)}:{n}")
    assert len(calls) == 1, calls
    assert calls[0].startswith("safety/controller.py:"), calls
