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


def ik_nozzle(
    extrinsics: dict[str, Array],
    nozzle_in_body: ArrayLike,
    direction_in_body: ArrayLike,
    q_seed: ArrayLike | None = None,
    *,
    roll_steps: int = 12,
) -> Array | None:
    """Joint angles putting the nozzle tip at ``nozzle_in_body`` (3,) pointing along
    ``direction_in_body`` (3,), both in {B}, with the roll about the nozzle axis free.

    Tries ``roll_steps`` rolls; of the reachable ones returns the one with the largest joint-limit
    margin (or, with ``q_seed``, the one closest to it). None if no roll is reachable.
    """
    d = np.asarray(direction_in_body, dtype=np.float64).reshape(3)
    d = d / np.linalg.norm(d)
    ref = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.95 else np.array([1.0, 0.0, 0.0])
    x = np.cross(ref, d)
    x /= np.linalg.norm(x)
    R0 = np.column_stack([x, np.cross(d, x), d])
    T_arm_body = invert(extrinsics["T_body_arm"])
    T_nozzle_ee = invert(extrinsics["T_ee_nozzle"])
    best: tuple[float, Array] | None = None
    last: Array | None = None  # continuation: the previous roll's solution seeds the next
    for roll in np.linspace(-np.pi, np.pi, roll_steps, endpoint=False):
        c, s = np.cos(roll), np.sin(roll)
        T = np.eye(4)
        T[:3, :3] = R0 @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        T[:3, 3] = np.asarray(nozzle_in_body, dtype=np.float64).reshape(3)
        target = compose(T_arm_body, T, T_nozzle_ee)
        q = z1.inverse_kinematics(target, last, seeds=()) if last is not None else None
        if q is None:
            q = z1.inverse_kinematics(target, q_seed, max_solutions=1)
        last = q
        if q is None:
            continue
        if q_seed is not None:
            score = -float(np.linalg.norm(q - np.asarray(q_seed, dtype=np.float64)))
        else:
            score = float(np.min(np.minimum(q - z1.JOINT_LOWER_RAD, z1.JOINT_UPPER_RAD - q)))
        if best is None or score > best[0]:
            best = (score, q)
    return None if best is None else best[1]
