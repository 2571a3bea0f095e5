"""The simulated robot's true rig: its mounting (the design of :mod:`~.mounts` perturbed by the
calibration error ``sim.calib_error_*``) and the chain of frames world → body → arm → ee → nozzle
and cameras, through the base's true pose and the arm's joints.

The software believes the design (``calib/sim/*.yaml``); the world renders and moves with this.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from flamectl.config.schema import SimConfig
from flamectl.errors import HardwareError
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import compose, matrix_from_rotvec
from flamectl.hardware.kinematics import z1
from flamectl.hardware.sim import mounts
from flamectl.hardware.sim.arm import ArmModel
from flamectl.hardware.sim.base import BaseModel

Array = NDArray[np.float64]

BOARD_PARENTS = ("world", "odom", "body", "ee", "nozzle")


def _perturb_pose(T: Array, rng: np.random.Generator, rot_deg: float, trans_m: float) -> Array:
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    dirn = rng.standard_normal(3)
    dirn /= np.linalg.norm(dirn)
    E = matrix_from_rotvec(axis * np.radians(rot_deg), dirn * trans_m)
    return compose(T, E)


def _perturb_camera(
    cam: PinholeCamera, rng: np.random.Generator, focal_frac: float, pp_px: float
) -> PinholeCamera:
    K = cam.K.copy()
    s = 1.0 + focal_frac * float(rng.choice([-1.0, 1.0]))
    K[0, 0] *= s
    K[1, 1] *= s * (1.0 + 0.2 * focal_frac * float(rng.standard_normal()))
    ang = rng.uniform(0, 2 * np.pi)
    K[0, 2] += pp_px * np.cos(ang)
    K[1, 2] += pp_px * np.sin(ang)
    return PinholeCamera(K, cam.dist.copy(), cam.width, cam.height, cam.name)


class Rig:
    """True extrinsics (``T_body_arm``, ``T_ee_nozzle``, ``T_body_cam0``, ``T_ee_cam1``,
    ``T_ee_rgbd``), true intrinsics, and the world poses of every robot frame."""

    def __init__(
        self, sc: SimConfig, rng: np.random.Generator, base: BaseModel, arm: ArmModel
    ) -> None:
        self.base = base
        self.arm = arm
        design = mounts.nominal_extrinsics()
        self.design_extrinsics = design
        true = dict(design)
        for key in ("T_body_cam0", "T_ee_cam1", "T_ee_rgbd"):
            true[key] = _perturb_pose(
                design[key], rng, sc.calib_error_rot_deg, sc.calib_error_trans_m
            )
        self.true_extrinsics = true
        self.true_intrinsics = {
            n: _perturb_camera(c, rng, sc.calib_error_focal_frac, sc.calib_error_pp_px)
            if n != "rgbd"
            else c
            for n, c in mounts.nominal_intrinsics().items()
        }

    def T_world_ee(self) -> Array:
        return compose(
            self.base.T_world_body(),
            self.true_extrinsics["T_body_arm"],
            z1.forward_kinematics(self.arm.q),
        )

    def T_world_nozzle(self) -> Array:
        return compose(self.T_world_ee(), self.true_extrinsics["T_ee_nozzle"])

    def T_world_camera(self, name: str) -> Array:
        if name == "cam0":
            return compose(self.base.T_world_body(), self.true_extrinsics["T_body_cam0"])
        if name == "cam1":
            return compose(self.T_world_ee(), self.true_extrinsics["T_ee_cam1"])
        if name == "rgbd":
            return compose(self.T_world_ee(), self.true_extrinsics["T_ee_rgbd"])
        msg = f"the simulator has no camera named {name!r} (cam0, cam1, rgbd)"
        raise HardwareError(msg)

    def T_world_frame(self, frame: str) -> Array:
        """The world pose of ``frame``, one of :data:`BOARD_PARENTS` (ValueError otherwise)."""
        if frame == "world":
            return np.eye(4)
        if frame == "odom":
            return self.base.T_world_odom()
        if frame == "body":
            return self.base.T_world_body()
        if frame == "ee":
            return self.T_world_ee()
        if frame == "nozzle":
            return self.T_world_nozzle()
        msg = f"unknown board parent frame {frame!r} (world, odom, body, ee, nozzle)"
        raise ValueError(msg)
