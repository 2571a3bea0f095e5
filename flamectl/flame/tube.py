"""The flame volume as a tube on a polyline, and its exact, fast silhouette renderer.

The tube of the spec (``shared/spec/capture-format.md``): centre points ``center`` (N, 3) in {H}
and radii ``radius`` (N,); the union of the truncated cones (convex hulls of consecutive balls)
along the polyline, the first segment cut flat by the plane through ``center[0]`` perpendicular to
it, the tip end round.

Rendering uses that each piece is convex: a pixel is in the silhouette iff its ray meets the tube,
iff the pixel's *undistorted* position lies in the perspective projection of some piece, which is
the convex hull of the projected outlines of its two balls (or of the cut disk). The hulls are
filled with ``cv2.fillConvexPoly`` (sub-pixel coordinates) on an ideal-pinhole raster; each real
pixel then reads the raster at its undistorted position (a precomputed index), so lens distortion
is exact and costs one gather.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.errors import GeometryError
from flamectl.geometry.camera import PinholeCamera

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]

_SHIFT = 4  # fillConvexPoly fractional bits: 1/16 raster pixel
_OUTLINE_PTS = 12
# polygon of the same area as its circle
_AREA_SCALE = float(np.sqrt(2 * np.pi / (_OUTLINE_PTS * np.sin(2 * np.pi / _OUTLINE_PTS))))
_NEAR_M = 1e-3


def _unit(v: Array) -> Array:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.asarray(v / np.maximum(n, 1e-300), dtype=np.float64)


def _cross(a: Array, b: Array) -> Array:
    """Row-wise cross product of (N, 3) arrays (np.cross is slow for small inputs)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _perp_basis(axis: Array) -> tuple[Array, Array]:
    """Two unit vectors (N, 3) perpendicular to each unit ``axis`` (N, 3) and to each other."""
    ax, ay, az = axis[:, 0], axis[:, 1], axis[:, 2]
    use_x = np.abs(ax) < 0.9
    e1 = np.empty_like(axis)
    # cross(axis, ex) = (0, az, -ay); cross(axis, ey) = (-az, 0, ax)
    e1[:, 0] = np.where(use_x, 0.0, -az)
    e1[:, 1] = np.where(use_x, az, 0.0)
    e1[:, 2] = np.where(use_x, -ay, ax)
    e1 /= np.sqrt(np.sum(e1 * e1, axis=1))[:, None]
    return e1, _cross(axis, e1)


_PHI = np.linspace(0.0, 2 * np.pi, _OUTLINE_PTS, endpoint=False)
_COS = np.cos(_PHI)
_SIN = np.sin(_PHI)


class ViewRaster:
    """Per-camera precomputation for :func:`render_silhouette` (cached per camera object).

    Attributes
    ----------
    camera : PinholeCamera
    scale : int
        Raster pixels per ideal pixel.
    origin : ndarray (2,)
        Ideal-pixel coordinates of raster pixel (0, 0).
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
        self.buffer = np.zeros(self.size, dtype=np.float32)  # float32: IoU by BLAS dot products
        f = np.array([camera.fx, camera.fy]) * scale
        c = (np.array([camera.cx, camera.cy]) - lo) * scale
        self._f = f * (1 << _SHIFT)
        # fillConvexPoly also sets pixels its edges touch: pull outlines in by half a raster pixel
        self.shrink_per_z = 0.5 / float(np.mean(f))
        self._c = c * (1 << _SHIFT)

    def to_fixed(self, points_in_cam: Array) -> NDArray[np.int32]:
        """Camera-frame points (..., 3), z clamped to the near plane → fixed-point raster coords."""
        z = np.maximum(points_in_cam[..., 2], _NEAR_M)
        xy = points_in_cam[..., :2] / z[..., None]
        out = xy * self._f + self._c
        np.clip(out, -(2**26), 2**26, out=out)
        return np.asarray(out.astype(np.int32), dtype=np.int32)

    def read(self) -> Mask:
        """The real image's mask from the raster buffer."""
        return np.asarray(self.buffer.ravel()[self.index] > 0, dtype=np.bool_).reshape(
            self.camera.shape
        )

    def weights(self, mask: Mask) -> NDArray[np.float32]:
        """Per raster pixel, how many pixels of ``mask`` (H, W) read it (for raster-space sums)."""
        w = np.bincount(
            self.index, weights=mask.ravel().astype(np.float64), minlength=self.buffer.size
        )
        return np.asarray(w, dtype=np.float32)


_RASTERS: weakref.WeakKeyDictionary[PinholeCamera, dict[int, ViewRaster]] = (
    weakref.WeakKeyDictionary()
)


def view_raster(camera: PinholeCamera, scale: int = 2) -> ViewRaster:
    """The (cached) raster of ``camera`` at ``scale`` raster pixels per pixel."""
    per = _RASTERS.setdefault(camera, {})
    if scale not in per:
        per[scale] = ViewRaster(camera, scale)
    return per[scale]


def sphere_outlines(centers_in_cam: Array, radii: Array, shrink_per_z: float = 0.0) -> Array:
    """Points (N, m, 3) on each ball's contour generator (the circle where view rays graze it).

    ``shrink_per_z`` pulls the outline in by that many metres per metre of depth (the renderer's
    half-raster-pixel correction). Balls that contain the camera centre get a huge outline.
    """
    C = centers_in_cam
    d2 = np.sum(C * C, axis=1)
    r = radii
    inside = d2 <= r * r * (1 + 1e-9)
    d2s = np.where(inside, (r * r) * 4.0, d2)
    axis = _unit(C)
    center = C * (1.0 - r * r / d2s)[:, None]
    rho = r * np.sqrt(np.maximum(d2s - r * r, 0.0) / d2s)
    rho = np.maximum(rho - shrink_per_z * np.maximum(C[:, 2], _NEAR_M), 0.0) * _AREA_SCALE
    rho = np.where(inside, 1e3, rho)
    e1, e2 = _perp_basis(axis)
    ring = _COS[None, :, None] * e1[:, None, :] + _SIN[None, :, None] * e2[:, None, :]
    return np.asarray(center[:, None, :] + rho[:, None, None] * ring, dtype=np.float64)


def disk_rim(
    center_in_cam: Array, normal_in_cam: Array, radius: float, shrink_per_z: float = 0.0
) -> Array:
    """Points (m, 3) on the rim of a disk (pulled in by ``shrink_per_z`` × depth)."""
    a = normal_in_cam / max(float(np.sqrt(normal_in_cam @ normal_in_cam)), 1e-300)
    h = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.array([a[1] * h[2] - a[2] * h[1], a[2] * h[0] - a[0] * h[2], a[0] * h[1] - a[1] * h[0]])
    e1 /= np.sqrt(e1 @ e1)
    e2 = np.array(
        [a[1] * e1[2] - a[2] * e1[1], a[2] * e1[0] - a[0] * e1[2], a[0] * e1[1] - a[1] * e1[0]]
    )
    ring = _COS[:, None] * e1 + _SIN[:, None] * e2
    rr = max(radius - shrink_per_z * max(float(center_in_cam[2]), _NEAR_M), 0.0)
    return np.asarray(center_in_cam + rr * _AREA_SCALE * ring, dtype=np.float64)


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


def render_silhouette(
    center: Array,
    radius: Array,
    camera: PinholeCamera,
    T_cam_nozzle: Array,
    scale: int = 2,
) -> Mask:
    """Silhouette (height, width) bool of the tube (``center`` (N, 3) in {H}, ``radius`` (N,)).

    A pixel is set iff its back-projected ray meets the tube (the paper's re-projected silhouette).
    """
    vs = ViewSet([view_raster(camera, scale)], [T_cam_nozzle])
    return render_views(center, radius, vs)[0].copy()


class ViewSet:
    """Several views (rasters + poses) stacked for :func:`render_views`."""

    def __init__(self, rasters: Sequence[ViewRaster], T_cam_nozzle: Sequence[Array]) -> None:
        self.rasters = list(rasters)
        self.Rs = np.stack([np.asarray(T, dtype=np.float64)[:3, :3] for T in T_cam_nozzle])
        self.RsT = np.ascontiguousarray(self.Rs.transpose(0, 2, 1))
        self.ts = np.stack([np.asarray(T, dtype=np.float64)[:3, 3] for T in T_cam_nozzle])
        self.shrink = np.array([ras.shrink_per_z for ras in self.rasters])
        self.fx = np.array([ras._f[0] for ras in self.rasters])
        self.fy = np.array([ras._f[1] for ras in self.rasters])
        self.cx = np.array([ras._c[0] for ras in self.rasters])
        self.cy = np.array([ras._c[1] for ras in self.rasters])


def _cross3(a: Array, b: Array) -> Array:
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def render_views(center: Array, radius: Array, views: ViewSet, read: bool = True) -> list[Mask]:
    """Silhouettes of one tube in several views at once (the search's hot loop).

    With ``read=False`` only the rasters (``views.rasters[i].buffer``) are filled and an empty
    list is returned (for objectives that score in raster space).
    """
    rasters = views.rasters
    nv = len(rasters)
    n = center.shape[0]
    r = np.asarray(radius, dtype=np.float64)
    Rs = views.Rs
    C = center @ views.RsT + views.ts[:, None, :]  # (V, N, 3)
    shrink = views.shrink
    # contour generators of all balls in all views, straight to fixed-point raster coordinates
    cx, cy, cz = C[..., 0], C[..., 1], C[..., 2]
    d2 = cx * cx + cy * cy + cz * cz
    r2 = r * r
    inside = d2 <= r2 * (1 + 1e-9)
    any_inside = bool(inside.any())
    if any_inside:
        d2 = np.where(inside, 4.0 * r2, d2)
    k = 1.0 - r2 / d2
    inv = 1.0 / np.sqrt(d2)
    ax, ay, az = cx * inv, cy * inv, cz * inv
    rho = r * np.sqrt(np.maximum(k, 0.0)) - shrink[:, None] * np.maximum(cz, _NEAR_M)
    rho = np.maximum(rho, 0.0) * _AREA_SCALE
    if any_inside:
        rho = np.where(inside, 1e3, rho)
    ne = 1.0 / np.sqrt(np.maximum(ay * ay + az * az, 1e-300))
    e1y, e1z = az * ne, -ay * ne  # e1 = axis × x̂ (normalised); e1x = 0
    e2x, e2y, e2z = ay * e1z - az * e1y, -ax * e1z, ax * e1y  # e2 = axis × e1
    rr = rho[..., None]
    Px = (cx * k)[..., None] + rr * (_SIN * e2x[..., None])
    Py = (cy * k)[..., None] + rr * (_COS * e1y[..., None] + _SIN * e2y[..., None])
    Pz = (cz * k)[..., None] + rr * (_COS * e1z[..., None] + _SIN * e2z[..., None])
    iz = 1.0 / np.maximum(Pz, _NEAR_M)
    U = Px * iz * views.fx[:, None, None] + views.cx[:, None, None]
    W = Py * iz * views.fy[:, None, None] + views.cy[:, None, None]
    fixed_all = np.empty(U.shape + (2,), dtype=np.int32)
    np.clip(U, -(2.0**26), 2.0**26, out=U)
    np.clip(W, -(2.0**26), 2.0**26, out=W)
    fixed_all[..., 0] = U
    fixed_all[..., 1] = W
    # the two balls of every segment, contiguous per segment for convexHull
    pairs = np.concatenate((fixed_all[:, :-1], fixed_all[:, 1:]), axis=2)
    # the cut disk at center[0] (in {H}, then per view)
    axis0 = center[1] - center[0]
    seg0 = float(np.sqrt(axis0 @ axis0))
    rc, cone = _cut_radius(float(r[0]), float(r[1]), seg0) if seg0 > 1e-12 else (0.0, True)
    a0 = axis0 / max(seg0, 1e-300)
    h = np.array([1.0, 0.0, 0.0]) if abs(a0[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u1 = _cross3(a0, h)
    u1 /= np.sqrt(u1 @ u1)
    u2 = _cross3(a0, u1)
    ring_H = _COS[:, None] * u1 + _SIN[:, None] * u2  # (m, 3)
    out: list[Mask] = []
    for v in range(nv):
        ras = rasters[v]
        buf = ras.buffer
        buf.fill(0.0)
        fixed = fixed_all[v]
        if seg0 > 1e-12 and n >= 2:
            rr = max(rc - shrink[v] * max(float(C[v, 0, 2]), _NEAR_M), 0.0) * _AREA_SCALE
            rim = C[v, 0] + rr * (ring_H @ Rs[v].T)
            pts = [ras.to_fixed(rim), fixed[1]]
            if not cone:
                ring0 = np.stack([Px[v, 0], Py[v, 0], Pz[v, 0]], axis=1)
                front = (ring0 - C[v, 0]) @ (Rs[v] @ a0) >= 0
                if np.any(front):
                    pts.append(fixed[0][front])
            cv2.fillConvexPoly(buf, cv2.convexHull(np.concatenate(pts)), 1, cv2.LINE_8, _SHIFT)
        for i in range(1, n - 1):
            cv2.fillConvexPoly(buf, cv2.convexHull(pairs[v, i]), 1, cv2.LINE_8, _SHIFT)
        if n == 1:
            cv2.fillConvexPoly(buf, cv2.convexHull(fixed[0]), 1, cv2.LINE_8, _SHIFT)
        if read:
            out.append(ras.read())
    return out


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
    ras.buffer[:] = 0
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
    hull = cv2.convexHull(ras.to_fixed(pts))
    cv2.fillConvexPoly(ras.buffer, hull, 1, cv2.LINE_8, _SHIFT)
    return ras.read()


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
