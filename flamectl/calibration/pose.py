"""Board pose from one detection (OpenCV ``solvePnP``: IPPE for planar targets, refined by LM)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from flamectl.calibration.boards import Detection
from flamectl.errors import CalibrationError
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import transform_from_rt

Array = NDArray[np.float64]

OUTLIER_MM = 5.0  # estimates farther than this (and 4 MADs) from the median are dropped ...
OUTLIER_DEG = 1.0  # ... or whose rotation is farther than this (and 4 MADs)


def board_pose(camera: PinholeCamera, det: Detection, where: str = "image") -> tuple[Array, float]:
    """``T_cam_board`` (4×4, metres) and the reprojection RMS (pixels) of one detection.

    Raises :class:`CalibrationError` if PnP fails or puts the board behind the camera.
    """
    obj = det.object_points.astype(np.float64).reshape(-1, 1, 3)
    img = det.pixels.astype(np.float64).reshape(-1, 1, 2)
    if len(obj) < 4:
        msg = f"{where}: only {len(obj)} board points; PnP needs at least 4"
        raise CalibrationError(msg)
    try:
        ok, rvec, tvec = cv2.solvePnP(obj, img, camera.K, camera.dist, flags=cv2.SOLVEPNP_IPPE)
        if ok:
            rvec, tvec = cv2.solvePnPRefineLM(obj, img, camera.K, camera.dist, rvec, tvec)
    except cv2.error as err:
        msg = f"{where}: solvePnP failed ({str(err).strip().splitlines()[-1]})"
        raise CalibrationError(msg) from err
    if not ok or not np.all(np.isfinite(tvec)) or float(tvec[2, 0]) <= 0:
        msg = f"{where}: solvePnP found no valid board pose"
        raise CalibrationError(msg)
    R, _ = cv2.Rodrigues(rvec)
    T = transform_from_rt(R, tvec.reshape(3))
    proj, _ = cv2.projectPoints(obj, rvec, tvec, camera.K, camera.dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - det.pixels) ** 2, axis=1))))
    return T, rms


def robust_mean_pose(Ts: Sequence[Array]) -> tuple[Array, NDArray[np.bool_], Array, Array]:
    """Robust average of estimates of one transform.

    Returns the mean (over inliers), the inlier mask, and each estimate's deviation from it (mm, deg).
    """
    A = np.asarray(Ts, dtype=np.float64)
    t = A[:, :3, 3]
    R = Rotation.from_matrix(A[:, :3, :3])
    t_med = np.median(t, axis=0)
    R_med = R.mean()  # chordal L2 mean, then trimmed below
    d_mm = np.linalg.norm(t - t_med, axis=1) * 1e3
    d_deg = np.degrees((R_med.inv() * R).magnitude())
    mad_mm = np.median(np.abs(d_mm - np.median(d_mm))) * 1.4826
    mad_deg = np.median(np.abs(d_deg - np.median(d_deg))) * 1.4826
    inl = (d_mm <= max(OUTLIER_MM, np.median(d_mm) + 4 * mad_mm)) & (
        d_deg <= max(OUTLIER_DEG, np.median(d_deg) + 4 * mad_deg)
    )
    if not inl.any():
        inl = np.ones(len(A), bool)
    T = transform_from_rt(R[inl].mean().as_matrix(), t[inl].mean(axis=0))
    dev_mm = np.linalg.norm(t - T[:3, 3], axis=1) * 1e3
    dev_deg = np.degrees((Rotation.from_matrix(T[:3, :3]).inv() * R).magnitude())
    return T, inl, dev_mm, dev_deg
