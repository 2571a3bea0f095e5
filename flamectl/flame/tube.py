"""The flame volume as a tube on a polyline: its geometry (signed distance, containment, bounds,
voxels, length).

The tube of the spec (``shared/spec/capture-format.md``): centre points ``center`` (N, 3) in {H}
and radii ``radius`` (N,); the union of the truncated cones (convex hulls of consecutive balls)
along the polyline, the first segment cut flat by the plane through ``center[0]`` perpendicular to
it, the tip end round.

Its silhouette in a camera is rendered by :mod:`.outline` (outline projection) on the rasters of
:mod:`.raster`, several cameras at once through :mod:`.viewset`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.errors import GeometryError
from flamectl.flame.outline import render_silhouette
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.lines import polyline_length

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]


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
