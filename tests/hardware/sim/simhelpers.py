"""Helpers of the simulator tests."""

from __future__ import annotations

from flamectl.hardware.interfaces import Robot


def light(robot: Robot, tries: int = 4) -> None:
    """Open the gas and spark until lit (test helper; product code goes through the controller)."""
    robot.torch.open_gas()
    for _ in range(tries):
        robot.torch.set_igniter(True)
        robot.clock.sleep(0.8)
        robot.torch.set_igniter(False)
        if robot.sim.truth.flame_lit:
            return
    raise AssertionError("the simulated torch did not light")
