"""Crop keep-out: before every burn of a plot (sighting and dwell), the predicted flame's heat
footprint (:func:`flamectl.flame.footprint.heat_footprint` of the planned tube) on the ground and
at the canopy heights of the crops around — each crop a cylinder of its canopy radius up to its
top — must stay ``margin_m`` off every crop canopy (shapely: the footprint's convex hull, its
distance to each canopy disk). The flame in the tube is continued by the aim's ``extension``, as
the aim planner predicts the hot gas beyond the visible flame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import MultiPoint

from flamectl.flame.footprint import heat_footprint
from flamectl.flame.tube import Tube

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Canopy:
    """A crop canopy: odom centre (x, y), radius (m), top height (odom z, m)."""

    xy: tuple[float, float]
    radius_m: float
    top_z: float


@dataclass(frozen=True)
class Clearance:
    """The smallest gap (m) between the predicted footprint and a crop canopy (inf: none near),
    the crop it is to, and the plane height (odom z) where it is smallest."""

    gap_m: float
    crop: int | None
    plane_z: float | None

    def ok(self, margin_m: float) -> bool:
        return self.gap_m >= margin_m

    def to_record(self) -> dict[str, object]:
        g = None if not np.isfinite(self.gap_m) else round(self.gap_m, 4)
        return {"gap_m": g, "crop": self.crop, "plane_z": self.plane_z}


def clearance(
    tube: Tube,
    R_odom_nozzle: Array,
    T_odom_nozzle: Array,
    ground_z: float,
    crops: Sequence[Canopy],
    *,
    extension: float = 0.0,
    near_m: float = 0.8,
    cell_m: float = 0.004,
) -> Clearance:
    """The flame's clearance from the crops (see the module docstring)."""
    noz = np.asarray(T_odom_nozzle, dtype=np.float64)[:3, 3]
    near = [
        (k, c)
        for k, c in enumerate(crops)
        if np.hypot(c.xy[0] - noz[0], c.xy[1] - noz[1]) < near_m + c.radius_m
    ]
    if not near:
        return Clearance(float("inf"), None, None)
    planes = {round(ground_z + 0.005, 4)}
    for _, c in near:
        planes.add(round(c.top_z, 4))
        planes.add(round(0.5 * (ground_z + c.top_z), 4))
    best = Clearance(float("inf"), None, None)
    for z in sorted(planes):
        if z >= noz[2]:
            continue
        fp = heat_footprint(tube, R_odom_nozzle, z - noz[2], cell_m, extension)
        if fp.empty:
            continue
        pts = fp.points + noz[:2]
        hull = MultiPoint([tuple(p) for p in pts]).convex_hull.buffer(0.5 * cell_m)
        for k, c in near:
            if c.top_z < z - 1e-6:
                continue  # the canopy does not reach this plane
            d = float(shapely.distance(hull, shapely.Point(c.xy))) - c.radius_m
            if d < best.gap_m:
                best = Clearance(d, k, z)
    return best
