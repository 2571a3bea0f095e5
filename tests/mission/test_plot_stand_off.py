"""The approach's stand-off pose when every bearing is blocked at the sweet spot
(:func:`flamectl.mission.approach.stand_off`): seed 0 strong wind's w03 on main failed
``PlanningError: every approach to the weed at (1.33, -0.40) is blocked by plants`` — the strong
wind's low flaming height shortened the sweet spot to 0.44 m and the feet stood among the plants
on every side; 5 cm farther a bearing is free."""

from __future__ import annotations

import numpy as np
import pytest

from flamectl.hardware.interfaces import Pose2D
from flamectl.mission.approach import REACH_FALLBACK_M, stand_off
from flamectl.mission.plan_base import BodyShape, PlanningError, Plant, plan_base

ARM_XY = np.array([0.15, 0.0])
AIM = np.array([1.33, -0.40])  # the nozzle target, upwind of the weed
FROM = Pose2D(1.25, 0.15, 0.0, "odom")  # where the stop's parking burn left the base
REACH = 0.4375  # the sweet spot at the strong wind's flaming height (0.26 m)
# the survey map's plants within 1 m of w03 (seed 0 strong, main's run; the weed itself
# included, 11.5 cm from the nozzle target): odom x, y, canopy radius, top (m)
PLANTS = [
    Plant((0.8990, -0.6890), 0.0502, 0.0553),  # w00
    Plant((0.9306, 0.0221), 0.0630, 0.0550),  # w01
    Plant((1.0112, -0.4128), 0.0792, 0.0504),  # w02
    Plant((1.3325, -0.2856), 0.0801, 0.0927),  # w03
    Plant((1.3860, -0.7477), 0.0495, 0.0623),  # w04
    Plant((1.7590, 0.1791), 0.0630, 0.1115),  # w05
    Plant((1.2201, -0.7500), 0.1165, 0.2616),  # c03
    Plant((1.6138, -0.7348), 0.1106, 0.1813),  # c05
    Plant((2.0340, -0.8063), 0.0311, 0.1741),  # c06
]


def test_a_blocked_sweet_spot_stands_off_a_little_farther() -> None:
    plants = PLANTS
    with pytest.raises(PlanningError):
        plan_base(AIM, FROM, plants, arm_xy=ARM_XY, reach_m=REACH, body=BodyShape())
    goal = stand_off(AIM, FROM, plants, ARM_XY, REACH)
    fwd, side = goal.weed_in_arm
    assert abs(side) < 1e-6
    assert min(abs(fwd - (REACH + d)) for d in REACH_FALLBACK_M) < 1e-6
    assert not any(
        BodyShape().covers(goal.pose, np.asarray(p.xy), p.radius_m, p.height_m) for p in plants
    )


def test_a_free_sweet_spot_is_kept() -> None:
    goal = stand_off(AIM, FROM, [], ARM_XY, REACH)
    assert abs(goal.weed_in_arm[0] - REACH) < 1e-6


def test_blocked_everywhere_still_says_so() -> None:
    ring = [
        Plant((float(AIM[0] + r * np.cos(a)), float(AIM[1] + r * np.sin(a))), 0.06, 0.1)
        for r in np.arange(0.2, 1.4, 0.1)
        for a in np.linspace(0, 2 * np.pi, 36, endpoint=False)
    ]
    with pytest.raises(PlanningError, match="blocked by plants"):
        stand_off(AIM, FROM, ring, ARM_XY, REACH)
