"""Pinhole camera with OpenCV's distortion model (k1, k2, p1, p2[, k3, ...]).

Frames: the camera frame is OpenCV's (x right, y down, z forward), metres. Pixels are (u, v) with the
origin at the centre of the top-left pixel, as OpenCV's. Distortion is handled by OpenCV
(``cv2.projectPoints`` / ``cv2.undistortPointsIter``), never re-implemented.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.errors import GeometryError
from flamectl.geometry.transforms import invert, transform_points

Array = NDArray[np.float64]

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)


def _undistort(px: Array, K: Array, dist: Array) -> Array:
    # OpenCV 4 names the converging variant undistortPointsIter; OpenCV 5 folds it into
    # undistortPoints. Both iterate to convergence (the 5-iteration default leaves corner error).
    if hasattr(cv2, "undistortPointsIter"):
        return np.asarray(cv2.undistortPointsIter(px, K, dist, None, None, _UNDISTORT_CRITERIA))
    return np.asarray(
        cv2.undistortPoints(px, K, dist, R=np.eye(3), P=np.eye(3), criteria=_UNDISTORT_CRITERIA)
    )


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """Intrinsics of one camera.

    Attributes
    ----------
    K : ndarray, shape (3, 3)
        Camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
    dist : ndarray, shape (n,)
        OpenCV distortion coefficients, n in {0, 4, 5, 8, 12, 14}.
    width, height : int
        Image size in pixels.
    """

    K: Array
    dist: Array
    width: int
    height: int
    name: str = field(default="camera")

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64)
        dist = np.asarray(self.dist, dtype=np.float64).reshape(-1)
        if K.shape != (3, 3):
            msg = f"{self.name}.K: expected shape (3, 3), got {K.shape}"
            raise GeometryError(msg)
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(dist))):
            msg = f"{self.name}: K or dist contains NaN or inf"
            raise GeometryError(msg)
        if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]):
            msg = f"{self.name}.K: expected positive focal lengths and last row [0, 0, 1]"
            raise GeometryError(msg)
        if dist.size not in (0, 4, 5, 8, 12, 14):
            msg = f"{self.name}.dist: expected 0, 4, 5, 8, 12 or 14 coefficients, got {dist.size}"
            raise GeometryError(msg)
        if int(self.width) <= 0 or int(self.height) <= 0:
            msg = f"{self.name}: width and height must be positive, got {self.width}x{self.height}"
            raise GeometryError(msg)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape as numpy sees it: (height, width)."""
        return (self.height, self.width)

    def project(self, points_in_cam: ArrayLike) -> Array:
        """Project camera-frame points (metres) to distorted pixels.

        Parameters
        ----------
        points_in_cam : array-like, shape (N, 3)

        Returns
        -------
        pixels : ndarray, shape (N, 2)
            Points at or behind the camera plane (z <= 0) get NaN.
        """
        P = np.asarray(points_in_cam, dtype=np.float64).reshape(-1, 3)
        out = np.full((P.shape[0], 2), np.nan)
        front = P[:, 2] > 1e-9
        if np.any(front):
            px, _ = cv2.projectPoints(P[front], np.zeros(3), np.zeros(3), self.K, self.dist)
            out[front] = px.reshape(-1, 2)
        return out

    def project_from(self, T_cam_frame: ArrayLike, points_in_frame: ArrayLike) -> Array:
        """Project points given in another frame: pixels of ``T_cam_frame @ X``; NaN behind."""
        return self.project(transform_points(T_cam_frame, points_in_frame))

    def undistort_points(self, pixels: ArrayLike) -> Array:
        """Distorted pixels → normalised image coordinates (x/z, y/z) of the ideal pinhole.

        Parameters
        ----------
        pixels : array-like, shape (N, 2)

        Returns
        -------
        normalised : ndarray, shape (N, 2)
        """
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        if px.shape[0] == 0:
            return np.zeros((0, 2))
        n = _undistort(px, self.K, self.dist)
        out: Array = np.asarray(n, dtype=np.float64).reshape(-1, 2)
        return out

    def backproject(self, pixels: ArrayLike) -> Array:
        """Distorted pixels → unit ray directions in the camera frame, shape (N, 3)."""
        n = self.undistort_points(pixels)
        rays = np.column_stack([n, np.ones(n.shape[0])])
        unit: Array = rays / np.linalg.norm(rays, axis=1, keepdims=True)
        return unit

    def rays_in(self, T_cam_frame: ArrayLike, pixels: ArrayLike) -> tuple[Array, Array]:
        """Back-projected rays expressed in another frame.

        Returns
        -------
        origin : ndarray, shape (3,)
            The camera centre in that frame (metres).
        directions : ndarray, shape (N, 3)
            Unit ray directions in that frame.
        """
        T_frame_cam = invert(T_cam_frame)
        d = self.backproject(pixels) @ T_frame_cam[:3, :3].T
        return T_frame_cam[:3, 3].copy(), d

    def pixel_rays_in(self, T_cam_frame: ArrayLike, pixels: ArrayLike) -> tuple[Array, Array]:
        """:meth:`rays_in` of whole-pixel coordinates (u, v), looked up in :attr:`pixel_rays`
        instead of undistorting them one call at a time (the same per-point undistortion, so the
        same rays); pixels that are not whole or lie outside the image take :meth:`rays_in`.

        Returns
        -------
        origin : ndarray, shape (3,)
        directions : ndarray, shape (N, 3)
        """
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if px.shape[0] == 0:
            return self.rays_in(T_cam_frame, px)
        iv = px.astype(np.int64)  # whole pixels inside the image: (0, 0) <= iv < (W, H)
        if not (
            bool((iv == px).all())
            and int(iv.min()) >= 0
            and int(iv[:, 0].max()) < self.width
            and int(iv[:, 1].max()) < self.height
        ):
            return self.rays_in(T_cam_frame, px)
        T_frame_cam = invert(T_cam_frame)
        d = self.pixel_rays[iv[:, 1], iv[:, 0]] @ T_frame_cam[:3, :3].T
        return T_frame_cam[:3, 3].copy(), d

    @cached_property
    def pixel_normalised(self) -> Array:
        """:meth:`undistort_points` of every pixel centre, row by row (pixel (u, v) at row
        ``v * width + u``), shape (height * width, 2), cached and read-only: the rays and every
        raster of the camera derive from it (one undistortion of the grid, not one each)."""
        v, u = np.mgrid[0 : self.height, 0 : self.width]
        px = np.column_stack([u.ravel(), v.ravel()]).astype(np.float64)
        n = self.undistort_points(px)
        n.setflags(write=False)
        return n

    @cached_property
    def pixel_rays(self) -> Array:
        """Unit rays (camera frame) through every pixel centre, shape (height, width, 3), cached."""
        n = self.pixel_normalised  # what backproject of the pixel grid undistorts
        rays = np.column_stack([n, np.ones(n.shape[0])])
        unit: Array = rays / np.linalg.norm(rays, axis=1, keepdims=True)
        return unit.reshape(self.height, self.width, 3)

    def in_image(self, pixels: ArrayLike, margin_px: float = 0.0) -> NDArray[np.bool_]:
        """Which pixels lie inside the image (finite and within the borders less ``margin_px``)."""
        p = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        with np.errstate(invalid="ignore"):
            return (
                np.isfinite(p).all(axis=1)
                & (p[:, 0] >= -0.5 + margin_px)
                & (p[:, 0] <= self.width - 0.5 - margin_px)
                & (p[:, 1] >= -0.5 + margin_px)
                & (p[:, 1] <= self.height - 0.5 - margin_px)
            )

    def scaled(self, factor: float) -> PinholeCamera:
        """The same camera at another resolution (e.g. 0.5 for half size)."""
        S = np.diag([factor, factor, 1.0])
        K = S @ self.K
        K[0, 2] = (self.cx + 0.5) * factor - 0.5
        K[1, 2] = (self.cy + 0.5) * factor - 0.5
        return PinholeCamera(
            K, self.dist, round(self.width * factor), round(self.height * factor), self.name
        )

    def hfov_deg(self) -> float:
        """Horizontal field of view of the ideal pinhole, degrees."""
        return float(np.degrees(2 * np.arctan2(self.width / 2, self.fx)))


def camera_from_hfov(
    hfov_deg: float, width: int, height: int, dist: ArrayLike = (), name: str = "camera"
) -> PinholeCamera:
    """A camera with square pixels and the principal point at the image centre."""
    f = (width / 2) / np.tan(np.radians(hfov_deg) / 2)
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])
    return PinholeCamera(K, np.asarray(dist, dtype=np.float64), width, height, name)


def triangulate_dlt(normalised: list[Array] | Array, P_list: list[Array] | Array) -> Array:
    """Linear (DLT) triangulation of one point from several views, by SVD of ``A X = 0``.

    Parameters
    ----------
    normalised : sequence of shape (2,)
        The point's undistorted normalised coordinates in each view.
    P_list : sequence of shape (3, 4)
        Each view's ``[R | t]`` (``T_cam_frame[:3]``), mapping frame points into the camera.

    Returns
    -------
    X : ndarray, shape (3,)
        The point in that frame (metres).
    """
    rows = []
    for x, P in zip(normalised, P_list, strict=True):
        xh = np.array([x[0], x[1], 1.0])
        skew = np.array([[0, -xh[2], xh[1]], [xh[2], 0, -xh[0]], [-xh[1], xh[0], 0]])
        rows.append(skew @ np.asarray(P, dtype=np.float64))
    A = np.vstack(rows)
    _, _, Vt = np.linalg.svd(A)
    Xh = Vt[-1]
    if abs(Xh[3]) < 1e-12:
        msg = "triangulate_dlt: point at infinity (rays are parallel)"
        raise GeometryError(msg)
    return np.asarray(Xh[:3] / Xh[3], dtype=np.float64)
