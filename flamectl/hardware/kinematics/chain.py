"""The robot's transform chain: camera poses relative to the nozzle from calibration + arm FK.

Pure; used by ``flamectl capture`` and anything that needs ``T_cam_nozzle`` the way the real robot
computes it (from the *believed* extrinsics of :attr:`flamectl.hardware.interfaces.Robot.extrinsics`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.geometry.transforms import compose, invert
from flamectl.hardware.kinematics import z1

Array = NDArray[np.float64]

GRAVITY_ODOM = np.array([0.0, 0.0, -1.0])


def T_body_nozzle(extrinsics: dict[str, Array], q: ArrayLike) -> Array:
    """Nozzle {H} in the body {B}: ``T_body_arm · FK(q) · T_ee_nozzle``."""
    return compose(extrinsics["T_body_arm"], z1.forward_kinematics(q), extrinsics["T_ee_nozzle"])


def T_cam_nozzle(extrinsics: dict[str, Array], q: ArrayLike) -> dict[str, Array]:
    """``T_cam_nozzle`` for cam0 (body-mounted) and cam1 (end-effector-mounted), shape (4, 4) each."""
    T_bn = T_body_nozzle(extrinsics, q)
    return {
        "cam0": compose(invert(extrinsics["T_body_cam0"]), T_bn),
        "cam1": compose(invert(extrinsics["T_ee_cam1"]), extrinsics["T_ee_nozzle"]),
    }


def gravity_nozzle(extrinsics: dict[str, Array], q: ArrayLike, T_odom_body: ArrayLike) -> Array:
    """Unit gravity direction in {H}, shape (3,) (odom's z is up)."""
    R = (np.asarray(T_odom_body, dtype=np.float64) @ T_body_nozzle(extrinsics, q))[:3, :3]
    g = R.T @ GRAVITY_ODOM
    return np.asarray(g / np.linalg.norm(g))
