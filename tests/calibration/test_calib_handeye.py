"""Hand-eye calibration on synthetic scenes with known ground truth and the issue's noise levels."""

from __future__ import annotations

import numpy as np
import pytest
from calib_scenes import THERMAL, hand_eye_scene

from flamectl.calibration.boards import parse_board_spec
from flamectl.calibration.handeye import (
    METHODS,
    HandEyeSample,
    calibrate_hand_eye,
    pose_diversity,
)
from flamectl.errors import CalibrationError
from flamectl.geometry.transforms import (
    invert,
    matrix_from_rotvec,
    rotation_angle_deg,
    translation_error_m,
)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_eye_in_hand_rgbd_meets_acceptance(seed: int) -> None:
    """15 poses, 0.3 px pixel noise, 1 mm / 0.1 deg FK noise: < 0.3 deg and < 3 mm."""
    scene = hand_eye_scene(np.random.default_rng(seed), n=15)
    res = calibrate_hand_eye(scene.samples, scene.camera, "eye-in-hand")
    assert res.best.X is not None
    rot = rotation_angle_deg(res.best.X, scene.X)
    trans_mm = translation_error_m(res.best.X, scene.X) * 1e3
    print(f"seed {seed}: best {res.best.name}: {rot:.3f} deg, {trans_mm:.2f} mm")
    assert rot < 0.3
    assert trans_mm < 3.0
    assert {m.name for m in res.methods} == set(METHODS)
    assert res.best.score == min(m.score for m in res.methods)
    assert res.x_name == "T_ee_cam"
    assert res.diversity.problem is None


def test_eye_to_hand_recovers_fixed_camera() -> None:
    scene = hand_eye_scene(np.random.default_rng(5), n=15, mode="eye-to-hand")
    res = calibrate_hand_eye(scene.samples, scene.camera, "eye-to-hand")
    assert res.x_name == "T_arm_cam"
    assert res.best.X is not None and res.best.Y is not None
    assert rotation_angle_deg(res.best.X, scene.X) < 0.3
    assert translation_error_m(res.best.X, scene.X) < 0.003
    assert translation_error_m(res.best.Y, scene.Y) < 0.003


def test_eye_in_hand_thermal_160x120() -> None:
    """The end-effector Lepton with a heated circle grid: coarser, still usable."""
    board = parse_board_spec("circles:4x11:0.02")
    scene = hand_eye_scene(
        np.random.default_rng(3), camera=THERMAL, board=board, dist_m=(0.25, 0.4)
    )
    res = calibrate_hand_eye(scene.samples, scene.camera, "eye-in-hand")
    assert res.best.X is not None
    assert rotation_angle_deg(res.best.X, scene.X) < 0.6
    assert translation_error_m(res.best.X, scene.X) < 0.005


def test_rotations_about_one_axis_are_refused() -> None:
    X = matrix_from_rotvec([0.1, -1.4, 0.2], [0.03, 0.0, 0.06])
    Y = matrix_from_rotvec([np.pi, 0, 0], [0.45, -0.1, -0.1])
    samples = []
    for k in range(15):
        G = matrix_from_rotvec(
            [0, 0, 0.08 * k], [0.3 + 0.01 * k, 0.02 * k, 0.3]
        ) @ matrix_from_rotvec([0.3, 0.1, 0])
        samples.append(HandEyeSample(str(k), G, invert(X) @ invert(G) @ Y))
    with pytest.raises(CalibrationError, match="all rotations are about one axis") as info:
        calibrate_hand_eye(samples, THERMAL)
    assert "\n" not in str(info.value)
    # an explicit override still calibrates, with the problem as a warning
    res = calibrate_hand_eye(samples, THERMAL, allow_degenerate=True)
    assert res.warnings[0].startswith("calibrated anyway")


def test_translation_only_is_refused() -> None:
    G = [matrix_from_rotvec([0.3, 0.1, 0.0], [0.3 + 0.02 * k, 0.01 * k, 0.3]) for k in range(10)]
    div = pose_diversity(G)
    assert div.problem is not None and "too little rotation" in div.problem


def test_too_few_poses_refused() -> None:
    scene = hand_eye_scene(np.random.default_rng(0), n=3)
    with pytest.raises(CalibrationError, match="at least 4"):
        calibrate_hand_eye(scene.samples, scene.camera)


def test_outlier_pose_is_flagged() -> None:
    scene = hand_eye_scene(np.random.default_rng(7), n=15)
    bad = scene.samples[4]
    moved = bad.T_arm_ee @ matrix_from_rotvec([0.0, 0.05, 0.0], [0.02, 0, 0])  # the arm slipped
    scene.samples[4] = HandEyeSample(bad.name, moved, bad.T_cam_board, bad.detection)
    res = calibrate_hand_eye(scene.samples, scene.camera)
    assert [n for n, _ in res.outliers] == [bad.name]
    assert any("outlier" in w for w in res.warnings)


def test_bad_mode_and_method() -> None:
    scene = hand_eye_scene(np.random.default_rng(0), n=6)
    with pytest.raises(CalibrationError, match="mode"):
        calibrate_hand_eye(scene.samples, scene.camera, "eye-on-foot")
    with pytest.raises(CalibrationError, match="unknown hand-eye method"):
        calibrate_hand_eye(scene.samples, scene.camera, methods=["magic"])
