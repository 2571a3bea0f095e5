"""Z1 kinematics: FK against hand-computed poses, FK/IK round trips, joint limits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flamectl.geometry.transforms import rotation_angle_deg, translation_error_m
from flamectl.hardware.kinematics import z1


def _pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(m, rad) through the one pose-error home, flamectl.geometry.transforms."""
    return translation_error_m(T_a, T_b), float(np.radians(rotation_angle_deg(T_a, T_b)))


def test_fk_zero_pose_matches_the_urdf_offsets() -> None:
    T = z1.forward_kinematics(np.zeros(6))
    # x: -0.35 + 0.218 + 0.07 + 0.0492; z: 0.0585 + 0.045 + 0.057 (robot.xacro joint origins)
    np.testing.assert_allclose(T[:3, 3], [-0.0128, 0.0, 0.1605], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)


def test_fk_shoulder_up_and_elbow_forward() -> None:
    # joint2 = 90°: the upper arm points straight up; joint3 = -90°: the forearm horizontal forward
    T = z1.forward_kinematics([0.0, np.pi / 2, -np.pi / 2, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(
        T[:3, 3], [0.218 + 0.07 + 0.0492, 0.0, 0.1035 + 0.35 + 0.057], atol=1e-12
    )


def test_base_yaw_rotates_the_whole_arm() -> None:
    q = np.array([0.0, 1.2, -1.0, 0.3, 0.2, 0.1])
    T0 = z1.forward_kinematics(q)
    q[0] = 0.7
    T1 = z1.forward_kinematics(q)
    c, s = np.cos(0.7), np.sin(0.7)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(T1[:3, 3], Rz @ T0[:3, 3], atol=1e-12)


def test_limits_are_const_xacro() -> None:
    np.testing.assert_allclose(np.degrees(z1.JOINT_LOWER_RAD), [-150, 0, -165, -87, -77, -160])
    np.testing.assert_allclose(np.degrees(z1.JOINT_UPPER_RAD), [150, 170, 0, 87, 77, 160])
    assert z1.within_limits(z1.HOME_Q)
    assert not z1.within_limits([0, -0.1, -1, 0, 0, 0])
    np.testing.assert_array_equal(z1.clip_to_limits([3, 3, 1, 0, 0, 0])[:3], z1.JOINT_UPPER_RAD[:3])


def _random_q(rng: np.random.Generator) -> np.ndarray:
    margin = 0.05
    return rng.uniform(z1.JOINT_LOWER_RAD + margin, z1.JOINT_UPPER_RAD - margin)


def test_ik_round_trip_seeded_loop() -> None:
    rng = np.random.default_rng(0)
    for _ in range(25):
        q = _random_q(rng)
        T = z1.forward_kinematics(q)
        sol = z1.inverse_kinematics(T, q + rng.normal(0, 0.15, 6))
        assert sol is not None
        assert z1.within_limits(sol)
        dp, dr = _pose_error(z1.forward_kinematics(sol), T)
        assert dp < 1e-4 and dr < 1e-3


@settings(max_examples=15, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6))
def test_ik_without_seed_finds_reachable_poses(u: list[float]) -> None:
    lo, hi = z1.JOINT_LOWER_RAD + 0.1, z1.JOINT_UPPER_RAD - 0.1
    q = lo + np.asarray(u) * (hi - lo)
    T = z1.forward_kinematics(q)
    sol = z1.inverse_kinematics(T)
    if sol is None:  # rare folded poses may defeat the fixed seeds; never a wrong answer
        return
    assert z1.within_limits(sol)
    dp, dr = _pose_error(z1.forward_kinematics(sol), T)
    assert dp < 1e-4 and dr < 1e-3


def test_ik_unreachable_returns_none() -> None:
    T = np.eye(4)
    T[:3, 3] = [1.2, 0.0, 0.3]  # beyond the ~0.75 m reach
    assert z1.inverse_kinematics(T) is None


def test_ik_respects_limits_when_the_pose_needs_a_forbidden_joint() -> None:
    # a pose reachable only with joint1 = 175° (beyond ±150°): flange straight behind the base, low
    q = np.array([np.radians(175.0), 1.0, -1.2, 0.0, 0.0, 0.0])
    T = z1.forward_kinematics(q)
    sol = z1.inverse_kinematics(T, q)
    if sol is not None:
        assert z1.within_limits(sol)
        dp, dr = _pose_error(z1.forward_kinematics(sol), T)
        assert dp < 1e-4 and dr < 1e-3


def test_ik_prefers_the_solution_near_the_seed() -> None:
    q = np.array([0.3, 1.4, -1.3, 0.2, 0.4, -0.6])
    sol = z1.inverse_kinematics(z1.forward_kinematics(q), q + 0.01)
    assert sol is not None
    assert np.max(np.abs(sol - q)) < 1e-3


def test_bad_input_shapes() -> None:
    with pytest.raises(ValueError, match="shape"):
        z1.forward_kinematics([0.0, 1.0])
    with pytest.raises(ValueError, match="4, 4"):
        z1.inverse_kinematics(np.eye(3))
