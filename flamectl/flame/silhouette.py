"""Observed silhouettes: threshold, burner mask, flame components, boundary points, centroid.

Per view: pixels above the threshold are the raw silhouette (what the spec scores against). The
burner head (a cylinder behind the nozzle, from the known nozzle geometry) is hot but not flame:
its silhouette is *ignored* (neither flame nor background) in the search. Of the rest, the flame
is the component nearest the projected nozzle, plus pieces within ``neck_gap_px`` of it (a cooler
neck can split the flame); other pieces (a hot spot on the ground) are dropped. Boundary points are
the flame contour's pixels that are neither on the image border nor next to the burner mask: only
they are true flame boundary.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np
from numpy.typing import NDArray

from flamectl.flame import frame_jit
from flamectl.flame.grids import even_indices
from flamectl.flame.outline import render_cylinder
from flamectl.flame.params import FitParams
from flamectl.flame.raster import Mask
from flamectl.geometry.camera import PinholeCamera

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class ViewObservation:
    """One view, ready for fitting.

    Attributes
    ----------
    camera : PinholeCamera
    T_cam_nozzle : ndarray (4, 4)
    raw : (H, W) bool — pixels above threshold (the spec's observed silhouette).
    flame : (H, W) bool — the flame's component(s), burner removed.
    ignore : (H, W) bool — the burner head's (dilated) silhouette.
    boundary_px : ndarray (M, 2) — flame boundary pixels (u, v), border/burner edges removed.
    centroid_px : ndarray (2,) or None — centre of the flame area (distorted pixels).
    nozzle_px : ndarray (2,) — projection of the nozzle (may be outside the image or NaN).
    border_cut : bool — the flame touches the image border (its centroid is biased).
    outline_px : ndarray (K, 2) int or None — every pixel (u, v) of the flame's outer contours,
        before the border/burner filtering (the flame's extreme points lie on it).
    """

    camera: PinholeCamera
    T_cam_nozzle: Array
    raw: Mask
    flame: Mask
    ignore: Mask
    boundary_px: Array
    centroid_px: Array | None
    nozzle_px: Array
    border_cut: bool
    outline_px: NDArray[np.int64] | None = None

    @cached_property
    def rays(self) -> tuple[Array, Array]:
        """The boundary pixels' rays in {H}: camera centre (3,) and unit directions (M, 3),
        C-contiguous (computed once: the width stage reads them several times per frame)."""
        o, d = self.camera.pixel_rays_in(self.T_cam_nozzle, self.boundary_px)  # whole pixels
        return (
            np.ascontiguousarray(o, dtype=np.float64),
            np.ascontiguousarray(d, dtype=np.float64).reshape(-1, 3),
        )

    def farthest_flame_px(self, from_px: Array) -> Array:
        """The flame pixel (u, v) farthest from ``from_px`` (2,), as (1, 2) floats: the first in
        ``np.nonzero``'s row-major order among the farthest, as ``argmax`` over all flame pixels
        gives. A farthest pixel is a vertex of the flame's convex hull (the squared distance is
        strictly convex), hence on an outer contour: only :attr:`outline_px` is searched."""
        if self.outline_px is None or self.outline_px.shape[0] == 0:
            vv, uu = np.nonzero(self.flame)
        else:
            uu, vv = self.outline_px[:, 0], self.outline_px[:, 1]
        d2 = (uu - from_px[0]) ** 2 + (vv - from_px[1]) ** 2
        ties = np.flatnonzero(d2 == d2.max())
        k = int(ties[np.argmin(vv[ties] * (int(uu.max()) + 1) + uu[ties])])  # first row-major
        return np.array([[uu[k], vv[k]]], dtype=np.float64)

    @property
    def valid(self) -> Mask:
        """Pixels that count in the objective."""
        return np.asarray(~self.ignore, dtype=np.bool_)


_BURNER_CACHE: OrderedDict[tuple[object, ...], tuple[PinholeCamera, Mask, Mask, Array]] = (
    OrderedDict()
)
_BURNER_CACHE_SIZE = 8


def burner_mask(camera: PinholeCamera, T_cam_nozzle: Array, params: FitParams) -> Mask:
    """The burner head's silhouette (dilated by ``burner_margin_px``).

    Cached by camera and pose (a camera rigidly mounted on the torch sees the same mask in every
    frame); the caller gets a fresh copy."""
    return _burner(camera, T_cam_nozzle, params)[0].copy()


def _burner(
    camera: PinholeCamera, T_cam_nozzle: Array, params: FitParams
) -> tuple[Mask, Mask, Array]:
    """The cached (read-only) burner mask, its 3 × 3 dilation (the pixels next to it, whose
    contour points are not flame boundary) and the nozzle's pixel (2,) (NaN if behind): all
    functions of the camera and its pose only."""
    T = np.ascontiguousarray(T_cam_nozzle, dtype=np.float64)
    key = (
        id(camera),
        T.tobytes(),
        params.burner_radius_m,
        params.burner_length_m,
        params.burner_margin_px,
    )
    hit = _BURNER_CACHE.get(key)
    if hit is not None and hit[0] is camera:
        _BURNER_CACHE.move_to_end(key)
        return hit[1], hit[2], hit[3]
    m = _burner_mask(camera, T, params)
    near = cv2.dilate(m.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    nozzle = camera.project_from(T, np.zeros((1, 3)))[0]
    for a in (m, near, nozzle):
        a.setflags(write=False)
    _BURNER_CACHE[key] = (camera, m, near, nozzle)
    while len(_BURNER_CACHE) > _BURNER_CACHE_SIZE:
        _BURNER_CACHE.popitem(last=False)
    return m, near, nozzle


def _burner_mask(camera: PinholeCamera, T_cam_nozzle: Array, params: FitParams) -> Mask:
    m = render_cylinder(
        params.burner_radius_m, -params.burner_length_m, 0.0, camera, T_cam_nozzle, scale=1
    )
    if params.burner_margin_px > 0 and m.any():
        k = 2 * params.burner_margin_px + 1
        m = cv2.dilate(m.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
    return m


def select_flame(
    candidate: Mask, nozzle_px: Array, params: FitParams, ignore: Mask | None = None
) -> Mask:
    """The flame's components of ``candidate``: nearest the nozzle (or touching the burner mask,
    which hides the nozzle), grown by pieces within ``neck_gap_px``."""
    # the labels of connectedComponentsWithStats (same default algorithm), without its stats
    # pass: only the areas are used, and a bincount gives them at a fraction of the cost
    n, labels = cv2.connectedComponents(candidate.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros_like(candidate)
    if frame_jit.available() and labels.dtype == np.int32 and labels.ndim == 2:
        area = frame_jit.label_areas(np.asarray(labels, dtype=np.int32), n)
    else:
        area = np.bincount(labels.reshape(-1), minlength=n)
    big = [i for i in range(1, n) if area[i] >= params.min_component_px]
    if not big:
        return np.zeros_like(candidate)
    if len(big) == 1:  # the nearest and the only piece to grow by: no distances needed
        return np.asarray(labels == big[0], dtype=np.bool_)
    h, w = candidate.shape
    if np.all(np.isfinite(nozzle_px)):
        # distance of every pixel to the nozzle point, clipped to the image
        target = np.zeros((h, w), np.uint8)
        uu = min(max(round(float(nozzle_px[0])), 0), w - 1)
        vv = min(max(round(float(nozzle_px[1])), 0), h - 1)
        target[vv, uu] = 1
        if ignore is not None:
            target[ignore] = 1  # the burner hides the nozzle: its mask is "at the nozzle"
        dist = cv2.distanceTransform(1 - target, cv2.DIST_L2, 3)
        if not (0 <= nozzle_px[0] < w and 0 <= nozzle_px[1] < h):
            off = float(np.hypot(nozzle_px[0] - uu, nozzle_px[1] - vv))
            dist = dist + off
        seed = min(big, key=lambda i: float(dist[labels == i].min()))
    else:
        seed = max(big, key=lambda i: int(area[i]))
    keep = labels == seed
    if params.neck_gap_px > 0:
        k = 2 * params.neck_gap_px + 1
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        chosen = {seed}
        while True:
            grown = cv2.dilate(keep.astype(np.uint8), kernel).astype(bool)
            touch = set(np.unique(labels[grown & (labels > 0)]).tolist()) & set(big)
            new = touch - chosen
            if not new:
                break
            chosen |= new
            keep = np.isin(labels, list(chosen))
    return np.asarray(keep, dtype=np.bool_)


def observe(
    temp_K: NDArray[np.floating],
    camera: PinholeCamera,
    T_cam_nozzle: Array,
    threshold_K: float,
    params: FitParams,
) -> ViewObservation:
    """Silhouettes, boundary points and centroid of one view (temperatures in Kelvin)."""
    raw = np.asarray(temp_K > threshold_K, dtype=np.bool_)
    ignore_ro, near_burner, nozzle_ro = _burner(camera, T_cam_nozzle, params)
    ignore = ignore_ro.copy()  # the observation's own (callers may edit theirs)
    nozzle = nozzle_ro.copy()
    flame = select_flame(raw & ~ignore, nozzle, params, ignore)
    h, w = raw.shape
    boundary = np.zeros((0, 2))
    centroid = None
    border_cut = False
    outline = None
    if flame.any():
        flame_u8 = flame.astype(np.uint8)
        contours, _ = cv2.findContours(flame_u8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        pts = np.concatenate([c.reshape(-1, 2) for c in contours]).astype(np.int64)
        outline = pts
        on_border = (
            (pts[:, 0] <= 0) | (pts[:, 0] >= w - 1) | (pts[:, 1] <= 0) | (pts[:, 1] >= h - 1)
        )
        border_cut = bool(on_border.any())
        ok = ~on_border & ~near_burner[pts[:, 1], pts[:, 0]]
        pts = pts[ok]
        if pts.shape[0] > params.max_boundary_points:
            pts = pts[even_indices(0, pts.shape[0] - 1, params.max_boundary_points)]
        boundary = pts.astype(np.float64)
        # the mean pixel (u, v): the pixel count and the sums of u and v are whole numbers
        # (exact), so one division gives what the mean of np.nonzero's indices gives, without
        # materialising them
        if frame_jit.available():
            n_px, su, sv = (int(x) for x in frame_jit.mask_sums(flame))
        else:
            mo = cv2.moments(flame_u8, binaryImage=True)
            n_px, su, sv = int(mo["m00"]), int(mo["m10"]), int(mo["m01"])
        centroid = np.array([su / n_px, sv / n_px])
    return ViewObservation(
        camera, T_cam_nozzle, raw, flame, ignore, boundary, centroid, nozzle, border_cut, outline
    )
