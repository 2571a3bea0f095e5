"""Camera viewpoints: where to put a camera so that a ground region is wholly and cleanly in view.

The torch hangs in front of both end-effector cameras (they are mounted beside it): the burner head
fills the lower middle of the RGB-D image and the left of the end-effector thermal camera's.
Looking straight at the weed (the weed at the image centre) leaves part of it — and of the hot spot
after flaming — behind the torch or outside the view. So the viewpoints here put the target at a
chosen pixel (:func:`aim_camera`) and are accepted only if the region projects inside the image and
clear of the torch's silhouette (:func:`region_clear`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import invert, look_at, transform_points

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]


def _rotation_between(a: Array, b: Array) -> Array:
    """The smallest rotation taking unit vector ``a`` onto unit vector ``b``."""
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # opposite: half a turn about any perpendicular axis
        p = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        p /= np.linalg.norm(p)
        return 2.0 * np.outer(p, p) - np.eye(3)
    k = v / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    ang = np.arctan2(s, c)
    return np.eye(3) + np.sin(ang) * K + (1.0 - np.cos(ang)) * (K @ K)


def aim_camera(
    eye: Array,
    target: Array,
    camera: PinholeCamera,
    pixel: tuple[float, float] | None = None,
    roll_rad: float = 0.0,
    up: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> Array:
    """``T_odom_cam`` of a camera at ``eye`` that sees ``target`` at ``pixel`` (None: the principal
    point), turned by ``roll_rad`` about the line of sight."""
    T = look_at(eye, target, up=up)
    if pixel is not None:
        r = camera.backproject(np.array([pixel], dtype=np.float64))[0]
        # rotate the camera so its ray through `pixel` is the one that was its optical axis
        Q = _rotation_between(r, np.array([0.0, 0.0, 1.0]))
        T = T.copy()
        T[:3, :3] = T[:3, :3] @ Q
    if roll_rad:
        d = np.asarray(target, dtype=np.float64) - np.asarray(eye, dtype=np.float64)
        d /= np.linalg.norm(d)
        c, s = np.cos(roll_rad), np.sin(roll_rad)
        K = np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]])
        Rd = np.eye(3) + s * K + (1.0 - c) * (K @ K)
        T = T.copy()
        T[:3, :3] = Rd @ T[:3, :3]
    return T


def disk_points(center: Array, radius_m: float, z: float, n_ring: int = 24) -> Array:
    """Points (N, 3) covering the horizontal disk of ``radius_m`` about ``center`` (x, y) at
    height ``z``: its centre and two rings (half and full radius)."""
    a = np.linspace(0.0, 2.0 * np.pi, n_ring, endpoint=False)
    ring = np.column_stack([np.cos(a), np.sin(a)])
    c = np.asarray(center, dtype=np.float64)[:2]
    xy = np.concatenate([c[None], c + 0.5 * radius_m * ring, c + radius_m * ring])
    return np.column_stack([xy, np.full(xy.shape[0], float(z))])


def region_clear(
    points_odom: Array,
    camera: PinholeCamera,
    T_odom_cam: Array,
    blocked: Mask | None = None,
    margin_px: float = 3.0,
) -> bool:
    """Whether every point projects inside the image (``margin_px`` from its border), in front of
    the camera, and off the ``blocked`` pixels (the torch's silhouette)."""
    P = transform_points(invert(T_odom_cam), np.asarray(points_odom, dtype=np.float64))
    if np.any(P[:, 2] <= 1e-3):
        return False
    uv = camera.project(P)
    if not np.all(camera.in_image(uv, margin_px=margin_px)):
        return False
    if blocked is None:
        return True
    ui = np.rint(uv[:, 0]).astype(int).clip(0, camera.width - 1)
    vi = np.rint(uv[:, 1]).astype(int).clip(0, camera.height - 1)
    return not bool(np.any(blocked[vi, ui]))


def free_pixel(blocked: Mask | None, camera: PinholeCamera) -> tuple[float, float]:
    """Where to put a target in the image: far from the blocked pixels and the border, and near the
    middle column (the point maximising that distance less half its offset from the middle)."""
    import cv2

    free = np.ones(camera.shape, dtype=np.uint8)
    if blocked is not None:
        free[blocked] = 0
    free[0, :] = free[-1, :] = 0
    free[:, 0] = free[:, -1] = 0
    dist = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    cols = np.arange(camera.width, dtype=np.float32)
    score = dist - 0.5 * np.abs(cols - np.float32(camera.cx))[None, :]
    v, u = np.unravel_index(int(np.argmax(score)), score.shape)
    return float(u), float(v)


def box_on_plane(
    bbox: tuple[float, float, float, float], camera: PinholeCamera, T_odom_cam: Array, z: float
) -> tuple[tuple[float, float], ...] | None:
    """The image box's corners carried onto the horizontal plane at height ``z`` (odom x, y)."""
    x0, y0, x1, y1 = bbox
    corners = np.array(
        [[x0 - 0.5, y0 - 0.5], [x1 - 0.5, y0 - 0.5], [x1 - 0.5, y1 - 0.5], [x0 - 0.5, y1 - 0.5]]
    )
    o = T_odom_cam[:3, 3]
    rays = camera.backproject(corners) @ T_odom_cam[:3, :3].T
    if np.any(rays[:, 2] > -1e-6):
        return None
    s = (z - o[2]) / rays[:, 2]
    pts = o + s[:, None] * rays
    return tuple((float(p[0]), float(p[1])) for p in pts)
