"""Rasterisation for the flame renderer: exact scan conversion of convex polygons into runs of a
flat row-major index, and each camera's ideal-pinhole raster (:class:`ViewRaster`).

The tube's silhouette (:mod:`.outline`) is a union of convex polygons on a camera's ideal-pinhole
raster; each real pixel reads the raster at its *undistorted* position (a precomputed index), so
lens distortion is exact to the raster's resolution and costs one gather.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.flame import frame_jit
from flamectl.geometry.camera import PinholeCamera

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]

NEAR_M = 1e-3  # points nearer the camera than this are clamped to it
CLIP = 1e6  # raster coordinates are clipped to ±this (finite polygons for huge outlines)


# --- exact convex-polygon scan conversion ------------------------------------------------------
#
# Pixel centres sit at integer raster coordinates. A pixel is in a polygon iff its centre is, with
# the half-open (top-left) rule for centres exactly on an edge: row y is covered iff
# y_min <= y < y_max, and on that row column x iff x_left <= x < x_right. So a 10 × 10 square with
# corners (0, 0) and (10, 10) covers exactly 100 pixels and polygons that tile the plane cover
# every pixel once. (cv2.fillConvexPoly also sets every pixel its edges touch: ~½ px too much.)
# Polygons become *runs* [start, stop) of a flat row-major index; unions and weighted sums of
# runs need no raster at all.


def scan_events(
    vertices: Array,
    counts: NDArray[np.int64],
    height: float,
    width: float,
    base: NDArray[np.int64],
    stride: int,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Scan-convert convex polygons into coverage events of a flat row-major index.

    Parameters
    ----------
    vertices : ndarray (M, 2)
        The polygons' vertices (x = column, y = row, raster coordinates), concatenated, each
        polygon's in clockwise order as seen in the image (y down), as ``cv2.convexHull`` gives.
    counts : ndarray (P,)
        Vertices per polygon (sum M).
    height, width : float
        Raster size (rows and columns are clipped to it).
    base : ndarray (P,) int
        Flat index of each polygon's raster pixel (0, 0).
    stride : int
        Flat index step per row (> width).

    Returns
    -------
    pos, sign : ndarray (K,)
        For every (polygon, covered row): +1 at the run's first column, −1 just past its last
        (possibly the same place); the cumulative sum of the signs in index order is the coverage.
    """
    M = vertices.shape[0]
    if M == 0:
        z = np.zeros(0, dtype=np.int64)
        return z, z
    ends = np.cumsum(counts)
    nxt = np.arange(1, M + 1)
    nxt[ends - 1] = ends - counts
    v = vertices.reshape(M, 2).astype(np.float64)
    x0 = v[:, 0]
    y0 = v[:, 1]
    dy = y0[nxt] - y0
    # rows y with y0 <= y < y1 (down: the right boundary of a clockwise polygon) or y1 <= y < y0
    ya = np.ceil(y0)
    np.maximum(ya, 0.0, out=ya)
    np.minimum(ya, height, out=ya)
    yb = ya[nxt]
    c = (yb - ya).astype(np.int64)
    sgn = 1 - 2 * (c > 0)
    np.abs(c, out=c)
    off = np.cumsum(c)
    total = int(off[-1])
    if total == 0:
        z = np.zeros(0, dtype=np.int64)
        return z, z
    off -= c
    slope = (x0[nxt] - x0) / (dy + (dy == 0.0))
    icpt = x0 - slope * y0  # x on the edge's line at row y: slope·y + icpt
    e = np.repeat(np.arange(M), c)
    row = np.arange(total, dtype=np.float64)
    row += (np.minimum(ya, yb) - off)[e]
    x = slope[e] * row
    x += icpt[e]
    np.ceil(x, out=x)
    np.maximum(x, 0.0, out=x)
    np.minimum(x, width, out=x)
    x += row * stride
    x += np.repeat(base.astype(np.float64), counts)[e]
    return x.astype(np.int64), sgn[e]


def _oriented(p: Array) -> Array:
    """``p`` (k, 2) in clockwise image order (reversed if counter-clockwise)."""
    x, y = p[:, 0], p[:, 1]
    x1 = np.concatenate((x[1:], x[:1]))  # np.roll(x, -1), without its generic-axis overhead
    y1 = np.concatenate((y[1:], y[:1]))
    area = float(np.sum(x * y1 - x1 * y))
    return p[::-1] if area < 0 else p


def fill_polygons(mask: NDArray[np.bool_], polygons: Sequence[ArrayLike]) -> NDArray[np.bool_]:
    """Set (in place, and return) the pixels of ``mask`` (H, W) whose centres are in any of the
    convex ``polygons`` ((k, 2) vertices in pixel coordinates, boundary order, either
    orientation). Pixel centres on an edge follow the half-open rule (see above)."""
    polys = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in polygons]
    polys = [_oriented(p) for p in polys if p.shape[0] > 0]
    if not polys:
        return mask
    h, w = mask.shape
    P = len(polys)
    if frame_jit.available():  # the same scan conversion in one compiled pass
        counts = np.array([p.shape[0] for p in polys], dtype=np.int64)
        mask |= frame_jit.fill_convex(np.ascontiguousarray(np.concatenate(polys)), counts, h, w)
        return mask
    pos, sign = scan_events(
        np.concatenate(polys),
        np.array([p.shape[0] for p in polys], dtype=np.int64),
        float(h),
        float(w),
        np.zeros(P, dtype=np.int64),
        w + 1,
    )
    flat = mask.reshape(-1)
    if pos.size:
        cov = np.cumsum(np.bincount(pos, weights=sign, minlength=h * (w + 1) + 1))
        flat |= (cov[: h * (w + 1)].reshape(h, w + 1)[:, :w] > 0.5).reshape(-1)
    return mask


class ViewRaster:
    """Per-camera precomputation for the renderer (cached per camera object and scale).

    The silhouette is scan-converted on an ideal-pinhole raster of ``scale`` raster pixels per
    pixel; each real pixel then reads the raster pixel nearest its *undistorted* position (a
    precomputed index), so lens distortion costs one gather.

    Attributes
    ----------
    camera : PinholeCamera
    scale : int
        Raster pixels per ideal pixel.
    origin : ndarray (2,)
        Ideal-pixel coordinates of raster pixel (0, 0).
    size : (rows, cols)
    index : ndarray (height*width,), int
        Flat raster index read by each real pixel.
    """

    def __init__(self, camera: PinholeCamera, scale: int = 2) -> None:
        self.camera = camera
        self.scale = int(scale)
        n = camera.pixel_normalised  # every pixel centre undistorted, row by row (cached)
        ideal = np.column_stack([camera.fx * n[:, 0] + camera.cx, camera.fy * n[:, 1] + camera.cy])
        lo = np.floor(ideal.min(axis=0)) - 2.0
        hi = np.ceil(ideal.max(axis=0)) + 2.0
        self.origin = lo
        self.size = (
            int((hi[1] - lo[1]) * scale) + 1,
            int((hi[0] - lo[0]) * scale) + 1,
        )  # rows, cols
        rc = np.rint((ideal - lo) * scale).astype(np.int64)
        self.index = rc[:, 1] * self.size[1] + rc[:, 0]
        # ideal pinhole → raster coordinates: x_r = f · x/z + c (pixel centres at integers)
        self.f = np.array([camera.fx, camera.fy]) * scale
        self.c = (np.array([camera.cx, camera.cy]) - lo) * scale

    def to_raster(self, points_in_cam: Array) -> Array:
        """Camera-frame points (..., 3), z clamped to the near plane → raster coordinates (..., 2)."""
        z = np.maximum(points_in_cam[..., 2], NEAR_M)
        out = points_in_cam[..., :2] / z[..., None] * self.f + self.c
        return np.asarray(np.clip(out, -CLIP, CLIP), dtype=np.float64)

    def read(self, raster: NDArray[np.bool_]) -> Mask:
        """The real image's mask from a raster mask (rows, cols)."""
        return np.asarray(raster.reshape(-1)[self.index], dtype=np.bool_).reshape(self.camera.shape)

    def weights(self, mask: Mask) -> Array:
        """Per raster pixel (rows, cols), how many pixels of ``mask`` (H, W) read it."""
        w = np.bincount(
            self.index,
            weights=mask.ravel().astype(np.float64),
            minlength=self.size[0] * self.size[1],
        )
        return np.asarray(w, dtype=np.float64).reshape(self.size)

    def render(self, polygons: Sequence[ArrayLike]) -> Mask:
        """Real-image mask of the union of convex polygons given in raster coordinates."""
        ras = np.zeros(self.size, dtype=np.bool_)
        fill_polygons(ras, polygons)
        return self.read(ras)


_RASTERS: weakref.WeakKeyDictionary[PinholeCamera, dict[int, ViewRaster]] = (
    weakref.WeakKeyDictionary()
)


def view_raster(camera: PinholeCamera, scale: int = 2) -> ViewRaster:
    """The (cached) raster of ``camera`` at ``scale`` raster pixels per pixel."""
    per = _RASTERS.setdefault(camera, {})
    if scale not in per:
        per[scale] = ViewRaster(camera, scale)
    return per[scale]
