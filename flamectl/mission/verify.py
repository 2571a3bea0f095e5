"""Verification after flaming: the hot spot, reprojected into the RGB close-up, and the paper's metrics.

The post-flame thermal image is thresholded (ambient + ``delta_K``; ambient = the image median) and
the largest hot region kept. It is carried into the RGB view as the paper's Fig. 7 does, through
the depth: every RGB pixel with depth is back-projected to 3-D, mapped into the thermal camera
(``T_thermal_rgbd``) and projected; it is hot if it lands on a hot thermal pixel.

Metrics (Table II):

- ``precision`` = |hot ∩ box| / |hot|: the share of the flamed area inside the detected weed
  bounding box (0..1). With ``region_odom`` (the box carried onto the plane of the weed's top, as
  the aim planner uses it) it is measured on the ground, top-down: the hot RGB pixels' 3-D points,
  each weighted by its footprint on a horizontal surface (depth² over the cosine of the view's
  slant), inside the region in (x, y). Without it, over RGB
  pixels (``precision_image``, always reported too): that one is biased by the close-up's slant —
  hot ground between the leaves of a tall weed appears beside the canopy's image box.
- ``center_offset_cm``: the horizontal distance (in the odom frame's ground plane) between the weed
  centre (from localisation) and the hot spot's centre (the footprint-weighted mean 3-D point of the
  hot RGB pixels: an oblique view has more pixels per cm² on the near side).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import transform_points
from flamectl.mission.aim import polygon_depth
from flamectl.mission.detect import box_pixels

Mask = NDArray[np.bool_]
Array = NDArray[np.float64]


def hotspot_mask(
    temp_K: NDArray[np.floating],
    delta_K: float = 15.0,
    *,
    exclude: Mask | None = None,
    min_area_px: int = 2,
    keep: str = "largest",
) -> tuple[Mask, float]:
    """The hot spot of a thermal image: pixels hotter than ambient + ``delta_K``.

    Parameters
    ----------
    temp_K : ndarray (H, W)
    delta_K : float
        Rise above ambient (the image median) that counts as flamed.
    exclude : ndarray (H, W) bool or None
        Pixels never hot (e.g. the torch's burner head in view).
    keep : "largest" | "all"
        Keep only the largest connected hot region (a flamed patch is one region) or all of them.

    Returns
    -------
    mask : ndarray (H, W) bool
    threshold_K : float
    """
    t = np.asarray(temp_K, dtype=np.float32)
    valid = np.isfinite(t) if exclude is None else np.isfinite(t) & ~exclude
    ambient = float(np.median(t[valid])) if np.any(valid) else float(np.nanmedian(t))
    thr = ambient + float(delta_K)
    hot = (t > thr) & valid
    n, labels, stats, _ = cv2.connectedComponentsWithStats(hot.astype(np.uint8), connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA] if n > 1 else np.zeros(0, dtype=int)
    if areas.size == 0:
        return np.zeros_like(hot), thr
    if keep == "largest":
        best = int(np.argmax(areas)) + 1
        return (labels == best) if areas[best - 1] >= min_area_px else np.zeros_like(hot), thr
    ok = np.flatnonzero(areas >= min_area_px) + 1
    return np.isin(labels, ok), thr


def rgbd_points(depth_m: NDArray[np.floating], camera: PinholeCamera) -> tuple[Array, Mask]:
    """3-D points (H, W, 3) in the RGB-D camera frame from a z-depth image, and the valid mask."""
    d = np.asarray(depth_m, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    rays = camera.pixel_rays  # unit rays
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(valid, d / rays[..., 2], 0.0)
    return rays * scale[..., None], valid


def top_down_area(
    depth_m: NDArray[np.floating], rays_cam: Array, T_odom_cam: Array, min_cos: float = 0.2
) -> Array:
    """Relative ground area (seen from above) each pixel covers, for pixels of z-depth ``depth_m``
    (N,) and unit rays (N, 3) in the camera frame, taking the surface as horizontal: the pixel's
    solid angle (∝ cos³ of its off-axis angle) times its range squared, over the cosine between
    the ray and the vertical (at least ``min_cos``)."""
    r = np.asarray(rays_cam, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(depth_m, dtype=np.float64).reshape(-1)
    vz = np.abs(r @ np.asarray(T_odom_cam, dtype=np.float64)[2, :3])
    return d * d * r[:, 2] / np.maximum(vz, min_cos)


def reproject_mask(
    mask_thermal: Mask,
    thermal: PinholeCamera,
    depth_m: NDArray[np.floating],
    rgb: PinholeCamera,
    T_thermal_rgbd: Array,
    occlusion_tol_m: float | None = 0.02,
) -> Mask:
    """The thermal mask seen in the RGB view: RGB pixels whose 3-D point projects onto a set pixel
    and is the surface the thermal camera sees there (not hidden behind a nearer one, e.g. soil
    behind a leaf: a z-buffer of the RGB-D points in the thermal view, ``occlusion_tol_m`` plus 3 %
    of the depth deep; None: no occlusion test)."""
    P, valid = rgbd_points(depth_m, rgb)
    out = np.zeros(rgb.shape, dtype=bool)
    if not np.any(valid) or not np.any(mask_thermal):
        return out
    pts = P[valid]
    Pt = transform_points(T_thermal_rgbd, pts)
    uv = thermal.project(Pt)
    inside = thermal.in_image(uv) & (Pt[:, 2] > 1e-3)
    hit = np.zeros(pts.shape[0], dtype=bool)
    ui = np.rint(uv[inside, 0]).astype(int).clip(0, thermal.width - 1)
    vi = np.rint(uv[inside, 1]).astype(int).clip(0, thermal.height - 1)
    h = mask_thermal[vi, ui]
    if occlusion_tol_m is not None:
        z = Pt[inside, 2]
        zbuf = np.full(mask_thermal.shape, np.inf)
        np.minimum.at(zbuf, (vi, ui), z)
        h &= z <= zbuf[vi, ui] + occlusion_tol_m + 0.03 * z
    hit[inside] = h
    out[valid] = hit
    return out


@dataclass(frozen=True)
class VerifyResult:
    """The verification of one trial.

    ``precision`` 0..1 (None without a hot spot); ``hotspot_center`` (u, v) in the RGB image;
    centres in odom metres; ``hot_px`` / ``hot_in_box_px``: RGB pixel counts.
    """

    precision: float | None
    center_offset_cm: float | None
    hotspot_center: tuple[float, float] | None
    hotspot_center_odom: tuple[float, float, float] | None
    hot_px: int
    hot_in_box_px: int
    threshold_K: float
    precision_image: float | None = None

    def to_record(self) -> dict[str, object]:
        return {
            "precision": self.precision,
            "center_offset_cm": self.center_offset_cm,
            "hotspot_center": list(self.hotspot_center) if self.hotspot_center else None,
            "hotspot_center_odom": list(self.hotspot_center_odom)
            if self.hotspot_center_odom
            else None,
            "hot_px": self.hot_px,
            "hot_in_box_px": self.hot_in_box_px,
            "threshold_K": self.threshold_K,
            "precision_image": self.precision_image,
        }


def precision_in_box(
    hot_rgb: Mask, bbox: tuple[float, float, float, float]
) -> tuple[float | None, int, int]:
    """|hot ∩ box| / |hot| (None if nothing is hot), with both counts."""
    n_hot = int(np.count_nonzero(hot_rgb))
    x0, y0, x1, y1 = box_pixels(bbox, hot_rgb.shape)
    n_in = int(np.count_nonzero(hot_rgb[y0:y1, x0:x1]))
    return (n_in / n_hot if n_hot else None), n_hot, n_in


def evaluate(
    hot_rgb: Mask,
    bbox: tuple[float, float, float, float],
    depth_m: NDArray[np.floating],
    rgb: PinholeCamera,
    T_odom_rgbd: Array,
    weed_center_odom: Array,
    threshold_K: float = float("nan"),
    region_odom: ArrayLike | None = None,
) -> VerifyResult:
    """The paper's two metrics for a hot-spot mask in the RGB view (see the module docstring)."""
    prec_img, n_hot, n_in = precision_in_box(hot_rgb, bbox)
    if n_hot == 0:
        return VerifyResult(None, None, None, None, 0, 0, threshold_K)
    v, u = np.nonzero(hot_rgb)
    center_px = (float(np.mean(u)), float(np.mean(v)))
    P, valid = rgbd_points(depth_m, rgb)
    sel = hot_rgb & valid
    if not np.any(sel):
        return VerifyResult(prec_img, None, center_px, None, n_hot, n_in, threshold_K, prec_img)
    X = transform_points(T_odom_rgbd, P[sel])
    # a pixel's footprint on the (horizontal) surface: depth², and more for a slanting view
    wgt = top_down_area(
        np.asarray(depth_m, dtype=np.float64)[sel], rgb.pixel_rays[sel], T_odom_rgbd
    )
    c_odom = (X * wgt[:, None]).sum(axis=0) / wgt.sum()
    w = np.asarray(weed_center_odom, dtype=np.float64)
    offset_cm = float(np.linalg.norm(c_odom[:2] - w[:2]) * 100.0)
    prec = prec_img
    if region_odom is not None:
        inside = polygon_depth(X[:, :2], np.asarray(region_odom, dtype=np.float64)) >= 0.0
        prec = float(wgt[inside].sum() / wgt.sum())
    return VerifyResult(
        prec,
        offset_cm,
        center_px,
        (float(c_odom[0]), float(c_odom[1]), float(c_odom[2])),
        n_hot,
        n_in,
        threshold_K,
        prec_img,
    )


def overlay(
    color_bgr: NDArray[np.uint8], hot_rgb: Mask, bbox: tuple[float, float, float, float] | None
) -> NDArray[np.uint8]:
    """The paper's Fig. 7: the close-up with the hot spot in red and the weed box in green."""
    img = np.asarray(color_bgr, dtype=np.uint8).copy()
    red = np.zeros_like(img)
    red[..., 2] = 255
    img[hot_rgb] = (0.45 * img[hot_rgb] + 0.55 * red[hot_rgb]).astype(np.uint8)
    if bbox is not None:
        x0, y0, x1, y1 = box_pixels(bbox, hot_rgb.shape)
        cv2.rectangle(img, (x0, y0), (max(x1 - 1, x0), max(y1 - 1, y0)), (0, 255, 0), 2)
    return img
