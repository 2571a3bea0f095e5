"""Base planning geometry: the weed at the sweet spot ahead of the arm, plants kept out."""

from __future__ import annotations

import numpy as np
import pytest

from flamectl.hardware.interfaces import Pose2D
from flamectl.mission.plan_base import (
    BodyShape,
    PlanningError,
    Plant,
    goal_for_bearing,
    plan_base,
    sweet_spot,
    weed_in_arm,
)

ARM = np.array([0.15, 0.0])


@pytest.mark.parametrize("seed", range(5))
def test_goal_puts_the_weed_at_the_reach_ahead_of_the_arm(seed: int) -> None:
    rng = np.random.default_rng(seed)
    weed = rng.uniform(-2, 2, 2)
    start = Pose2D(*rng.uniform(-3, 3, 2), float(rng.uniform(-np.pi, np.pi)))
    g = plan_base(weed, start, [], arm_xy=ARM, reach_m=0.5)
    assert g.weed_in_arm == pytest.approx((0.5, 0.0), abs=1e-9)
    assert weed_in_arm(g.pose, weed, ARM) == pytest.approx((0.5, 0.0), abs=1e-9)
    # facing the weed from the start side: the body is between start and weed
    bearing = np.arctan2(weed[1] - start.y, weed[0] - start.x)
    assert np.cos(g.pose.yaw - bearing) == pytest.approx(1.0)
    assert g.bearing_offset_deg == 0.0


def test_plant_under_a_foot_turns_the_approach() -> None:
    weed = np.array([2.0, 0.0])
    start = Pose2D(0.0, 0.0, 0.0)
    direct = goal_for_bearing(weed, 0.0, ARM, 0.5)
    blocker = Plant(
        (direct.x + 0.32, direct.y + 0.17), 0.05
    )  # where the front-left foot would stand
    g = plan_base(weed, start, [blocker], arm_xy=ARM, reach_m=0.5)
    assert g.bearing_offset_deg != 0.0
    assert not BodyShape().covers(g.pose, np.asarray(blocker.xy), blocker.radius_m)
    assert weed_in_arm(g.pose, weed, ARM) == pytest.approx((0.5, 0.0), abs=1e-9)
    assert g.rejected >= 1


def test_the_weed_itself_is_not_a_blocker_and_body_keeps_clear_of_it() -> None:
    weed = np.array([1.0, 1.0])
    g = plan_base(
        weed,
        Pose2D(0, 0, 0),
        [Plant((1.0, 1.0), 0.05)],
        arm_xy=ARM,
        reach_m=0.5,
        weed_radius_m=0.05,
    )
    assert g.bearing_offset_deg == 0.0


def test_surrounded_weed_fails() -> None:
    weed = np.array([0.0, 0.0])
    ring = [
        Plant((0.95 * np.cos(a), 0.95 * np.sin(a)), 0.1, 0.5)
        for a in np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ]
    with pytest.raises(PlanningError, match="blocked"):
        plan_base(weed, Pose2D(3, 0, 0), ring, arm_xy=ARM, reach_m=0.5, step_deg=10)


def test_corridor_keeps_other_plants_off_the_arm_line() -> None:
    weed = np.array([2.0, 0.0])
    g0 = plan_base(weed, Pose2D(0, 0, 0), [], arm_xy=ARM, reach_m=0.5)
    mid = Plant((weed[0] - 0.25, 0.0), 0.02)  # between arm and weed
    g = plan_base(weed, Pose2D(0, 0, 0), [mid], arm_xy=ARM, reach_m=0.5, corridor_m=0.05)
    assert g.pose != g0.pose


def test_body_shape_covers() -> None:
    b = BodyShape(0.5, 0.5, 0.2, feet=((0.3, 0.15),), foot_radius_m=0.05, clearance_m=0.0)
    p = Pose2D(1.0, 1.0, np.pi / 2)  # facing +y: the foot (0.3 ahead, 0.15 left) is at (0.85, 1.3)
    assert b.covers(p, np.array([0.85, 1.3]))
    assert not b.covers(p, np.array([0.85, 1.38]))
    assert b.covers(p, np.array([0.85, 1.38]), radius_m=0.04)
    # a short plant under the belly is fine, a tall one is not
    assert not b.covers(p, np.array([1.0, 1.45]))
    assert b.covers(p, np.array([1.0, 1.45]), height_m=0.4)
    assert not b.covers(p, np.array([1.3, 1.0]), height_m=0.4)  # beside the body


def test_sweet_spot_is_the_middle_of_the_longest_feasible_run() -> None:
    assert sweet_spot(lambda r: 0.35 <= r <= 0.6) == pytest.approx(0.475)
    assert sweet_spot(lambda r: r < 0.3 or 0.4 <= r <= 0.7) == pytest.approx(0.55)
    with pytest.raises(PlanningError):
        sweet_spot(lambda r: False)
