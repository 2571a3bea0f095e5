"""The simulated Spot's walk timing (mission clock): a short step or a walk of known length takes
what the speed and acceleration limits allow plus a stop, not an exponential crawl onto the goal."""

from __future__ import annotations

import numpy as np
import pytest

from flamectl.config import Config
from flamectl.config.loader import load_config
from flamectl.hardware.interfaces import Pose2D
from flamectl.hardware.registry import open_robot

# the simulated body's limits (hardware/sim/base.py ACCEL_MPS2, YAW_ACCEL_RAD_S2, MAX_YAW_RATE_RAD_S)
ACCEL_MPS2, YAW_ACCEL_RAD_S2, MAX_YAW_RATE_RAD_S = 0.8, 2.0, 0.8


def _profile_s(d: float, vmax: float, a: float) -> float:
    """The time-optimal rest-to-rest time over ``d`` under ``vmax`` and ``a``."""
    if d <= vmax * vmax / a:
        return 2.0 * float(np.sqrt(d / a))
    return d / vmax + vmax / a


@pytest.mark.parametrize(
    ("dx", "dy", "dyaw"),
    [(0.16, 0.0, 0.0), (0.0, 0.19, 0.0), (0.6, 0.0, 0.0), (2.0, 0.5, 0.4), (0.1, 0.05, 0.73)],
)
def test_walk_takes_the_profile_time(dx: float, dy: float, dyaw: float) -> None:
    config: Config = load_config(None)
    robot = open_robot(config, seed=3)
    try:
        robot.base.stand()
        t0 = robot.clock.now()
        robot.base.walk_to(Pose2D(dx, dy, dyaw))
        took = robot.clock.now() - t0
        p = robot.base.pose()
    finally:
        robot.close()
    vmax = config.base.max_speed_mps
    lin = _profile_s(float(np.hypot(dx, dy)), vmax, ACCEL_MPS2)
    ang = _profile_s(abs(dyaw), MAX_YAW_RATE_RAD_S, YAW_ACCEL_RAD_S2)
    ideal = max(lin, ang)
    assert took >= 0.9 * ideal  # never faster than the limits allow
    # within the profile time plus a few polls (0.05 s) of the walk's feedback loop
    assert took <= ideal + 0.4, (took, ideal)
    assert abs(p.x - dx) < 0.02 and abs(p.y - dy) < 0.02 and abs(p.yaw - dyaw) < np.radians(1.0)
