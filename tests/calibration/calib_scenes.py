"""Test helpers (imported by the tests of this folder): synthetic calibration scenes with known ground truth: cameras, board poses, hand-eye pose sets."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flamectl.calibration.boards import Board, Detection, parse_board_spec
from flamectl.calibration.handeye import HandEyeSample
from flamectl.calibration.pose import board_pose
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import (
    invert,
    look_at,
    matrix_from_rotvec,
)

THERMAL = PinholeCamera(
    np.array([[147.3, 0, 80.2], [0, 147.9, 59.1], [0, 0, 1.0]]),
    [-0.08, 0.02, 0, 0, 0],
    160,
    120,
    "cam1",
)
RGBD = PinholeCamera(
    np.array([[615.0, 0, 321.0], [0, 614.0, 238.5], [0, 0, 1.0]]),
    [0.05, -0.1, 0, 0, 0],
    640,
    480,
    "rgbd",
)


def random_view(
    rng: np.random.Generator,
    board: Board,
    camera: PinholeCamera,
    dist_m: tuple[float, float],
    cone_deg: float = 40.0,
    roll_rad: float = 0.6,
    aim_m: float = 0.02,
    margin_px: float = 3.0,
) -> np.ndarray:
    """A ``T_cam_board`` with the whole board in view, seen from within ``cone_deg`` of its normal."""
    ctr = board.object_points.mean(axis=0)
    for _ in range(1000):
        th = np.radians(cone_deg) * np.sqrt(rng.uniform())
        ph = rng.uniform(0, 2 * np.pi)
        # the camera sits on the -z side of the board (z points into the board)
        d = np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), -np.cos(th)])
        aim = ctr + np.r_[rng.uniform(-aim_m, aim_m, 2), 0.0]
        T_board_cam = look_at(aim + rng.uniform(*dist_m) * d, aim, up=(0, -1, 0))
        T_board_cam = T_board_cam @ matrix_from_rotvec([0, 0, rng.uniform(-roll_rad, roll_rad)])
        T_cam_board = invert(T_board_cam)
        px = camera.project_from(T_cam_board, board.object_points)
        if camera.in_image(px, margin_px).all():
            return T_cam_board
    raise AssertionError("no view found")


@dataclass
class HandEyeScene:
    X: np.ndarray  # T_ee_cam (eye-in-hand) or T_arm_cam (eye-to-hand)
    Y: np.ndarray  # T_arm_board or T_ee_board
    samples: list[HandEyeSample]
    camera: PinholeCamera
    board: Board


def hand_eye_scene(
    rng: np.random.Generator,
    *,
    n: int = 15,
    mode: str = "eye-in-hand",
    camera: PinholeCamera = RGBD,
    board: Board | None = None,
    px_noise: float = 0.3,
    fk_rot_deg: float = 0.1,
    fk_trans_m: float = 0.001,
    dist_m: tuple[float, float] = (0.3, 0.5),
) -> HandEyeScene:
    """``n`` arm poses with PnP board poses from noisy projected points and noisy forward kinematics."""
    board = board or parse_board_spec("chessboard:9x6:0.025")
    X = matrix_from_rotvec([0.1, -1.4, 0.2], [0.03, 0.0, 0.06])
    Y = matrix_from_rotvec([np.pi, 0.1, 0], [0.45, -0.1, -0.1])
    if mode == "eye-to-hand":
        X = matrix_from_rotvec([2.0, 0.3, -0.4], [0.35, 0.25, 0.3])  # T_arm_cam: fixed camera
        Y = matrix_from_rotvec([0.2, 0.0, 0.3], [0.0, 0.02, 0.08])  # T_ee_board: board on flange
    samples = []
    for i in range(n):
        C = random_view(rng, board, camera, dist_m)
        # Y = G X C, G = T_arm_ee (eye-in-hand) or T_ee_arm (eye-to-hand)
        G = Y @ invert(C) @ invert(X)
        T_arm_ee = G if mode == "eye-in-hand" else invert(G)
        px = camera.project_from(C, board.object_points) + rng.normal(
            0, px_noise, (board.n_points, 2)
        )
        det = Detection(px, board.object_points.copy(), "synthetic")
        C_meas, _ = board_pose(camera, det)
        noise = matrix_from_rotvec(
            np.radians(rng.normal(0, fk_rot_deg, 3)), rng.normal(0, fk_trans_m, 3)
        )
        samples.append(HandEyeSample(f"{i:06d}", T_arm_ee @ noise, C_meas, det))
    return HandEyeScene(X, Y, samples, camera, board)
