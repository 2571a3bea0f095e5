"""The simulator's design is what calib/sim/*.yaml say, and it is a sensible design."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flamectl.geometry.transforms import compose, invert
from flamectl.hardware.kinematics import chain, z1
from flamectl.hardware.sim import mounts
from flamectl.io.calibfile import load_calibration

CALIB = Path(__file__).resolve().parents[3] / "calib" / "sim"


def test_calibration_files_are_the_design(tmp_path: Path) -> None:
    """If this fails, run `python -m flamectl.hardware.sim.mounts calib/sim`."""
    ext = mounts.nominal_extrinsics()
    intr = mounts.nominal_intrinsics()
    arm = load_calibration(CALIB / "arm.yaml")
    np.testing.assert_allclose(arm.transform("T_body_arm"), ext["T_body_arm"], atol=1e-12)
    np.testing.assert_allclose(arm.transform("T_ee_nozzle"), ext["T_ee_nozzle"], atol=1e-12)
    for name, key, ekey in (
        ("cam0", "T_body_cam", "T_body_cam0"),
        ("cam1", "T_ee_cam", "T_ee_cam1"),
        ("rgbd", "T_ee_cam", "T_ee_rgbd"),
    ):
        cal = load_calibration(CALIB / f"{name}.yaml", name)
        np.testing.assert_allclose(cal.transform(key), ext[ekey], atol=1e-12)
        assert cal.camera is not None
        np.testing.assert_allclose(cal.camera.K, intr[name].K, atol=1e-12)
        np.testing.assert_allclose(cal.camera.dist, intr[name].dist, atol=1e-12)
    # and the writer reproduces them
    mounts.write_calibration_files(tmp_path)
    again = load_calibration(tmp_path / "cam1.yaml", "cam1")
    np.testing.assert_allclose(again.transform("T_ee_cam"), ext["T_ee_cam1"], atol=1e-12)


def test_capture_pose_is_the_design_pose() -> None:
    q = mounts.capture_pose_q()
    assert z1.within_limits(q)
    assert np.min(np.minimum(q - z1.JOINT_LOWER_RAD, z1.JOINT_UPPER_RAD - q)) > 0.2
    T_bn = chain.T_body_nozzle(mounts.nominal_extrinsics(), q)
    np.testing.assert_allclose(T_bn[:3, 3], mounts.CAPTURE_NOZZLE_IN_BODY, atol=1e-4)
    np.testing.assert_allclose(T_bn[:3, 2], mounts.CAPTURE_DIRECTION_IN_BODY, atol=1e-3)
    # nozzle ~0.38 m above the ground, pointing down
    assert 0.3 < mounts.BODY_HEIGHT_M + T_bn[2, 3] < 0.45
    assert T_bn[2, 2] < -0.3


def test_cameras_see_the_nozzle_as_designed() -> None:
    ext = mounts.nominal_extrinsics()
    poses = chain.T_cam_nozzle(ext, mounts.capture_pose_q())
    d1 = float(np.linalg.norm(poses["cam1"][:3, 3]))
    assert 0.05 <= d1 <= 0.12  # cam1 5-12 cm from the nozzle
    # cam1 looks along the flame; cam0 sees it from the side, 0.4-0.8 m away
    assert poses["cam1"][2, 2] > 0.8
    flame_mid_h = np.array([0.0, 0.0, 0.2])
    for cam, pose in poses.items():
        p = (pose @ np.append(flame_mid_h, 1.0))[:3]
        px = mounts.nominal_intrinsics()[cam].project(p[None])[0]
        assert mounts.nominal_intrinsics()[cam].in_image(px[None])[0], cam
    d0 = poses["cam0"][:3, 3]
    assert 0.4 < np.linalg.norm(d0) < 0.8
    axis_in_cam0 = poses["cam0"][:3, 2]
    view = d0 / np.linalg.norm(d0)
    assert abs(float(axis_in_cam0 @ view)) < 0.6  # > 53° between the flame and the line of sight
    # the colour camera sees the ground ahead
    T_body_rgbd = compose(
        ext["T_body_arm"], z1.forward_kinematics(mounts.capture_pose_q()), ext["T_ee_rgbd"]
    )
    assert T_body_rgbd[2, 2] < -0.3
    assert np.allclose(invert(invert(T_body_rgbd)), T_body_rgbd)
