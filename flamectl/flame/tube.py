"""The flame volume as a tube on a polyline, and its exact, fast silhouette renderer.

The tube of the spec (``shared/spec/capture-format.md``): centre points ``center`` (N, 3) in {H}
and radii ``radius`` (N,); the union of the truncated cones (convex hulls of consecutive balls)
along the polyline, the first segment cut flat by the plane through ``center[0]`` perpendicular to
it, the tip end round.

Rendering uses that each piece is convex: a pixel is in the silhouette iff its ray meets the tube,
iff the pixel's *undistorted* position lies in the perspective projection of some piece, which is
the convex hull of the projected outlines of its two balls (or of the cut disk). The hulls are
scan-converted exactly (pixel centres, half-open edges: :func:`scan_events`) into runs on an
ideal-pinhole raster; each real pixel reads the raster at its undistorted position (a precomputed
index), so lens distortion is exact to the raster's resolution and costs one gather. Objectives
score the runs directly against prefix sums of the observations (:meth:`ViewSet.union_sums`), so
the search never materialises an image.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.errors import GeometryError
from flamectl.flame import tube_jit
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.lines import polyline_length

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]

_OUTLINE_PTS = 12
# polygon of the same area as its circle
_AREA_SCALE = float(np.sqrt(2 * np.pi / (_OUTLINE_PTS * np.sin(2 * np.pi / _OUTLINE_PTS))))
_NEAR_M = 1e-3
_MIN_RAY_Z = 1e-3  # outline rays nearly parallel to the image plane are clamped (far off-image)
_CLIP = 1e6  # raster coordinates are clipped to ±this (finite polygons for huge outlines)


_PHI = np.linspace(0.0, 2 * np.pi, _OUTLINE_PTS, endpoint=False)
_COS = np.cos(_PHI)
_SIN = np.sin(_PHI)
# outline ray k = [1, s·cos φ_k, s·sin φ_k] @ [cos θ·a; sin θ·e1; sin θ·e2] (s: equal-area 12-gon)
_PHI_MAT = np.column_stack([np.ones(_OUTLINE_PTS), _AREA_SCALE * _COS, _AREA_SCALE * _SIN])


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
    area = float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))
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
        v, u = np.mgrid[0 : camera.height, 0 : camera.width]
        px = np.column_stack([u.ravel(), v.ravel()]).astype(np.float64)
        n = camera.undistort_points(px)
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
        z = np.maximum(points_in_cam[..., 2], _NEAR_M)
        out = points_in_cam[..., :2] / z[..., None] * self.f + self.c
        return np.asarray(np.clip(out, -_CLIP, _CLIP), dtype=np.float64)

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


def _cut_radius(r0: float, r1: float, seg_len: float) -> tuple[float, bool]:
    """Radius of the tube's cross-section at the cut plane, and whether the cut meets the cone.

    With sin φ = (r0 − r1) / l, the lateral cone touches ball 0 at axial offset r0 sin φ; if that
    is behind the plane (widening flame) the cut is a disk of radius r0 / cos φ, else the cut goes
    through ball 0's equator (radius r0) and ball 0's front hemisphere bulges out.
    """
    if seg_len <= abs(r0 - r1):
        return r0, False
    sin_phi = (r0 - r1) / seg_len
    if sin_phi <= 0:
        return r0 / float(np.sqrt(1 - sin_phi * sin_phi)), True
    return r0, False


class ViewSet:
    """Several views (rasters + poses) stacked for :func:`tube_runs`.

    The views' rasters are laid out one below the other in one flat row-major index of
    ``stride`` columns (every raster's width + 1): a run of any view is a range of that index, and
    per-view sums of per-pixel weights are differences of one prefix-sum table (:meth:`table`).
    """

    def __init__(self, rasters: Sequence[ViewRaster], T_cam_nozzle: Sequence[Array]) -> None:
        self.rasters = list(rasters)
        self.Rs = np.stack([np.asarray(T, dtype=np.float64)[:3, :3] for T in T_cam_nozzle])
        self.RsT = np.ascontiguousarray(self.Rs.transpose(0, 2, 1))
        self.ts = np.stack([np.asarray(T, dtype=np.float64)[:3, 3] for T in T_cam_nozzle])
        self.f = np.stack([ras.f for ras in self.rasters])  # (V, 2)
        self.c = np.stack([ras.c for ras in self.rasters])
        K = np.zeros((len(self.rasters), 3, 3))
        K[:, 0, 0] = self.f[:, 0]
        K[:, 1, 1] = self.f[:, 1]
        K[:, 0, 2] = self.c[:, 0]
        K[:, 1, 2] = self.c[:, 1]
        K[:, 2, 2] = 1.0
        self.KT = np.ascontiguousarray(K.transpose(0, 2, 1))  # raster K, transposed (V, 3, 3)
        self.RKT = self.RsT @ self.KT  # {H} → homogeneous raster coordinates: X @ RKT + tKT
        self.tKT = np.einsum("vk,vkj->vj", self.ts, self.KT)
        self.heights = np.array([ras.size[0] for ras in self.rasters], dtype=np.int64)
        self.widths = np.array([ras.size[1] for ras in self.rasters], dtype=np.int64)
        # every view gets a block of the same size (padding has no pixels): scalar clipping
        self.block_rows = float(self.heights.max())
        self.block_cols = float(self.widths.max())
        self.stride = int(self.widths.max()) + 1
        self.row_base = np.arange(len(self.rasters) + 1, dtype=np.int64) * int(self.heights.max())
        self.flat_base = self.row_base * self.stride  # (V + 1,)
        self.size = int(self.flat_base[-1])
        self._pixel_index: list[NDArray[np.int64]] | None = None
        self._jit_args: tuple[Any, ...] | None = None  # tube_jit's packed copy of the arrays

    def table(self, masks: Sequence[Mask]) -> Array:
        """Prefix sums (size + 1,) of per-raster-pixel counts of the real-image ``masks`` (one
        per view): the count of mask pixels reading the flat range [a, b) is ``T[b] − T[a]``."""
        if self._pixel_index is None:
            self._pixel_index = [
                self.flat_base[i]
                + (ras.index // ras.size[1]) * self.stride
                + (ras.index % ras.size[1])
                for i, ras in enumerate(self.rasters)
            ]
        idx = np.concatenate(
            [
                ix[np.asarray(m, dtype=np.bool_).reshape(-1)]
                for ix, m in zip(self._pixel_index, masks, strict=True)
            ]
        )
        out = np.zeros(self.size + 1)
        np.cumsum(np.bincount(idx, minlength=self.size), out=out[1:])
        return out

    def union_sums(
        self, pos: NDArray[np.int64], sign: NDArray[np.int64], tables: Sequence[Array] | Array
    ) -> list[list[float]]:
        """Per table (each a prefix-sum array of :meth:`table`; a 2-D array of them stacked is
        fastest) and view, the sum over the union of the events' runs: ``out[t][v]``."""
        nv = len(self.rasters)
        if pos.size == 0:
            return [[0.0] * nv for _ in tables]
        key = np.sort(pos * 2 + (sign > 0))  # by position; a −1 before a +1 at the same one
        p = key >> 1
        pc = np.empty(p.size + 1, dtype=np.bool_)
        pc[0] = False
        np.greater(np.cumsum((key & 1) * 2 - 1), 0, out=pc[1:])
        # the coverage turns positive (a union run starts) and back (it ends), alternately
        tr = p[np.flatnonzero(pc[1:] != pc[:-1])]
        starts = tr[0::2]
        split = np.empty(nv + 1, dtype=np.int64)
        split[0] = 0
        split[1:-1] = np.searchsorted(starts, self.flat_base[1:-1])
        split[-1] = starts.size
        tabs = tables if isinstance(tables, np.ndarray) else np.stack(tables)
        run = tabs[:, tr[1::2]]
        run -= tabs[:, starts]
        cs = np.zeros((run.shape[0], run.shape[1] + 1))
        np.cumsum(run, axis=1, out=cs[:, 1:])
        sums = cs[:, split[1:]] - cs[:, split[:-1]]
        out: list[list[float]] = sums.tolist()
        return out

    def masks(self, pos: NDArray[np.int64], sign: NDArray[np.int64]) -> list[Mask]:
        """The real-image masks of the events' union, one per view."""
        if pos.size:
            cov = np.cumsum(np.bincount(pos, weights=sign, minlength=self.size + 1))
            flat = cov[: self.size] > 0.5
        else:
            flat = np.zeros(self.size, dtype=np.bool_)
        return self.read(flat)

    def read(self, flat: Mask) -> list[Mask]:
        """The real-image masks (one per view) of a flat raster mask (size,)."""
        grid = flat.reshape(-1, self.stride)
        out = []
        for i, ras in enumerate(self.rasters):
            h, w = ras.size
            r0 = int(self.row_base[i])
            out.append(ras.read(np.ascontiguousarray(grid[r0 : r0 + h, :w])))
        return out


def _outline_basis(a: Array, st: Array) -> Array:
    """Per ball, the rows ``cos θ · a``, ``sin θ · e1``, ``sin θ · e2`` (shape ``a.shape + (3,)``)
    that map the unit circle's ``(1, cos φ, sin φ)`` to the rays grazing the ball: ``a`` is the
    centre's unit direction, ``sin θ = r / d``, ``e1 = a × x̂ / |…|`` (e1x = 0), ``e2 = a × e1``."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    M = np.empty(a.shape + (3,))
    np.multiply(a, np.sqrt(1.0 - st * st)[..., None], out=M[..., 0, :])
    ne = st / np.sqrt(ay * ay + az * az + 1e-300)
    e1y = az * ne
    e1z = ay * -ne
    M[..., 1, 0] = 0.0
    M[..., 1, 1] = e1y
    M[..., 1, 2] = e1z
    M[..., 2, 0] = ay * e1z - az * e1y
    M[..., 2, 1] = ax * -e1z
    M[..., 2, 2] = ax * e1y
    return M


def tube_polygons(
    center: Array, radius: Array, views: ViewSet
) -> tuple[list[NDArray[Any]], list[int]]:
    """The tube's convex pieces projected into every view: hull polygons (k, 1, 2) in raster
    coordinates (float32, clockwise as seen in the image) and each one's view index.

    A pixel's ray meets a convex piece iff its undistorted position is in the perspective image of
    the piece, the convex hull of the images of its balls' outlines (and of the cut disk's rim).
    A ball's image is outlined by the rays that graze it: ``cos θ · a + sin θ · (cos φ e1 + sin φ
    e2)`` with ``a`` its centre's direction, ``sin θ = r / d`` (a 12-gon of the outline's area).
    """
    nv = len(views.rasters)
    n = center.shape[0]
    r = np.asarray(radius, dtype=np.float64)
    C = center @ views.RsT
    C += views.ts[:, None, :]  # (V, N, 3)
    d2 = (C * C).sum(axis=-1)
    inv = 1.0 / np.sqrt(d2)
    st = r * inv  # sin θ
    inside = st >= 1.0 - 1e-9  # the camera is in the ball: it sees nothing but flame
    any_inside = bool(inside.any())
    if any_inside:
        st[inside] = 0.0
    a = C * inv[..., None]
    M = _outline_basis(a, st)
    Q = _PHI_MAT @ (M @ views.KT[:, None])  # (V, N, m, 3): homogeneous raster coordinates
    out = (Q[..., :2] / np.maximum(Q[..., 2:], _MIN_RAY_Z)).astype(np.float32)  # (V, N, m, 2)
    # hull polygons are float32 (what cv2.convexHull returns for float32 points)
    polys: list[NDArray[Any]] = []
    pview: list[int] = []
    hull = cv2.convexHull
    if n == 1:
        for v in range(nv):
            polys.append(hull(out[v, 0]))
            pview.append(v)
    else:
        pairs = np.concatenate((out[:, 1:-1], out[:, 2:]), axis=2)  # segments 1 … n−2
        # the first segment: cut flat by the plane through center[0] perpendicular to it
        a0 = center[1] - center[0]
        seg0 = math.sqrt(float(a0 @ a0))
        if seg0 > 1e-12:
            rc, cone = _cut_radius(float(r[0]), float(r[1]), seg0)
            a0 = a0 / seg0
            ax0, ay0, az0 = float(a0[0]), float(a0[1]), float(a0[2])
            if abs(ax0) < 0.9:  # u1 = a0 × x̂
                u1x, u1y, u1z = 0.0, az0, -ay0
            else:  # u1 = a0 × ŷ
                u1x, u1y, u1z = -az0, 0.0, ax0
            nu = 1.0 / math.sqrt(u1x * u1x + u1y * u1y + u1z * u1z)
            u1 = np.array([u1x * nu, u1y * nu, u1z * nu])
            u2 = np.array(
                [ay0 * u1[2] - az0 * u1[1], az0 * u1[0] - ax0 * u1[2], ax0 * u1[1] - ay0 * u1[0]]
            )
            rim_H = center[0] + (rc * _AREA_SCALE) * (_COS[:, None] * u1 + _SIN[:, None] * u2)
            rim = rim_H @ views.RKT + views.tKT[:, None, :]  # (V, m, 3)
            rim_px = rim[..., :2] / np.maximum(rim[..., 2:], _NEAR_M)
            np.maximum(rim_px, -_CLIP, out=rim_px)
            np.minimum(rim_px, _CLIP, out=rim_px)
            rim_px = rim_px.astype(np.float32)
            if not cone:
                # ball 0's outline points in front of the cut: (P − C0) ∝ cos θ·ring − sin θ·a
                a0c = views.Rs @ a0  # (V, 3)
                s0 = st[:, 0]
                ring = (
                    (_PHI_MAT[:, 1:] / _AREA_SCALE)
                    @ M[:, 0, 1:]
                    / np.where(s0 > 0, s0, 1.0)[:, None, None]
                )  # (V, m, 3) unit ring
                ct0 = np.sqrt(1.0 - s0 * s0)
                front = (ring @ a0c[..., None])[..., 0] * ct0[:, None] >= (
                    s0 * np.einsum("vk,vk->v", a[:, 0], a0c)
                )[:, None]
            for v in range(nv):
                pts = [rim_px[v], out[v, 1]]
                if not cone and front[v].any():
                    pts.append(out[v, 0][front[v]])
                polys.append(hull(np.concatenate(pts)))
                pview.append(v)
                polys.extend([hull(p) for p in pairs[v]])
                pview.extend([v] * (n - 2))
        else:
            for v in range(nv):
                for i in range(n - 2):
                    polys.append(hull(pairs[v, i]))
                pview.extend([v] * (n - 2))
    if any_inside:
        for vi in np.nonzero(inside.any(axis=1))[0]:
            v = int(vi)
            hgt, wd = views.rasters[v].size
            rect = [[-1, -1], [wd + 1, -1], [wd + 1, hgt + 1], [-1, hgt + 1]]
            polys.append(np.array(rect, np.float32).reshape(4, 1, 2))
            pview.append(int(v))
    return polys, pview


def tube_runs(
    center: Array, radius: Array, views: ViewSet
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The tube's silhouette in every view as coverage events (pos, sign) of the ViewSet's flat
    index (:func:`scan_events`; the silhouette is where the coverage is positive). This is the
    search's hot loop."""
    polys, pview = tube_polygons(center, radius, views)
    return polys_to_runs(polys, pview, views)


def polys_to_runs(
    polys: Sequence[Array], pview: Sequence[int], views: ViewSet
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Coverage events (:func:`scan_events`) in the ViewSet's flat index of clockwise convex
    polygons (raster coordinates), each in view ``pview[i]``."""
    if not polys:
        z = np.zeros(0, dtype=np.int64)
        return z, z
    counts = np.array([p.shape[0] for p in polys], dtype=np.int64)
    pv = np.asarray(pview, dtype=np.int64)
    return scan_events(
        np.concatenate(polys),
        counts,
        views.block_rows,
        views.block_cols,
        views.flat_base[pv],
        views.stride,
    )


def render_views(center: Array, radius: Array, views: ViewSet, read: bool = True) -> list[Mask]:
    """Silhouettes (real-image masks) of one tube in several views at once (compiled when
    :mod:`.tube_jit` is available; N >= 2 balls)."""
    c = np.asarray(center, dtype=np.float64)
    if tube_jit.available() and c.ndim == 2 and c.shape[0] >= 2:
        flat = tube_jit.raster(c, np.asarray(radius, dtype=np.float64).reshape(-1), views)
        return views.read(flat) if read else []
    pos, sign = tube_runs(center, radius, views)
    return views.masks(pos, sign) if read else []


def render_silhouette(
    center: Array,
    radius: Array,
    camera: PinholeCamera,
    T_cam_nozzle: Array,
    scale: int = 2,
) -> Mask:
    """Silhouette (height, width) bool of the tube (``center`` (N, 3) in {H}, ``radius`` (N,)).

    A pixel is set iff its back-projected ray meets the tube (the paper's re-projected silhouette),
    judged at the pixel centre's undistorted position rounded to the raster (1/``scale`` px).
    """
    vs = ViewSet([view_raster(camera, scale)], [T_cam_nozzle])
    return render_views(
        np.asarray(center, dtype=np.float64), np.asarray(radius, dtype=np.float64), vs
    )[0]


def render_cylinder(
    radius_m: float,
    z0_m: float,
    z1_m: float,
    camera: PinholeCamera,
    T_cam_nozzle: Array,
    scale: int = 1,
) -> Mask:
    """Silhouette of the solid cylinder ``x²+y² ≤ r², z0 ≤ z ≤ z1`` in {H}, clipped at the near plane."""
    ras = view_raster(camera, scale)
    phi = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    ring = np.column_stack([radius_m * np.cos(phi), radius_m * np.sin(phi), np.zeros_like(phi)])
    a = ring + [0.0, 0.0, z0_m]
    b = ring + [0.0, 0.0, z1_m]
    R = T_cam_nozzle[:3, :3]
    t = T_cam_nozzle[:3, 3]
    A = a @ R.T + t
    B = b @ R.T + t
    near = 0.005
    za, zb = A[:, 2], B[:, 2]
    keep_a = za >= near
    keep_b = zb >= near
    cross = keep_a != keep_b
    s = np.where(cross, (near - za) / np.where(cross, zb - za, 1.0), 0.0)
    Xc = A + s[:, None] * (B - A)
    pts = np.concatenate([A[keep_a], B[keep_b], Xc[cross]])
    if pts.shape[0] < 3:
        return np.zeros(camera.shape, dtype=bool)
    hull = cv2.convexHull(ras.to_raster(pts).astype(np.float32))
    return ras.render([hull.reshape(-1, 2)])


def _round_cone_sdf(P: Array, a: Array, b: Array, r1: float, r2: float) -> Array:
    """Exact signed distance of points P (N, 3) to the convex hull of balls (a, r1), (b, r2)."""
    ba = b - a
    l2 = float(ba @ ba)
    if l2 <= (r1 - r2) ** 2 * (1 + 1e-12):  # one ball contains the other
        da = np.linalg.norm(P - a, axis=1) - r1
        db = np.linalg.norm(P - b, axis=1) - r2
        return np.asarray(np.minimum(da, db), dtype=np.float64)
    rr = r1 - r2
    a2 = l2 - rr * rr
    il2 = 1.0 / l2
    pa = P - a
    y = pa @ ba
    z = y - l2
    q = pa * l2 - y[:, None] * ba
    x2 = np.sum(q * q, axis=1)
    y2 = y * y * l2
    z2 = z * z * l2
    k = np.sign(rr) * rr * rr * x2
    d_mid = (np.sqrt(x2 * a2 * il2) + y * rr) * il2 - r1
    d_b = np.sqrt(x2 + z2) * il2 - r2
    d_a = np.sqrt(x2 + y2) * il2 - r1
    out = np.where(np.sign(y) * a2 * y2 < k, d_a, d_mid)
    out = np.where(np.sign(z) * a2 * z2 > k, d_b, out)
    return np.asarray(out, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class Tube:
    """The spec's tube. ``center`` (N, 3) in {H} (m), ``radius`` (N,) (m), N ≥ 2."""

    center: Array
    radius: Array

    def __post_init__(self) -> None:
        c = np.asarray(self.center, dtype=np.float64)
        r = np.asarray(self.radius, dtype=np.float64).reshape(-1)
        if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 2 or r.shape != (c.shape[0],):
            msg = (
                f"Tube: center must be (N, 3) with N >= 2 and radius (N,), got {c.shape}, {r.shape}"
            )
            raise GeometryError(msg)
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(r))) or np.any(r < 0):
            msg = "Tube: center and radius must be finite, radius >= 0"
            raise GeometryError(msg)
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "radius", r)

    @property
    def length_m(self) -> float:
        """Length (m) of the centre line."""
        return polyline_length(self.center)

    def sdf(self, points: ArrayLike) -> Array:
        """Signed distance F(X) (m) of points (N, 3) in {H}: < 0 inside, 0 on the surface.

        Exact for each piece; the union's distance is the minimum (exact outside, a bound inside).
        """
        P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        c, r = self.center, self.radius
        axis0 = c[1] - c[0]
        n0 = float(np.linalg.norm(axis0))
        d = _round_cone_sdf(P, c[0], c[1], float(r[0]), float(r[1]))
        if n0 > 0:
            d = np.maximum(d, -((P - c[0]) @ (axis0 / n0)))
        for i in range(1, c.shape[0] - 1):
            d = np.minimum(d, _round_cone_sdf(P, c[i], c[i + 1], float(r[i]), float(r[i + 1])))
        return d

    def contains(self, points: ArrayLike) -> Mask:
        """Whether points (N, 3) in {H} are in the tube (F ≤ 0)."""
        return np.asarray(self.sdf(points) <= 0.0, dtype=np.bool_)

    def bounds(self) -> tuple[Array, Array]:
        """Axis-aligned bounding box (lo (3,), hi (3,)) in {H}."""
        lo = np.min(self.center - self.radius[:, None], axis=0)
        hi = np.max(self.center + self.radius[:, None], axis=0)
        return lo, hi

    def silhouette(self, camera: PinholeCamera, T_cam_nozzle: ArrayLike, scale: int = 2) -> Mask:
        """Boolean mask (height, width): pixels whose ray meets the tube (distortion included)."""
        return render_silhouette(
            self.center, self.radius, camera, np.asarray(T_cam_nozzle, dtype=np.float64), scale
        )

    def voxelize(self, origin: ArrayLike, voxel: float, shape: tuple[int, int, int]) -> Mask:
        """Occupancy of a lattice: voxel (i, j, k) centred at ``origin + voxel·(i, j, k)`` in {H}.

        Returns a bool array of ``shape`` (axes X_H, Y_H, Z_H), True where the centre is in the tube.
        """
        o = np.asarray(origin, dtype=np.float64).reshape(3)
        out = np.zeros(shape, dtype=bool)
        lo, hi = self.bounds()
        i0 = np.maximum(np.floor((lo - o) / voxel).astype(int), 0)
        i1 = np.minimum(np.ceil((hi - o) / voxel).astype(int) + 1, np.asarray(shape))
        if np.any(i1 <= i0):
            return out
        axes = [o[k] + voxel * np.arange(i0[k], i1[k]) for k in range(3)]
        X, Y, Z = np.meshgrid(*axes, indexing="ij")
        P = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
        inside = self.contains(P).reshape(X.shape)
        out[i0[0] : i1[0], i0[1] : i1[1], i0[2] : i1[2]] = inside
        return out


# --- batched scoring: many candidate tubes per numpy pass ---------------------------------------
#
# The search scores candidates in batches. Each piece's convex hull is approximated from inside by
# its support points in ``_HULL_DIRS`` fixed directions (the point set's extreme point along each
# direction, in angular order: a convex polygon whose vertices are hull vertices, clockwise in the
# image since y points down); scan conversion and the union sums are exact w.r.t. that polygon.

_HULL_DIRS = 32
_HULL_THETA = np.linspace(0.0, 2 * np.pi, _HULL_DIRS, endpoint=False)
_HULL_DT = np.column_stack([np.cos(_HULL_THETA), np.sin(_HULL_THETA)])  # (J, 2)


def _support_polygons(pts: Array) -> Array:
    """Support-point polygons (..., J, 2) of point sets (..., m, 2)."""
    dots = _HULL_DT @ np.swapaxes(pts, -1, -2)  # (..., J, m)
    idx = dots.argmax(axis=-1)  # (..., J)
    m = pts.shape[-2]
    flat = pts.reshape(-1, 2)
    idx += (np.arange(flat.shape[0] // m, dtype=np.intp) * m).reshape(idx.shape[:-1] + (1,))
    out: Array = flat[idx]
    return out


def tube_runs_batch(
    centers: Array, radii: Array, views: ViewSet
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
    """Coverage events of ``K`` tubes (``centers`` (K, N, 3), ``radii`` (K, N), N >= 2) in every
    view; candidate k's events are offset by ``k · views.size``. ``ok`` (K,) is False for the
    candidates this path does not handle (a camera inside a ball, a degenerate first segment):
    their events are empty and they must be scored by :func:`tube_runs`."""
    n = centers.shape[1]
    nv = len(views.rasters)
    r = np.asarray(radii, dtype=np.float64)
    C = np.einsum("knj,vij->kvni", centers, views.Rs)
    C += views.ts[None, :, None, :]  # (K, V, N, 3)
    inv = 1.0 / np.sqrt((C * C).sum(axis=-1))
    st = r[:, None, :] * inv  # (K, V, N)
    inside = st >= 1.0 - 1e-9
    a0 = centers[:, 1] - centers[:, 0]  # (K, 3)
    seg0 = np.sqrt((a0 * a0).sum(axis=-1))
    ok = ~inside.any(axis=(1, 2)) & (seg0 > 1e-12)
    st[inside] = 0.0
    a = C * inv[..., None]
    M = _outline_basis(a, st)
    Q = _PHI_MAT @ (M @ views.KT[None, :, None])  # (K, V, N, m, 3)
    out = Q[..., :2] / np.maximum(Q[..., 2:], _MIN_RAY_Z)  # (K, V, N, m, 2)
    # the first segment: cut disk rim, ball 1's outline, ball 0's outline in front of the cut
    r0, r1 = r[:, 0], r[:, 1]
    seg0s = np.where(seg0 > 1e-12, seg0, 1.0)
    sin_phi = (r0 - r1) / seg0s
    cone = (seg0 > np.abs(r0 - r1)) & (sin_phi <= 0)
    rc = np.where(cone, r0 / np.sqrt(np.maximum(1 - sin_phi * sin_phi, 1e-300)), r0)
    a0 = a0 / seg0s[:, None]
    ax0, ay0, az0 = a0[:, 0], a0[:, 1], a0[:, 2]
    use_x = np.abs(ax0) < 0.9
    zero = np.zeros_like(ax0)
    u1 = np.where(
        use_x[:, None],
        np.column_stack([zero, az0, -ay0]),
        np.column_stack([-az0, zero, ax0]),
    )
    u1 /= np.sqrt((u1 * u1).sum(axis=-1))[:, None]
    u2 = np.column_stack(
        [
            ay0 * u1[:, 2] - az0 * u1[:, 1],
            az0 * u1[:, 0] - ax0 * u1[:, 2],
            ax0 * u1[:, 1] - ay0 * u1[:, 0],
        ]
    )
    rim_H = centers[:, 0, None, :] + (rc * _AREA_SCALE)[:, None, None] * (
        _COS[None, :, None] * u1[:, None, :] + _SIN[None, :, None] * u2[:, None, :]
    )  # (K, m, 3)
    rim = np.einsum("kmj,vji->kvmi", rim_H, views.RKT) + views.tKT[None, :, None, :]
    rim_px = rim[..., :2] / np.maximum(rim[..., 2:], _NEAR_M)
    np.clip(rim_px, -_CLIP, _CLIP, out=rim_px)
    a0c = np.einsum("vij,kj->kvi", views.Rs, a0)  # (K, V, 3)
    s0 = st[:, :, 0]
    ring = (
        (_PHI_MAT[:, 1:] / _AREA_SCALE)
        @ M[:, :, 0, 1:]
        / np.where(s0 > 0, s0, 1.0)[..., None, None]
    )  # (K, V, m, 3)
    ct0 = np.sqrt(1.0 - s0 * s0)
    front = (ring @ a0c[..., None])[..., 0] * ct0[..., None] >= (
        s0 * np.einsum("kvi,kvi->kv", a[:, :, 0], a0c)
    )[..., None]
    front &= ~cone[:, None, None]
    ball0 = np.where(front[..., None], out[:, :, 0], out[:, :, 1, :1])
    first = np.concatenate((rim_px, out[:, :, 1], ball0), axis=2)  # (K, V, 3m, 2)
    polys0 = _support_polygons(first)[:, :, None]  # (K, V, 1, J, 2)
    if n > 2:
        pairs = np.concatenate((out[:, :, 1:-1], out[:, :, 2:]), axis=3)  # (K, V, n-2, 2m, 2)
        polys = np.concatenate((polys0, _support_polygons(pairs)), axis=2)
    else:
        polys = polys0
    polys = polys[ok]  # (K', V, S, J, 2)
    S = polys.shape[2]
    kk = np.flatnonzero(ok)
    base = (kk[:, None, None] * views.size + views.flat_base[None, :nv, None]) + np.zeros(
        (1, 1, S), dtype=np.int64
    )
    P = base.size
    pos, sign = scan_events(
        polys.reshape(-1, 2),
        np.full(P, _HULL_DIRS, dtype=np.int64),
        views.block_rows,
        views.block_cols,
        base.reshape(-1),
        views.stride,
    )
    return pos, sign, ok


def union_sums_batch(
    views: ViewSet, pos: NDArray[np.int64], sign: NDArray[np.int64], tables: Array, K: int
) -> Array:
    """Per table, candidate and view (``out[t, k, v]``), the sum over the union of candidate k's
    events (offset by ``k · views.size``, as :func:`tube_runs_batch` gives)."""
    nv = len(views.rasters)
    T = tables.shape[0]
    if pos.size == 0:
        return np.zeros((T, K, nv))
    key = np.sort(pos * 2 + (sign > 0))
    p = key >> 1
    pc = np.empty(p.size + 1, dtype=np.bool_)
    pc[0] = False
    np.greater(np.cumsum((key & 1) * 2 - 1), 0, out=pc[1:])
    tr = p[np.flatnonzero(pc[1:] != pc[:-1])]
    starts = tr[0::2]
    bounds = (
        np.arange(K, dtype=np.int64)[:, None] * views.size + views.flat_base[None, :nv]
    ).ravel()
    split = np.empty(K * nv + 1, dtype=np.int64)
    split[:-1] = np.searchsorted(starts, bounds)
    split[-1] = starts.size
    loc = tr % views.size
    run = tables[:, loc[1::2]]
    run -= tables[:, loc[0::2]]
    cs = np.zeros((T, run.shape[1] + 1))
    np.cumsum(run, axis=1, out=cs[:, 1:])
    sums = cs[:, split[1:]] - cs[:, split[:-1]]
    return sums.reshape(T, K, nv)
