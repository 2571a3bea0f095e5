"""What the flame covers on a plane: the mission aims this at a weed. The one home of the concept.

A :class:`Footprint` is a set of covered grid cells of a plane, as points in the plane's own 2-D
coordinates (``axis_u``, ``axis_v`` about ``origin``, all in the nozzle frame {H} or, for the aim
planner, odom axes with the nozzle at the origin), with its area and centroid. Three ways to get one:

- :func:`footprint_on_plane`: the *cross-section* of the flame volume with any plane (a point on it
  and its normal, in {H}): the plane points X with F(X) ≤ 0, on a square grid, with the outer
  contour of the largest covered region as a polygon;
- :func:`horizontal_section`: the same for a horizontal plane below a rotated nozzle, on a grid in
  odom x, y (the aim planner's ``section`` model);
- :func:`heat_footprint`: where the flame *heats* a horizontal plane — the part of the flame the
  ground stops is spread over it (the aim planner's default ``heat`` model).

If the flame does not reach the plane the footprint is empty (area 0, centroid NaN / None).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.errors import GeometryError
from flamectl.flame.tube import Tube

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Footprint:
    """The covered cells of a plane (see the module docstring).

    Attributes
    ----------
    points : ndarray (M, 2)
        Centres of the covered cells in the plane's coordinates (m): ``origin + u·axis_u + v·axis_v``.
    cell_m : float
        Grid cell edge (m).
    origin, axis_u, axis_v : ndarray (3,)
        The plane's origin and orthonormal in-plane axes ({H}, or odom axes about the nozzle).
    polygon : ndarray (K, 3)
        Outer boundary of the largest covered region (empty (0, 3) if not computed or nothing
        covered).
    """

    points: Array
    cell_m: float
    origin: Array = field(default_factory=lambda: np.zeros(3))
    axis_u: Array = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    axis_v: Array = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    polygon: Array = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def area_m2(self) -> float:
        """Covered area (cells × cell area)."""
        return float(self.points.shape[0] * self.cell_m**2)

    @property
    def empty(self) -> bool:
        return bool(self.points.shape[0] == 0)

    @property
    def normal(self) -> Array:
        """The plane's unit normal (right-handed with ``axis_u``, ``axis_v``)."""
        return np.asarray(np.cross(self.axis_u, self.axis_v), dtype=np.float64)

    @property
    def centroid(self) -> Array:
        """Centroid (2,) of the covered cells in the plane's coordinates (NaN if empty)."""
        if self.empty:
            return np.full(2, np.nan)
        return np.asarray(self.points.mean(axis=0), dtype=np.float64)

    @property
    def centroid_3d(self) -> Array | None:
        """Centroid (3,) of the covered cells in the plane's 3-D frame (None if empty)."""
        if self.empty:
            return None
        u, v = self.centroid
        return np.asarray(self.origin + u * self.axis_u + v * self.axis_v, dtype=np.float64)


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
    ii, jj = np.nonzero(mask)
    points = np.column_stack([g[jj], g[ii]])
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
    return Footprint(points, cell_m, origin, au, av, polygon)


def horizontal_section(
    tube: Tube, R_odom_nozzle: Array, plane_dz_m: float, cell_m: float = 0.003
) -> Footprint:
    """Cross-section of the tube (nozzle at the origin, rotated by ``R_odom_nozzle``) with the
    horizontal plane ``z = plane_dz_m`` (negative: below the nozzle), sampled on a ``cell_m`` grid
    aligned with the odom x, y axes: :func:`footprint_on_plane` for the planes the aim planner
    uses, on a grid that only spans where the centre line comes near the plane (cheaper).
    ``points`` are odom (x, y) offsets from the nozzle."""
    R = np.asarray(R_odom_nozzle, dtype=np.float64)
    # densify the centre line to find where it is within reach of the plane
    C = tube.center @ R.T
    r = tube.radius
    k = 6
    t = np.linspace(0.0, 1.0, k, endpoint=False)
    Cd = np.concatenate([C[:-1] + tt * (C[1:] - C[:-1]) for tt in t] + [C[-1:]])
    rd = np.concatenate([r[:-1] + tt * (r[1:] - r[:-1]) for tt in t] + [r[-1:]])
    near = np.abs(Cd[:, 2] - plane_dz_m) <= rd + cell_m
    if not np.any(near):
        return _horizontal(np.zeros((0, 2)), cell_m, plane_dz_m)
    lo = np.min(Cd[near, :2] - rd[near, None], axis=0) - cell_m
    hi = np.max(Cd[near, :2] + rd[near, None], axis=0) + cell_m
    xs = np.arange(lo[0], hi[0] + cell_m, cell_m)
    ys = np.arange(lo[1], hi[1] + cell_m, cell_m)
    X, Y = np.meshgrid(xs, ys, indexing="xy")
    P = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, plane_dz_m)])
    inside = tube.contains(P @ R)  # odom offsets → {H}: R^T p, row-wise p @ R
    return _horizontal(P[inside, :2].copy(), cell_m, plane_dz_m)


def extend_tube(tube: Tube, fraction: float, n: int = 6) -> Tube:
    """The tube continued straight along its tip tangent by ``fraction`` of its length (radius kept)."""
    if fraction <= 0:
        return tube
    C, r = tube.center, tube.radius
    length = tube.length_m
    k = max(2, len(C) // 6)
    d = C[-1] - C[-k]
    nd = float(np.linalg.norm(d))
    if nd < 1e-9 or length <= 0:
        return tube
    d /= nd
    rr = float(r[-2]) if len(r) > 1 else float(r[-1])
    s = np.linspace(0.0, fraction * length, n + 1)[1:]
    Cx = C[-1] + s[:, None] * d
    R = np.concatenate([r[:-1], [rr], np.full(n - 1, rr), [0.5 * rr]])
    return Tube(np.concatenate([C, Cx]), R)


def penetration(tube: Tube, R_odom_nozzle: Array, plane_dz_m: float) -> float:
    """Length (m) of the flame's centre line below the plane ``z = plane_dz_m`` (nozzle at the
    origin): how far the flame would reach past the target — a margin against a short estimate."""
    C = tube.center @ np.asarray(R_odom_nozzle, dtype=np.float64).T
    seg = np.linalg.norm(np.diff(C, axis=0), axis=1)
    below = (C[:-1, 2] + C[1:, 2]) / 2 < plane_dz_m
    return float(np.sum(seg[below]))


def heat_footprint(
    tube: Tube,
    R_odom_nozzle: Array,
    plane_dz_m: float,
    cell_m: float = 0.003,
    extension: float = 0.0,
) -> Footprint:
    """Where the flame heats a horizontal plane ``z = plane_dz_m`` (nozzle at the origin).

    The flame cannot pass through the ground: the part of it that would lie below the plane is
    spread over the plane where it would have gone. So the footprint is the vertical shadow of
    the tube's part at or below the plane (each centre sample a disk of its radius; a sample above
    the plane by less than its radius contributes its cross-section), after continuing the tube by
    ``extension`` × its length along the tip tangent (the gas beyond the visible flame still
    heats)."""
    t = extend_tube(tube, extension)
    R = np.asarray(R_odom_nozzle, dtype=np.float64)
    C = t.center @ R.T
    r = t.radius
    k = 6
    w = np.linspace(0.0, 1.0, k, endpoint=False)
    Cd = np.concatenate([C[:-1] + tt * (C[1:] - C[:-1]) for tt in w] + [C[-1:]])
    rd = np.concatenate([r[:-1] + tt * (r[1:] - r[:-1]) for tt in w] + [r[-1:]])
    dz = Cd[:, 2] - plane_dz_m
    sel = dz <= rd
    if not np.any(sel):
        return _horizontal(np.zeros((0, 2)), cell_m, plane_dz_m)
    rad = np.where(dz[sel] > 0, np.sqrt(np.maximum(rd[sel] ** 2 - dz[sel] ** 2, 0.0)), rd[sel])
    xy = Cd[sel, :2]
    keep = rad > 0.25 * cell_m
    if not np.any(keep):
        return _horizontal(np.zeros((0, 2)), cell_m, plane_dz_m)
    xy, rad = xy[keep], rad[keep]
    lo = np.min(xy - rad[:, None], axis=0) - cell_m
    hi = np.max(xy + rad[:, None], axis=0) + cell_m
    xs = np.arange(lo[0], hi[0] + cell_m, cell_m)
    ys = np.arange(lo[1], hi[1] + cell_m, cell_m)
    X, Y = np.meshgrid(xs, ys, indexing="xy")
    G = np.column_stack([X.ravel(), Y.ravel()])
    covered = np.zeros(G.shape[0], dtype=bool)
    for c, rr in zip(xy, rad, strict=True):
        covered |= np.sum((G - c) ** 2, axis=1) <= rr * rr
    return _horizontal(G[covered].copy(), cell_m, plane_dz_m)


def _horizontal(points: Array, cell_m: float, plane_dz_m: float) -> Footprint:
    """A footprint on the horizontal plane ``plane_dz_m`` below the nozzle, odom x, y axes."""
    return Footprint(points, cell_m, np.array([0.0, 0.0, plane_dz_m]))
