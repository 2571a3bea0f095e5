"""The torch controller on pure fakes: ignition, supervision, interlocks, lockout, watchdog."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest
from safety_fakes import FakeRobot, flaming_pose

from flamectl.config.schema import SafetyConfig
from flamectl.errors import LockoutError, SafetyError
from flamectl.io.events import EventLog
from flamectl.safety.controller import (
    GAS_STATES,
    TerminatedBySignal,
    TorchController,
    TorchState,
    install_signal_handlers,
)
from flamectl.safety.lockout import LockoutStore


def _burning(c: TorchController, robot: FakeRobot) -> None:
    c.arm(robot.arm.T)
    c.ignite()
    assert c.state == TorchState.BURNING
    assert robot.ftorch.gas


def _ticks(c: TorchController, n: int) -> None:
    for _ in range(n):
        c.tick()


def _closed_after(events: EventLog, t0: float) -> float:
    closed = [r for r in events.of("gas_closed") if r["t"] >= t0 - 1e-6]
    assert closed, "gas_closed not logged"
    return closed[0]["t"] - t0


def test_normal_burn(controller: TorchController, robot: FakeRobot, events: EventLog) -> None:
    controller.arm(robot.arm.T)
    seen: list[dict] = []
    res = controller.burn(3.0, on_frames=seen.append)
    assert res.completed
    assert res.burn_s >= 3.0
    assert controller.state == TorchState.IDLE
    assert not robot.ftorch.gas
    assert not robot.ftorch.igniter
    assert len(seen) > 20
    assert set(seen[0]) == {"cam0", "cam1"}
    names = [r["event"] for r in events.records]
    for n in ("gas_open", "flame_confirmed", "gas_closed"):
        assert n in names
    assert names.index("gas_open") < names.index("flame_confirmed") < names.index("gas_closed")
    assert robot.ftorch.calls.count("open_gas") == 1
    assert robot.ftorch.heartbeats > 20


def test_flame_out_closes_within_half_a_second(
    controller: TorchController, robot: FakeRobot, events: EventLog
) -> None:
    _burning(controller, robot)
    controller.tick()
    t_fault = robot.clock.now() + 0.01
    robot.clock.sleep(0.01)
    robot.world.flame_out = True
    with pytest.raises(SafetyError, match="flame_lost"):
        _ticks(controller, 20)
    assert not robot.ftorch.gas
    assert _closed_after(events, t_fault) <= 0.5
    assert events.of("gas_closed")[-1]["trip"] == "flame_lost"
    assert controller.state == TorchState.IDLE


@pytest.mark.parametrize("cam", ["cam0", "cam1"])
def test_thermal_dropout_closes_within_half_a_second(
    controller: TorchController, robot: FakeRobot, events: EventLog, cam: str
) -> None:
    _burning(controller, robot)
    controller.tick()
    t_fault = robot.clock.now()
    robot.thermal[cam].dropout = True
    with pytest.raises(SafetyError, match="thermal_frames_lost"):
        _ticks(controller, 20)
    assert not robot.ftorch.gas
    assert _closed_after(events, t_fault) <= 0.5


def test_frozen_stream_is_lost_supervision(
    controller: TorchController, robot: FakeRobot, events: EventLog
) -> None:
    _burning(controller, robot)
    t_fault = robot.clock.now()
    robot.thermal["cam1"].freeze = True  # same seq again and again
    with pytest.raises(SafetyError, match="thermal_frames_lost"):
        _ticks(controller, 20)
    assert _closed_after(events, t_fault) <= 0.5


def test_ffc_stall_closes_at_once(
    controller: TorchController, robot: FakeRobot, events: EventLog
) -> None:
    _burning(controller, robot)
    t_fault = robot.clock.now()
    robot.thermal["cam0"].run_ffc()
    with pytest.raises(SafetyError, match="ffc_stall"):
        controller.tick()
    assert _closed_after(events, t_fault) <= 0.2


def test_announced_ffc_is_run_before_arming(
    controller: TorchController, robot: FakeRobot, events: EventLog
) -> None:
    robot.thermal["cam1"].ffc_imminent = True
    controller.arm(robot.arm.T)
    assert robot.thermal["cam1"].ffc_runs == 1
    assert controller.state == TorchState.ARMED
    assert any(r["action"] == "done" for r in events.of("ffc"))
    controller.burn(1.0)


def test_announced_ffc_during_a_long_burn_ends_it_early(
    controller: TorchController, robot: FakeRobot
) -> None:
    _burning(controller, robot)
    robot.thermal["cam0"].ffc_imminent = True
    res = controller.burn(5.0)
    assert not res.completed
    assert "FFC" in res.reason
    assert not robot.ftorch.gas


@pytest.mark.parametrize(
    ("fault", "name"),
    [
        (lambda r: setattr(r.base, "estop", True), "estop"),
        (lambda r: setattr(r.base, "keepalive_age", 3.0), "estop_keepalive"),
        (lambda r: setattr(r.base, "lease_ok", False), "lease"),
        (lambda r: setattr(r.base, "moving", True), "base_moving"),
        (lambda r: setattr(r.base, "unreachable", True), "base_unreachable"),
        (lambda r: setattr(r.arm, "fault", True), "arm_pose"),
        (lambda r: r.world.person.__setitem__("cam0", True), "person"),
        (lambda r: r.world.person.__setitem__("cam1", True), "person"),
        (lambda r: r.ftorch.unplug(), "torch_unreachable"),
    ],
)
def test_interlock_trips_while_burning(
    controller: TorchController, robot: FakeRobot, events: EventLog, fault, name: str
) -> None:
    _burning(controller, robot)
    controller.tick()
    t_fault = robot.clock.now()
    fault(robot)
    with pytest.raises(SafetyError, match=name):
        _ticks(controller, 10)
    if name != "torch_unreachable":
        assert not robot.ftorch.gas
    assert robot.ftorch.calls[-2:] in (
        ["close_gas", "igniter_off"],
        ["close_gas", "close_gas"],
    ) or ("close_gas" in robot.ftorch.calls)
    assert _closed_after(events, t_fault) <= 0.5
    assert events.of("interlock")[-1]["name"] == name
    assert controller.state == TorchState.IDLE


def test_arm_pose_drift_trips(controller: TorchController, robot: FakeRobot) -> None:
    _burning(controller, robot)
    robot.arm.offset = np.eye(4)
    robot.arm.offset[0, 3] = 0.05
    with pytest.raises(SafetyError, match="arm_pose"):
        controller.tick()


@pytest.mark.parametrize(
    ("setup", "name"),
    [
        (lambda r: setattr(r.base, "estop", True), "estop"),
        (lambda r: r.world.person.__setitem__("cam1", True), "person"),
        (lambda r: setattr(r.arm, "T", flaming_pose(down_deg=-5.0)), "nozzle_horizon"),
        (lambda r: setattr(r.arm, "T", flaming_pose(down_deg=5.0)), "nozzle_horizon"),
        (lambda r: setattr(r.thermal["cam0"], "dropout", True), "thermal_frames_lost"),
    ],
)
def test_arm_refused(
    controller: TorchController, robot: FakeRobot, events: EventLog, setup, name: str
) -> None:
    setup(robot)
    with pytest.raises(SafetyError, match=name):
        controller.arm(robot.arm.T)
    assert controller.state == TorchState.IDLE
    assert "open_gas" not in robot.ftorch.calls
    assert events.of("interlock")[-1]["name"] == name


def test_arm_refused_when_not_at_commanded_pose(
    controller: TorchController, robot: FakeRobot
) -> None:
    with pytest.raises(SafetyError, match="arm_pose"):
        controller.arm(flaming_pose(x=0.45))


def test_keep_out_refuses_pointing_at_the_robot(
    controller: TorchController, robot: FakeRobot
) -> None:
    # flange above the body, nozzle pointing straight down at it
    T = flaming_pose(down_deg=90.0, x=0.0, z=0.35)
    robot.arm.T = T
    with pytest.raises(SafetyError, match="keep_out"):
        controller.arm(T)
    # pointing backwards and down, at the gas tank / hind legs
    a = np.radians(40)
    T2 = np.eye(4)
    xe = np.array([-np.cos(a), 0, -np.sin(a)])
    T2[:3, 0], T2[:3, 1], T2[:3, 2] = xe, [0, -1, 0], np.cross(xe, [0, -1, 0])
    T2[:3, 3] = [0.0, 0.0, 0.45]
    robot.arm.T = T2
    with pytest.raises(SafetyError, match="keep_out"):
        controller.arm(T2)


def test_failed_ignition_then_lockout_persisted_and_reset(
    robot: FakeRobot, safety: SafetyConfig, events: EventLog
) -> None:
    robot.world.ignites = False
    with TorchController(robot, safety, events) as c:
        c.arm(robot.arm.T)
        t0 = robot.clock.now()
        with pytest.raises(SafetyError, match="ignition failed") as ei:
            c.ignite()
        assert not isinstance(ei.value, LockoutError)
        # gas closed within the ignition safety time (+ one frame)
        assert events.of("gas_closed")[-1]["t"] - t0 <= safety.ignition_safety_time_s + 0.25
        assert not robot.ftorch.gas
        assert c.state == TorchState.IDLE
        c.arm(robot.arm.T)
        t_fail = robot.clock.now()
        with pytest.raises(LockoutError):
            c.ignite()
        # purge time respected before the second trial
        assert (
            events.of("gas_open")[-1]["t"] - events.of("gas_closed")[0]["t"]
            >= safety.purge_s - 1e-5
        )
        assert robot.clock.now() > t_fail
        assert c.state == TorchState.LOCKOUT
        assert events.of("lockout")
        with pytest.raises(LockoutError):
            c.arm(robot.arm.T)
    # persisted: a new controller (a new program run) is locked out too
    robot.world.ignites = True
    with TorchController(robot, safety, events) as c2:
        assert c2.state == TorchState.LOCKOUT
        with pytest.raises(LockoutError, match="flamectl torch reset"):
            c2.arm(robot.arm.T)
    LockoutStore().reset(by="test")
    with TorchController(robot, safety, events) as c3:
        c3.arm(robot.arm.T)
        c3.burn(1.0)
    assert robot.ftorch.calls.count("open_gas") == 3


def test_failure_counter_survives_a_restart(
    robot: FakeRobot, safety: SafetyConfig, events: EventLog
) -> None:
    robot.world.ignites = False
    with TorchController(robot, safety, events) as c, pytest.raises(SafetyError):  # noqa: PT012
        c.arm(robot.arm.T)
        c.ignite()
    with TorchController(robot, safety, events) as c, pytest.raises(LockoutError):  # noqa: PT012
        c.arm(robot.arm.T)
        c.ignite()


def test_success_resets_the_failure_counter(
    robot: FakeRobot, safety: SafetyConfig, events: EventLog
) -> None:
    with TorchController(robot, safety, events) as c:
        robot.world.ignites = False
        c.arm(robot.arm.T)
        with pytest.raises(SafetyError):
            c.ignite()
        robot.world.ignites = True
        c.arm(robot.arm.T)
        c.burn(0.5)
        robot.world.ignites = False
        c.arm(robot.arm.T)
        with pytest.raises(SafetyError) as ei:
            c.ignite()
        assert not isinstance(ei.value, LockoutError)


def test_flame_sensor_is_preferred(
    controller: TorchController, robot: FakeRobot, events: EventLog
) -> None:
    robot.ftorch.sensor = True
    _burning(controller, robot)
    assert events.of("flame_confirmed")[-1]["source"] == "sensor"
    robot.world.flame_out = True
    with pytest.raises(SafetyError, match="flame_lost"):
        _ticks(controller, 5)


def test_max_burn_time(robot: FakeRobot, events: EventLog) -> None:
    safety = SafetyConfig(max_burn_s=1.0, watchdog_timeout_s=2.0)
    with TorchController(robot, safety, events) as c:
        with pytest.raises(SafetyError, match="max_burn_s"):
            c.burn(2.0)
        _burning(c, robot)
        with pytest.raises(SafetyError, match="max_burn_time"):
            _ticks(c, 30)
        assert not robot.ftorch.gas


def test_exception_in_on_frames_closes_the_gas_first(
    controller: TorchController, robot: FakeRobot
) -> None:
    controller.arm(robot.arm.T)

    def boom(frames: dict) -> None:
        if controller.state == TorchState.BURNING:
            raise RuntimeError("fit crashed")

    with pytest.raises(RuntimeError, match="fit crashed"):
        controller.burn(2.0, on_frames=boom)
    assert not robot.ftorch.gas
    assert controller.state == TorchState.IDLE


def test_context_exit_closes_the_gas(
    robot: FakeRobot, safety: SafetyConfig, events: EventLog
) -> None:
    with pytest.raises(ZeroDivisionError), TorchController(robot, safety, events) as c:  # noqa: PT012
        _burning(c, robot)
        _ = 1 / 0
    assert not robot.ftorch.gas
    assert events.of("gas_closed")[-1]["reason"].startswith("ZeroDivisionError")


def test_watchdog_closes_the_gas_when_the_loop_stalls(robot: FakeRobot, events: EventLog) -> None:
    safety = SafetyConfig(watchdog_timeout_s=0.2, watchdog_period_s=0.02)
    with TorchController(robot, safety, events, watchdog_timeout_s=0.2) as c:
        _burning(c, robot)
        t0 = time.monotonic()
        while robot.ftorch.gas and time.monotonic() - t0 < 2.0:
            time.sleep(0.01)  # the loop "hangs": no ticks
        stalled = time.monotonic() - t0
        assert not robot.ftorch.gas
        assert stalled <= 0.2 + 0.1
        # the watchdog thread closes the gas first, then logs: give the log line a moment
        t1 = time.monotonic()
        while not events.of("watchdog_trip") and time.monotonic() - t1 < 1.0:
            time.sleep(0.01)
        assert events.of("watchdog_trip")
        with pytest.raises(SafetyError, match="watchdog"):
            c.tick()
        assert c.state == TorchState.IDLE


def test_gas_closed_by_another_thread_during_the_confirming_tick_reports_its_trip(
    controller: TorchController, robot: FakeRobot, events: EventLog
) -> None:
    """A heartbeat failure closes the gas (from the watchdog's thread) after a tick has checked
    the state but before it confirms the flame: the tick raises that trip, with the gas closed,
    not a state-machine error that hides why the torch stopped (seen in a starved plot run)."""
    controller.arm(robot.arm.T)
    real = controller.supervisor.confirmed

    def confirmed_as_the_heartbeat_fails(ev, now):  # type: ignore[no-untyped-def]
        ok = real(ev, now)
        if ok:
            controller.close_gas_now("heartbeat failed: test")
        return ok

    controller.supervisor.confirmed = confirmed_as_the_heartbeat_fails  # type: ignore[method-assign]
    with pytest.raises(SafetyError) as err:
        controller.burn(3.0)
    assert "heartbeat failed: test" in str(err.value)
    assert "not allowed in state" not in str(err.value)
    assert not robot.ftorch.gas
    assert controller.state == TorchState.IDLE
    assert not events.of("flame_confirmed")


def test_watchdog_heartbeats_a_hardware_unit(robot: FakeRobot, events: EventLog) -> None:
    safety = SafetyConfig(watchdog_timeout_s=0.5, watchdog_period_s=0.02)
    with TorchController(robot, safety, events, watchdog_timeout_s=0.5) as c:
        _burning(c, robot)
        n = robot.ftorch.heartbeats
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.6:
            c.watchdog.kick()
            time.sleep(0.01)
        assert robot.ftorch.heartbeats >= n + 4  # ~every heartbeat_period_s (0.1 s)
        c.shutdown("done")


def test_no_hardware_watchdog_warns(safety: SafetyConfig) -> None:
    robot = FakeRobot(hardware_watchdog=False)
    events = EventLog(None, robot.clock.now)
    with TorchController(robot, safety, events):
        pass
    assert "software watchdog" in events.of("torch_warning")[0]["message"]


def test_sigterm_closes_the_gas_then_unwinds(
    robot: FakeRobot, safety: SafetyConfig, events: EventLog
) -> None:
    prev = signal.getsignal(signal.SIGTERM)
    with (  # noqa: PT012
        pytest.raises(TerminatedBySignal) as ei,
        TorchController(robot, safety, events) as c,
        install_signal_handlers(c),
    ):
        _burning(c, robot)
        threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGTERM)).start()
        while True:
            c.tick()
            time.sleep(0.005)
    assert ei.value.signum == signal.SIGTERM
    assert not robot.ftorch.gas
    assert signal.getsignal(signal.SIGTERM) is prev
    assert c.state == TorchState.IDLE


def test_stuck_valve_locks_out(
    controller: TorchController, robot: FakeRobot, events: EventLog
) -> None:
    _burning(controller, robot)
    robot.ftorch.stuck_open = True
    controller.shutdown("done")
    assert controller.state == TorchState.LOCKOUT
    assert "did not close" in events.of("lockout")[-1]["reason"]


def test_tick_refused_outside_gas_states(controller: TorchController) -> None:
    with pytest.raises(SafetyError, match="not burning"):
        controller.tick()
    with pytest.raises(SafetyError, match="arm first"):
        controller.ignite()
    assert controller.state not in GAS_STATES
