"""Aiming against a known flame footprint: centred on the weed, covering it, off neighbours, IK."""

from __future__ import annotations

import numpy as np
import pytest

from flamectl.flame.footprint import footprint_on_plane, horizontal_section
from flamectl.flame.tube import Tube
from flamectl.geometry.transforms import compose, invert, se2_matrix
from flamectl.hardware.kinematics import z1
from flamectl.mission.aim import (
    AimError,
    AimTarget,
    ArmModel,
    Neighbour,
    choose_orientation,
    mean_tube,
    nominal_tube,
    nozzle_rotation,
    plan_aim,
)

LO = np.full(6, -3.0)
HI = np.full(6, 3.0)


def reach_ik(reach_m: float = 0.7):
    def ik(T_arm_ee, q_seed=None):
        return np.zeros(6) if np.linalg.norm(T_arm_ee[:3, 3]) <= reach_m else None

    return ik


def bent_tube(length: float = 0.3, bend: float = 0.4) -> Tube:
    """A flame bending toward +X_H (a wind-blown arc), widening from 1 to 3 cm."""
    s = np.linspace(0, length, 24)
    k = max(bend / length, 1e-9)
    x = s * np.sinc(k * s / 2 / np.pi) * np.sin(k * s / 2)  # (1 − cos ks) / k
    z = s * np.sinc(k * s / np.pi)  # sin(ks) / k
    r = 0.01 + 0.02 * s / length
    return Tube(np.column_stack([x, np.zeros_like(s), z]), r)


def test_nozzle_rotation_points_down_and_forward() -> None:
    R = nozzle_rotation(np.pi / 2, np.radians(30))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(
        R[:, 2], [0, np.sin(np.radians(30)), -np.cos(np.radians(30))], atol=1e-12
    )
    assert abs(R[2, 1]) < 1e-12  # +Y_H horizontal


def test_footprint_matches_the_flame_library() -> None:
    tube = bent_tube()
    R = nozzle_rotation(0.3, np.radians(25), np.radians(40))
    dz = -0.22
    mine = horizontal_section(tube, R, dz, cell_m=0.002)
    # the library's footprint on the same plane, expressed in {H}
    lib = footprint_on_plane(tube, R.T @ [0, 0, dz], R.T @ [0, 0, 1.0], cell_m=0.002)
    assert lib.area_m2 > 0
    assert mine.area_m2 == pytest.approx(lib.area_m2, rel=0.05)
    lib_centroid_odom = R @ lib.centroid_3d
    np.testing.assert_allclose(mine.centroid, lib_centroid_odom[:2], atol=0.002)
    assert lib_centroid_odom[2] == pytest.approx(dz, abs=1e-9)
    assert horizontal_section(tube, R, -2.0).empty  # the flame does not reach


def test_plan_centres_the_footprint_on_the_weed() -> None:
    tube = bent_tube()
    R = nozzle_rotation(0.0, np.radians(20))
    target = AimTarget((0.55, 0.05, 0.02), 0.05, 0.0)
    arm = ArmModel(reach_ik(), LO, HI, np.eye(4), np.eye(4))
    plan = plan_aim(tube, R, target, arm, min_nozzle_height_m=0.12, model="section")
    np.testing.assert_allclose(plan.footprint_center, target.center[:2], atol=1e-9)
    # the prediction holds: recompute the footprint at the planned pose independently
    T = plan.T_odom_nozzle
    lib = footprint_on_plane(
        tube, invert(T)[:3, :3] @ ([0, 0, 0.02] - T[:3, 3]), T[:3, :3].T @ [0, 0, 1.0], cell_m=0.002
    )
    c = (T @ np.append(lib.centroid_3d, 1.0))[:3]
    np.testing.assert_allclose(c[:2], target.center[:2], atol=0.003)
    assert plan.height_m >= 0.12
    # a 5 cm weed and a flame up to 3 cm wide: mostly inside the weed
    assert plan.score.spill < 0.2
    assert plan.score.coverage > 0.3


def test_min_height_is_respected_even_if_lower_were_better() -> None:
    tube = bent_tube(0.3, 0.0)
    R = nozzle_rotation(0.0, 0.0)
    target = AimTarget(
        (0.5, 0.0, 0.0), 0.2, 0.0
    )  # a big weed: the wide part near the nozzle would cover best
    arm = ArmModel(reach_ik(), LO, HI, np.eye(4), np.eye(4))
    plan = plan_aim(tube, R, target, arm, min_nozzle_height_m=0.2, model="section")
    assert plan.height_m >= 0.2 - 1e-9
    with pytest.raises(AimError, match="does not reach"):
        plan_aim(
            tube, R, target, arm, min_nozzle_height_m=0.35, max_nozzle_height_m=0.5, model="section"
        )


def test_neighbour_pushes_the_footprint_smaller() -> None:
    tube = bent_tube(0.35, 0.0)
    R = nozzle_rotation(0.0, 0.0)
    arm = ArmModel(reach_ik(), LO, HI, np.eye(4), np.eye(4))
    alone = plan_aim(tube, R, AimTarget((0.5, 0.0, 0.0), 0.06, 0.0), arm, min_nozzle_height_m=0.05)
    crowded = plan_aim(
        tube,
        R,
        AimTarget((0.5, 0.0, 0.0), 0.06, 0.0, (Neighbour((0.5, 0.075), 0.02),)),
        arm,
        min_nozzle_height_m=0.05,
    )
    assert crowded.score.neighbour == 0.0
    assert crowded.footprint_area_m2 < alone.footprint_area_m2


def test_unreachable_raises() -> None:
    arm = ArmModel(reach_ik(0.3), LO, HI, np.eye(4), np.eye(4))
    with pytest.raises(AimError, match="reachable"):
        plan_aim(
            bent_tube(),
            nozzle_rotation(0, 0.3),
            AimTarget((0.6, 0.0, 0.0), 0.05, 0.0),
            arm,
            min_nozzle_height_m=0.12,
        )


def test_with_the_z1_kinematics_and_joint_limits() -> None:
    T_odom_arm = se2_matrix(0.0, 0.0, 0.0, 0.4)  # arm base 40 cm above the ground
    # a nozzle 12 cm out along the flange's tool axis, pointing along it
    T_ee_nozzle = np.array([[0, 0, 1, 0.12], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1.0]])
    arm = ArmModel(
        lambda T, q: z1.inverse_kinematics(T, q),
        z1.JOINT_LOWER_RAD,
        z1.JOINT_UPPER_RAD,
        T_odom_arm,
        T_ee_nozzle,
    )
    target = AimTarget((0.55, 0.0, 0.0), 0.05, 0.0)
    R, plan = choose_orientation(
        nominal_tube(0.3), target, arm, azimuth_rad=0.0, min_nozzle_height_m=0.12
    )
    assert z1.within_limits(plan.q)
    assert plan.margin_rad >= np.radians(3.0)
    T_fk = compose(T_odom_arm, z1.forward_kinematics(plan.q), T_ee_nozzle)
    np.testing.assert_allclose(T_fk, plan.T_odom_nozzle, atol=2e-3)
    np.testing.assert_allclose(R, plan.T_odom_nozzle[:3, :3])


def test_mean_tube_is_pointwise_median() -> None:
    a, b, c = bent_tube(0.3, 0.1), bent_tube(0.3, 0.2), bent_tube(0.3, 0.9)
    m = mean_tube([a, b, c])
    np.testing.assert_allclose(m.center, b.center)


def test_tip_aim_puts_the_flame_tip_at_the_weed() -> None:
    """With ``max_tip_reach_m`` the (extended) flame ends just past the target plane: the nozzle is
    higher than the coverage-greedy choice, which pushes the flame into the ground."""
    tube = bent_tube(0.3, 0.0)  # straight down, 30 cm
    R = nozzle_rotation(0.0, 0.0)
    target = AimTarget((0.5, 0.0, 0.05), 0.08, 0.0)
    arm = ArmModel(reach_ik(), LO, HI, np.eye(4), np.eye(4))
    greedy = plan_aim(tube, R, target, arm, min_nozzle_height_m=0.12, extension=0.25)
    tip = plan_aim(
        tube,
        R,
        target,
        arm,
        min_nozzle_height_m=0.12,
        extension=0.25,
        min_penetration_m=0.02,
        max_tip_reach_m=0.06,
    )
    reach = 0.3 * 1.25  # the extended flame's length
    depth_past = reach - (tip.height_m - target.center[2])
    assert 0.02 - 0.006 <= depth_past <= 0.06 + 0.006
    assert tip.height_m > greedy.height_m + 0.05
    assert tip.footprint_area_m2 <= greedy.footprint_area_m2 + 1e-12
    np.testing.assert_allclose(tip.footprint_center, target.center[:2], atol=1e-9)


def test_tip_aim_falls_back_when_the_band_is_out_of_reach() -> None:
    """A flame too short for any height in the band: every height is scored instead."""
    tube = bent_tube(0.3, 0.0)
    R = nozzle_rotation(0.0, 0.0)
    target = AimTarget((0.5, 0.0, 0.0), 0.08, 0.0)
    arm = ArmModel(reach_ik(), LO, HI, np.eye(4), np.eye(4))
    plan = plan_aim(
        tube,
        R,
        target,
        arm,
        min_nozzle_height_m=0.34,
        max_nozzle_height_m=0.6,
        extension=0.25,
        min_penetration_m=0.05,
        max_tip_reach_m=0.06,
    )
    assert 0.34 - 1e-9 <= plan.height_m < 0.375
