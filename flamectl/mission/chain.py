"""The calibration chain: where the cameras and the nozzle are, from the believed extrinsics.

``T_odom_body`` (base odometry) · ``T_body_arm`` (calibrated) · ``T_arm_ee(q)`` (arm forward
kinematics at the joint angles) · ``T_ee_nozzle`` / ``T_ee_cam1`` / ``T_ee_rgbd`` (calibrated);
the body camera ``cam0`` hangs off the body: ``T_body_cam0``. Only the robot's interfaces and its
``extrinsics`` are used, never simulator truth.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import CalibrationError
from flamectl.geometry.transforms import compose, invert

Array = NDArray[np.float64]


def _x(extrinsics: Mapping[str, Array], name: str) -> Array:
    try:
        return np.asarray(extrinsics[name], dtype=np.float64)
    except KeyError as err:
        msg = f"calibration: the robot has no {name} (run `flamectl calibrate`)"
        raise CalibrationError(msg) from err


@dataclass(frozen=True)
class Chain:
    """The transforms of one robot state (base pose + arm joints), all in the odom frame."""

    T_odom_body: Array
    T_arm_ee: Array
    extrinsics: Mapping[str, Array]

    @property
    def T_body_arm(self) -> Array:
        return _x(self.extrinsics, "T_body_arm")

    @property
    def T_body_ee(self) -> Array:
        return compose(self.T_body_arm, self.T_arm_ee)

    @property
    def T_odom_ee(self) -> Array:
        return compose(self.T_odom_body, self.T_body_ee)

    @property
    def T_odom_arm(self) -> Array:
        return compose(self.T_odom_body, self.T_body_arm)

    @property
    def T_odom_nozzle(self) -> Array:
        return compose(self.T_odom_ee, _x(self.extrinsics, "T_ee_nozzle"))

    @property
    def T_odom_rgbd(self) -> Array:
        return compose(self.T_odom_ee, _x(self.extrinsics, "T_ee_rgbd"))

    @property
    def T_body_rgbd(self) -> Array:
        return compose(self.T_body_ee, _x(self.extrinsics, "T_ee_rgbd"))

    def T_odom_cam(self, name: str) -> Array:
        """Pose of a thermal camera (``cam0`` on the body or ``cam1`` on the end effector)."""
        if f"T_body_{name}" in self.extrinsics:
            return compose(self.T_odom_body, _x(self.extrinsics, f"T_body_{name}"))
        return compose(self.T_odom_ee, _x(self.extrinsics, f"T_ee_{name}"))

    def T_cam_nozzle(self, name: str) -> Array:
        """The capture format's ``T_cam_nozzle`` of a thermal camera."""
        return compose(invert(self.T_odom_cam(name)), self.T_odom_nozzle)

    def gravity_nozzle(self) -> Array:
        """Unit gravity direction in {H} (odom +Z is up)."""
        R = self.T_odom_nozzle[:3, :3]
        return np.asarray(R.T @ np.array([0.0, 0.0, -1.0]), dtype=np.float64)


def chain_of(robot: object, q: Array | None = None) -> Chain:
    """The chain of a robot now (measured joints unless ``q`` is given)."""
    base = robot.base  # type: ignore[attr-defined]
    arm = robot.arm  # type: ignore[attr-defined]
    T_arm_ee = arm.forward_kinematics(q)
    return Chain(
        np.asarray(base.T_odom_body(), dtype=np.float64), np.asarray(T_arm_ee), robot.extrinsics
    )  # type: ignore[attr-defined]
