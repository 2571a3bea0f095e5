"""Kinematics of the Unitree Z1 arm: forward kinematics, numeric inverse kinematics, joint limits.

Pure numpy/scipy; used by the simulated arm and by the real Z1 backend alike.

Source of every number below (joint origins, axes, limits): Unitree's ``z1_description`` package in
https://github.com/unitreerobotics/unitree_ros — ``robots/z1_description/xacro/robot.xacro`` (commit
263da78ecbef0280b4bb90a82b0fce39fd1611eb: ``<joint name="jointN"><origin xyz=...>`` and ``<axis>``) and
``robots/z1_description/xacro/const.xacro`` (commit fa9b011d74356e9eade03f67c646327c207cc826:
``jointN_PositionMin/Max``, ``velocityMax``). The older generated ``xacro/z1.urdf`` has the same joint
origins and axes but wider limits; we use const.xacro's, the ones the current xacro builds with.

Frames: the arm base {M} is the URDF's ``link00`` (z up, x forward, at the bottom of the base motor);
the flange {E} is ``link06`` (x along the last joint axis, the tool axis). All joint origins have
``rpy = 0``, so each joint is a pure translation followed by a rotation about its axis.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from flamectl.geometry.transforms import rotation_angle_deg, translation_error_m

Array = NDArray[np.float64]

N_JOINTS = 6

# (parent-frame origin of joint i, metres; rotation axis of joint i) — robot.xacro joint1..joint6.
JOINT_ORIGINS_M: Array = np.array(
    [
        [0.0, 0.0, 0.0585],  # joint1: link00 -> link01
        [0.0, 0.0, 0.045],  # joint2: link01 -> link02
        [-0.35, 0.0, 0.0],  # joint3: link02 -> link03
        [0.218, 0.0, 0.057],  # joint4: link03 -> link04
        [0.07, 0.0, 0.0],  # joint5: link04 -> link05
        [0.0492, 0.0, 0.0],  # joint6: link05 -> link06
    ]
)
JOINT_AXES: Array = np.array(
    [[0, 0, 1], [0, 1, 0], [0, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 0]], dtype=np.float64
)
_AXIS_INDEX = (2, 1, 1, 1, 2, 0)

# const.xacro: joint1 ±150°, joint2 0..170°, joint3 -165..0°, joint4 ±87°, joint5 ±77°, joint6 ±160°.
JOINT_LOWER_RAD: Array = np.radians([-150.0, 0.0, -165.0, -87.0, -77.0, -160.0])
JOINT_UPPER_RAD: Array = np.radians([150.0, 170.0, 0.0, 87.0, 77.0, 160.0])
JOINT_VELOCITY_MAX_RAD_S = 3.1415  # const.xacro velocityMax

HOME_Q: Array = np.array([0.0, 0.0, -0.005, 0.0, 0.0, 0.0])
"""Folded transport pose of the simulator (joint3 a hair inside its upper limit)."""

START_FLAT_Q: Array = np.array([0.0, 0.0, -0.005, -0.074, 0.0, 0.0])
"""The real controller's home: the ``startFlat`` row of z1_controller's
``config/savedArmStates.csv`` (https://github.com/unitreerobotics/z1_controller, commit
4d67d0a97cb1adf88ae560f67aaca7336ec3fe6e), where ``backToStart`` takes the arm. Joint 4 differs
from :data:`HOME_Q` by 0.074 rad, more than any arrival tolerance."""

# Fixed IK seeds spread over the workspace (elbow up, wrist variants, both base directions).
_SEEDS: Array = np.array(
    [
        [0.0, 1.2, -1.4, 0.2, 0.0, 0.0],
        [0.0, 0.8, -1.0, -0.5, 0.0, 0.0],
        [0.0, 1.6, -2.0, 0.9, 0.0, 0.0],
        [0.6, 1.0, -1.5, 0.4, 0.3, 0.5],
        [-0.6, 1.0, -1.5, 0.4, -0.3, -0.5],
        [0.0, 2.0, -2.6, 0.6, 0.0, 1.5],
        [0.0, 2.0, -2.6, 0.6, 0.0, -1.5],
        [1.5, 1.3, -1.8, 0.2, 0.6, 0.0],
        [-1.5, 1.3, -1.8, 0.2, -0.6, 0.0],
        [0.0, 0.4, -0.6, -1.2, 0.0, 0.0],
    ]
)


def _check_q(q: ArrayLike) -> Array:
    a = np.asarray(q, dtype=np.float64).reshape(-1)
    if a.shape != (N_JOINTS,):
        msg = f"joint angles: expected shape (6,), got {np.shape(q)}"
        raise ValueError(msg)
    return a


def _rot(axis: int, angle: float) -> Array:
    c, s = np.cos(angle), np.sin(angle)
    if axis == 0:
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == 1:
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def link_transforms(q: ArrayLike) -> list[Array]:
    """``T_arm_link_i`` for links 1..6 (link06 = the flange {E}), each shape (4, 4)."""
    qa = _check_q(q)
    R = np.eye(3)
    p = np.zeros(3)
    out = []
    for i in range(N_JOINTS):
        p = p + R @ JOINT_ORIGINS_M[i]
        R = R @ _rot(_AXIS_INDEX[i], qa[i])
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = p
        out.append(T)
    return out


def forward_kinematics(q: ArrayLike) -> Array:
    """``T_arm_ee``: the flange {E} in the arm base {M} for joint angles ``q`` (6,), radians."""
    return link_transforms(q)[-1]


def within_limits(q: ArrayLike, tol_rad: float = 1e-9) -> bool:
    """Whether every joint angle lies within the Z1's limits (± ``tol_rad``)."""
    qa = _check_q(q)
    return bool(np.all(qa >= JOINT_LOWER_RAD - tol_rad) and np.all(qa <= JOINT_UPPER_RAD + tol_rad))


def clip_to_limits(q: ArrayLike) -> Array:
    """``q`` with every joint clipped into its limits."""
    return np.clip(_check_q(q), JOINT_LOWER_RAD, JOINT_UPPER_RAD)


def _residual(q: Array, T_target: Array, rot_weight_m: float) -> Array:
    T = forward_kinematics(q)
    dp = T[:3, 3] - T_target[:3, 3]
    # chordal rotation error ||R - R*||: smooth, and zero only at the target (a sin-based error
    # would also vanish at 180°, a spurious minimum)
    dr = (T[:3, :3] - T_target[:3, :3]).ravel()
    return np.concatenate([dp, rot_weight_m * dr])


def inverse_kinematics(
    T_arm_ee: ArrayLike,
    q_seed: ArrayLike | None = None,
    *,
    pos_tol_m: float = 1e-4,
    rot_tol_rad: float = 1e-3,
    seeds: Sequence[ArrayLike] | None = None,
    max_solutions: int = 3,
) -> Array | None:
    """Joint angles within limits reaching ``T_arm_ee`` (4, 4), or None if unreachable.

    Numeric: bounded least squares (scipy ``least_squares``, trust-region reflective, so every
    iterate respects the joint limits) from ``q_seed`` first, then from a fixed spread of seeds.
    Of the converged solutions the one closest to ``q_seed`` (joint-space distance) is returned;
    the search stops after ``max_solutions`` converged ones. Deterministic.
    """
    T = np.asarray(T_arm_ee, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        msg = f"T_arm_ee: expected a finite (4, 4) transform, got shape {T.shape}"
        raise ValueError(msg)
    # quick reachability bound: the flange is at most ~0.75 m from the shoulder (joint2 axis)
    shoulder = JOINT_ORIGINS_M[0] + JOINT_ORIGINS_M[1]
    reach = 0.35 + float(np.hypot(0.218, 0.057)) + 0.07 + 0.0492
    if np.linalg.norm(T[:3, 3] - shoulder) > reach + 1e-3:
        return None
    ref = clip_to_limits(q_seed) if q_seed is not None else None
    starts: list[Array] = []
    if ref is not None:
        starts.append(ref)
    starts += [clip_to_limits(s) for s in (seeds if seeds is not None else _SEEDS)]
    lo, hi = JOINT_LOWER_RAD, JOINT_UPPER_RAD
    eps = 1e-9
    found: list[Array] = []
    for q0 in starts:
        x0 = np.clip(q0, lo + eps, hi - eps)
        res = least_squares(
            _residual,
            x0,
            bounds=(lo, hi),
            args=(T, 0.2),
            method="trf",
            xtol=1e-12,
            ftol=1e-12,
            gtol=1e-12,
            max_nfev=200,
        )
        q = clip_to_limits(res.x)
        T_q = forward_kinematics(q)
        dp, dr = translation_error_m(T_q, T), np.radians(rotation_angle_deg(T_q, T))
        if dp <= pos_tol_m and dr <= rot_tol_rad:
            found.append(q)
            if ref is None or len(found) >= max_solutions or q0 is ref:
                break
    if not found:
        return None
    if ref is None:
        return found[0]
    return min(found, key=lambda s: float(np.linalg.norm(s - ref)))
