"""What the flame covers on a plane: the mission aims this at a weed.

The footprint is the *cross-section* of the flame volume with the plane (e.g. the ground plane,
given by a point on it and its normal, both in the nozzle frame {H}): the set of plane points X
with F(X) ≤ 0. It is sampled on a square grid in the plane's own 2-D coordinates, and also given
as a polygon (the outer contour of the largest covered region), its area and centroid.
If the flame does not reach the plane the footprint is empty (area 0, centroid None).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.errors import GeometryError
from flamectl.flame.tube import Tube

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Footprint:
    """The flame's footprint on a plane.

    Attributes
    ----------
    mask : ndarray (n, n) bool
        Grid cell (i, j) (row i along ``axis_v``, column j along ``axis_u``) is covered. Its centre
        is ``origin + (j − (n−1)/2)·cell_m·axis_u + (i − (n−1)/2)·cell_m·axis_v`` in {H}.
    origin : ndarray (3,)
        Grid centre in {H}: the plane point closest to the flame's bounding-box centre.
    axis_u, axis_v, normal : ndarray (3,)
        Orthonormal in-plane axes and the unit normal (right-handed), in {H}.
    cell_m : float
        Grid cell edge (m).
    polygon : ndarray (K, 3)
        Outer boundary of the largest covered region, in {H} (empty (0, 3) if nothing covered).
    area_m2 : float
        Covered area (cells × cell area).
    centroid : ndarray (3,) or None
        Centroid of the covered cells in {H}.
    """

    mask: NDArray[np.bool_]
    origin: Array
    axis_u: Array
    axis_v: Array
    normal: Array
    cell_m: float
    polygon: Array
    area_m2: float
    centroid: Array | None

    def grid_points(self) -> Array:
        """Cell centres (n, n, 3) in {H}."""
        n = self.mask.shape[0]
        g = (np.arange(n) - (n - 1) / 2) * self.cell_m
        return np.asarray(
            self.origin + g[None, :, None] * self.axis_u + g[:, None, None] * self.axis_v,
            dtype=np.float64,
        )


def footprint_on_plane(
    tube: Tube,
    plane_point: ArrayLike,
    plane_normal: ArrayLike,
    cell_m: float = 0.005,
    extent_m: float | None = None,
) -> Footprint:
    """Cross-section of ``tube`` with the plane through ``plane_point`` (3,) with ``plane_normal`` (3,).

    ``extent_m`` is the grid's edge length (default: the flame's bounding-box diagonal).
    """
    p0 = np.asarray(plane_point, dtype=np.float64).reshape(3)
    nrm = np.asarray(plane_normal, dtype=np.float64).reshape(3)
    nn = float(np.linalg.norm(nrm))
    if not np.isfinite(nn) or nn < 1e-12 or not np.all(np.isfinite(p0)):
        msg = "footprint_on_plane: plane point and normal must be finite, normal non-zero"
        raise GeometryError(msg)
    if not cell_m > 0:
        msg = f"footprint_on_plane: cell_m must be positive, got {cell_m}"
        raise GeometryError(msg)
    nrm = nrm / nn
    helper = np.array([1.0, 0.0, 0.0]) if abs(nrm[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    au = np.cross(nrm, helper)
    au /= np.linalg.norm(au)
    av = np.cross(nrm, au)
    lo, hi = tube.bounds()
    mid = (lo + hi) / 2
    origin = mid - ((mid - p0) @ nrm) * nrm
    ext = float(np.linalg.norm(hi - lo)) if extent_m is None else float(extent_m)
    n = max(int(np.ceil(ext / cell_m)) + 1, 2)
    g = (np.arange(n) - (n - 1) / 2) * cell_m
    P = origin + g[None, :, None] * au + g[:, None, None] * av
    mask = tube.contains(P.reshape(-1, 3)).reshape(n, n)
    area = float(mask.sum()) * cell_m * cell_m
    centroid = P[mask].mean(axis=0) if mask.any() else None
    polygon = np.zeros((0, 3))
    if mask.any():
        contours, _ = cv2.findContours(
            mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
        )
        big = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
        j, i = big[:, 0], big[:, 1]
        polygon = (
            origin
            + ((j - (n - 1) / 2) * cell_m)[:, None] * au
            + ((i - (n - 1) / 2) * cell_m)[:, None] * av
        )
    return Footprint(mask, origin, au, av, nrm, cell_m, polygon, area, centroid)
