"""`calibrate collect` on the hardware interfaces, with a small test double of the arm and camera
(known true mount and board pose), then hand-eye on the recorded dataset; crash + resume."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from calib_scenes import THERMAL

from flamectl.calibration.boards import parse_board_spec
from flamectl.calibration.collect import collect_dataset, default_board_pose
from flamectl.calibration.dataset import HandEyeDataset, dataset_samples
from flamectl.calibration.handeye import calibrate_hand_eye, pose_diversity
from flamectl.geometry.board_render import render_heated
from flamectl.geometry.transforms import (
    invert,
    matrix_from_rotvec,
    rotation_angle_deg,
    rotvec_from_matrix,
    translation_error_m,
)
from flamectl.hardware.interfaces import ThermalFrame

T_EE_CAM_BELIEVED = matrix_from_rotvec([0.0, np.pi / 2, 0.0], [0.03, 0.0, 0.06])
T_EE_CAM_TRUE = T_EE_CAM_BELIEVED @ matrix_from_rotvec([0.01, -0.02, 0.015], [0.003, -0.002, 0.004])


class Clock:
    t = 0.0

    def now(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.t += s


@dataclass
class FakeArm:
    """q = (rotvec, t) of the flange pose; reach 0.8 m; FK with 1 mm / 0.1 deg noise."""

    rng: np.random.Generator
    q: np.ndarray = field(default_factory=lambda: np.array([0, 0, 0, 0.3, 0, 0.3]))
    fail_after: int | None = None
    moves: int = 0

    def joint_positions(self) -> np.ndarray:
        return self.q.copy()

    def inverse_kinematics(self, T, q_seed=None):
        t = T[:3, 3]
        if np.linalg.norm(t) > 0.8 or np.linalg.norm(t[:2]) < 0.15:
            return None
        return np.r_[rotvec_from_matrix(T), t]

    def forward_kinematics(self, q=None):
        q = self.q if q is None else q
        noise = matrix_from_rotvec(
            np.radians(self.rng.normal(0, 0.1, 3)), self.rng.normal(0, 0.001, 3)
        )
        return matrix_from_rotvec(q[:3], q[3:]) @ noise

    def move_joints(self, q, timeout_s: float = 10.0) -> None:
        if self.fail_after is not None and self.moves >= self.fail_after:
            raise KeyboardInterrupt  # the operator pressed Ctrl-C
        self.moves += 1
        self.q = np.asarray(q, dtype=np.float64)

    def close(self) -> None: ...


@dataclass
class FakeThermal:
    arm: FakeArm
    board: object
    T_arm_board: np.ndarray
    rng: np.random.Generator
    name: str = "cam1"
    seq: int = 0

    @property
    def intrinsics(self):
        return THERMAL

    def read(self, timeout_s: float = 1.0) -> ThermalFrame:
        T_arm_ee = matrix_from_rotvec(self.arm.q[:3], self.arm.q[3:])
        T_cam_board = invert(T_arm_ee @ T_EE_CAM_TRUE) @ self.T_arm_board
        self.seq += 1
        return ThermalFrame(
            render_heated(self.board, THERMAL, T_cam_board, rng=self.rng), 0.0, self.seq
        )

    def close(self) -> None: ...


def _robot(fail_after=None, seed=0):
    board = parse_board_spec("circles:4x11:0.02")
    T_arm_board, _ = default_board_pose(board, "eye-in-hand")
    rng = np.random.default_rng(seed)
    arm = FakeArm(rng, fail_after=fail_after)
    cam = FakeThermal(arm, board, T_arm_board, rng)
    robot = SimpleNamespace(
        arm=arm,
        thermal={"cam1": cam},
        rgbd=None,
        clock=Clock(),
        sim=None,
        extrinsics={"T_ee_cam1": T_EE_CAM_BELIEVED},
    )
    config = SimpleNamespace(cameras=SimpleNamespace(cam1=SimpleNamespace(mount="ee")))
    return robot, config, board


def test_collect_then_hand_eye(tmp_path: Path) -> None:
    robot, config, board = _robot()
    out = tmp_path / "ds"
    res = collect_dataset(config, "cam1", board, out, 15, seed=3, robot=robot)
    assert res.recorded == 15 and res.total == 15 and not res.warnings
    ds = HandEyeDataset.open(out)
    assert ds.mode == "eye-in-hand" and len(ds.records) == 15
    div = pose_diversity([r.T_arm_ee for r in ds.records])
    assert div.problem is None and div.axis_spread_deg[2] > 8.0  # spread about all three axes
    samples, skipped = dataset_samples(ds, THERMAL)
    assert not skipped
    he = calibrate_hand_eye(samples, THERMAL, ds.mode)
    assert he.best.X is not None
    rot = rotation_angle_deg(he.best.X, T_EE_CAM_TRUE)
    mm = translation_error_m(he.best.X, T_EE_CAM_TRUE) * 1e3
    print(f"collect + hand-eye (thermal 160x120): {he.best.name} {rot:.3f} deg {mm:.2f} mm")
    assert rot < 0.6 and mm < 5.0


def test_collect_is_resumable_after_a_crash(tmp_path: Path) -> None:
    robot, config, board = _robot(fail_after=6)
    out = tmp_path / "ds"
    with pytest.raises(KeyboardInterrupt):
        collect_dataset(config, "cam1", board, out, 10, seed=1, robot=robot)
    assert len(HandEyeDataset.open(out).records) == 6
    robot2, config2, _ = _robot(seed=1)
    res = collect_dataset(config2, "cam1", board, out, 10, seed=1, robot=robot2)
    assert res.resumed == 6 and res.recorded == 4 and res.total == 10
    ds = HandEyeDataset.open(out)
    assert sorted(r.index for r in ds.records) == list(range(10))
    # a different plan for the same folder is refused
    from flamectl.errors import CalibrationError

    with pytest.raises(CalibrationError, match="same --poses/--seed"):
        collect_dataset(config2, "cam1", board, out, 12, seed=1, robot=robot2)
