"""Rigid transforms as 4×4 homogeneous matrices.

Convention (pytransform3d-style, and the capture spec's): ``T_a_b`` maps a point expressed in frame b
into frame a, ``X_a = T_a_b @ X_b``; so ``T_world_cam = T_world_body @ T_body_cam`` reads in matrix order.
Rotations are delegated to :mod:`scipy.spatial.transform` (no hand-rolled Rodrigues).
Quaternions are scalar-last ``(x, y, z, w)``, as scipy's.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.errors import GeometryError

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation


def _rotation() -> type[Rotation]:
    """scipy's Rotation, imported on first use: ``scipy.spatial`` costs ~0.5 s of start-up that
    the commands which only compose rigid transforms (flame-fit) should not pay."""
    from scipy.spatial.transform import Rotation as _Rot

    out: type[Rotation] = _Rot
    return out


Array = NDArray[np.float64]

_RIGID_TOL = 1e-4


_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_EYE3 = np.eye(3)


def _det3(R: Array) -> float:
    """det of a 3 × 3 matrix by cofactors (only its sign is used, on a near-orthonormal R whose
    determinant is within the tolerance of ±1)."""
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    return float(a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g))


def check_transform(T: ArrayLike, name: str = "transform", tol: float = _RIGID_TOL) -> Array:
    """Validate a rigid transform and return it as a float array.

    Parameters
    ----------
    T : array-like, shape (4, 4)
        Homogeneous rigid transform.
    name : str
        What to call it in the error message (e.g. ``"T_cam_nozzle[cam0]"``).
    tol : float
        Tolerance on orthonormality, determinant and last row.

    Raises
    ------
    GeometryError
        If the shape is not (4, 4), a value is not finite, or the matrix is not rigid.
    """
    A = np.asarray(T, dtype=np.float64)
    if A.shape != (4, 4):
        msg = f"{name}: expected shape (4, 4), got {A.shape}"
        raise GeometryError(msg)
    if not np.all(np.isfinite(A)):
        msg = f"{name}: contains NaN or inf"
        raise GeometryError(msg)
    R = A[:3, :3]
    # np.allclose(A[3], [0, 0, 0, 1], atol=tol) on finite values (|a − b| ≤ atol + rtol·|b|,
    # numpy's default rtol), without its generic broadcasting (a session parses thousands)
    if not bool(np.all(np.abs(A[3] - _LAST_ROW) <= tol + 1e-5 * _LAST_ROW)):
        msg = f"{name}: last row must be [0, 0, 0, 1], got {A[3].tolist()}"
        raise GeometryError(msg)
    err = float(np.max(np.abs(R.T @ R - _EYE3)))
    if err > tol or _det3(R) < 0:
        msg = f"{name}: rotation part is not a proper rotation (orthonormality error {err:.2e})"
        raise GeometryError(msg)
    return A


def transform_from_rt(R: ArrayLike, t: ArrayLike) -> Array:
    """Build ``T`` from a rotation matrix ``R`` (3, 3) and a translation ``t`` (3,) in metres."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=np.float64)
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def invert(T_a_b: ArrayLike) -> Array:
    """Inverse of a rigid transform: ``T_b_a`` from ``T_a_b`` (exact, using Rᵀ)."""
    T = np.asarray(T_a_b, dtype=np.float64)
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def compose(*transforms: ArrayLike) -> Array:
    """Matrix product of transforms in the order given: ``compose(T_a_b, T_b_c) == T_a_c``."""
    out = np.eye(4)
    for T in transforms:
        out = out @ np.asarray(T, dtype=np.float64)
    return out


def transform_points(T_a_b: ArrayLike, points_in_b: ArrayLike) -> Array:
    """Map points from frame b into frame a.

    Parameters
    ----------
    T_a_b : array-like, shape (4, 4)
    points_in_b : array-like, shape (..., 3)

    Returns
    -------
    points_in_a : ndarray, shape (..., 3)
    """
    T = np.asarray(T_a_b, dtype=np.float64)
    P = np.asarray(points_in_b, dtype=np.float64)
    if P.shape[-1] != 3:
        msg = f"points: expected shape (..., 3), got {P.shape}"
        raise GeometryError(msg)
    return P @ T[:3, :3].T + T[:3, 3]


def matrix_from_rotvec(rotvec: ArrayLike, t: ArrayLike = (0.0, 0.0, 0.0)) -> Array:
    """``T`` from a rotation vector (axis × angle, radians) and a translation (metres)."""
    R = _rotation().from_rotvec(np.asarray(rotvec, dtype=np.float64).reshape(3)).as_matrix()
    return transform_from_rt(R, t)


def rotvec_from_matrix(T: ArrayLike) -> Array:
    """Rotation vector (radians) of the rotation part of ``T`` (or of a 3×3 rotation)."""
    A = np.asarray(T, dtype=np.float64)
    return np.asarray(_rotation().from_matrix(A[:3, :3]).as_rotvec(), dtype=np.float64)


def matrix_from_quat(quat_xyzw: ArrayLike, t: ArrayLike = (0.0, 0.0, 0.0)) -> Array:
    """``T`` from a unit quaternion ``(x, y, z, w)`` and a translation (metres)."""
    q = np.asarray(quat_xyzw, dtype=np.float64).reshape(4)
    if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-12:
        msg = f"quaternion: expected a finite non-zero (x, y, z, w), got {q.tolist()}"
        raise GeometryError(msg)
    return transform_from_rt(_rotation().from_quat(q).as_matrix(), t)


def quat_from_matrix(T: ArrayLike) -> Array:
    """Unit quaternion ``(x, y, z, w)`` of the rotation part of ``T``, with w >= 0."""
    A = np.asarray(T, dtype=np.float64)
    q = np.asarray(_rotation().from_matrix(A[:3, :3]).as_quat(), dtype=np.float64)
    return q if q[3] >= 0 else -q


def rotation_angle_deg(T_a_b: ArrayLike, T_a_b_ref: ArrayLike) -> float:
    """Angle (degrees) of the rotation between two estimates of the same transform."""
    A = np.asarray(T_a_b, dtype=np.float64)[:3, :3]
    B = np.asarray(T_a_b_ref, dtype=np.float64)[:3, :3]
    return float(np.degrees(_rotation().from_matrix(A.T @ B).magnitude()))


def translation_error_m(T_a_b: ArrayLike, T_a_b_ref: ArrayLike) -> float:
    """Distance (metres) between the translations of two estimates of the same transform."""
    A = np.asarray(T_a_b, dtype=np.float64)
    B = np.asarray(T_a_b_ref, dtype=np.float64)
    return float(np.linalg.norm(A[:3, 3] - B[:3, 3]))


def se2_matrix(x_m: float, y_m: float, yaw_rad: float, z_m: float = 0.0) -> Array:
    """4×4 transform of a planar pose (x, y, yaw about +Z), optionally lifted to height z."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = [x_m, y_m, z_m]
    return T


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> Array:
    """``T_world_cam`` of an OpenCV camera (x right, y down, z forward) at ``eye`` looking at ``target``."""
    e = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - e
    z /= np.linalg.norm(z)
    u = np.asarray(up, dtype=np.float64)
    x = np.cross(z, u)
    if np.linalg.norm(x) < 1e-9:  # looking along `up`: any perpendicular will do
        x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return transform_from_rt(np.column_stack([x, y, z]), e)
