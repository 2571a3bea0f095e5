"""Helpers of the simulator tests."""

from __future__ import annotations

from flamectl.hardware.interfaces import Robot

HEARTBEAT_STEP_S = 0.1
"""Simulated seconds between heartbeats while a test holds the gas open."""


def burn(robot: Robot, seconds: float) -> None:
    """Let simulated time pass with the gas open, refreshing the torch's dead-man as the
    controller's ticks would: the torch supervisor process closes the gas when no heartbeat comes
    for its wall-time unit timeout, and a loaded machine can take that long to simulate a second."""
    left = seconds
    while left > 1e-9:
        robot.torch.heartbeat()
        step = min(HEARTBEAT_STEP_S, left)
        robot.clock.sleep(step)
        left -= step
    robot.torch.heartbeat()


def light(robot: Robot, tries: int = 4) -> None:
    """Open the gas and spark until lit (test helper; product code goes through the controller)."""
    robot.torch.open_gas()
    for _ in range(tries):
        robot.torch.set_igniter(True)
        burn(robot, 0.8)
        robot.torch.set_igniter(False)
        if robot.sim.truth.flame_lit:
            return
    raise AssertionError("the simulated torch did not light")
