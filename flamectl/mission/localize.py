"""Weed localisation in an RGB-D view: detect, take the centre and its depth, carry it to odom.

For each detection the plant's 3-D points (its mask pixels, or the central half of its box for box
detectors) are taken from the depth image into the odom frame through the calibration chain
(``T_odom_rgbd``). The plant's top height is their median z. With a pixel mask (the ``exg``
detector) the weed centre is the centroid of the plant's points seen from above: each point
weighted by the ground area its pixel covers (a rosette's area centroid is its stem; the box
centre is not — the box of an obliquely seen plant is not centred on it, and its lower leaf tips
would be carried to the wrong place on any one plane). For a box detector it is where the ray
through the box centre meets the horizontal plane at the top height (a tilted camera's z-depth is
not a horizontal plane, so the ray is intersected rather than scaled by a depth). The extent is
half the box's larger side, at the plant's range. The ground height
is the median z of the valid non-vegetation points (None if too few).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import transform_points
from flamectl.mission.detect import Detection, Detector, box_pixels
from flamectl.mission.verify import rgbd_points, top_down_area

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class PlantLocation:
    """One plant located in odom.

    Attributes
    ----------
    detection : Detection
        In the image it was seen in.
    center_odom : ndarray (3,)
        Weed centre (x, y on the ground; z = the plant's top height), metres.
    radius_m : float
        Half the larger box side at the plant's range: its extent on the ground.
    footprint_odom : ndarray (M, 2)
        Ground-plane (x, y) of the plant's 3-D points (subsampled), for keep-off checks.
    depth_m : float
        Median z-depth of the plant's pixels.
    """

    detection: Detection
    center_odom: Array
    radius_m: float
    depth_m: float
    footprint_odom: Array = field(repr=False)

    def to_record(self) -> dict[str, object]:
        return {
            **self.detection.to_record(),
            "center_odom": [round(float(v), 5) for v in self.center_odom],
            "radius_m": round(self.radius_m, 4),
            "depth_m": round(self.depth_m, 4),
        }


@dataclass(frozen=True, eq=False)
class SceneLocation:
    """Every plant of one RGB-D view, and the ground height (odom z, None if unknown)."""

    plants: list[PlantLocation]
    ground_z: float | None
    T_odom_rgbd: Array
    shape: tuple[int, int] | None = None


def _plant_pixels(det: Detection, shape: tuple[int, int]) -> Mask:
    if det.mask is not None:
        return det.mask
    x0, y0, x1, y1 = box_pixels(det.bbox, shape)
    qx, qy = (x1 - x0) // 4, (y1 - y0) // 4
    m = np.zeros(shape, dtype=bool)
    m[y0 + qy : max(y1 - qy, y0 + qy + 1), x0 + qx : max(x1 - qx, x0 + qx + 1)] = True
    return m


def locate_plant(
    det: Detection,
    points_odom: Array,
    valid: Mask,
    camera: PinholeCamera,
    T_odom_rgbd: Array,
    depth_m: NDArray[np.floating],
) -> PlantLocation | None:
    """Locate one detection (None if it has no valid depth)."""
    pix = _plant_pixels(det, camera.shape) & valid
    if np.count_nonzero(pix) < 3:
        return None
    P = points_odom[pix]
    top_z = float(np.median(P[:, 2]))
    depth = np.asarray(depth_m, dtype=np.float64)
    d = float(np.median(depth[pix]))
    origin = T_odom_rgbd[:3, 3]
    ray = T_odom_rgbd[:3, :3] @ camera.backproject(np.array([det.center_px]))[0]
    if det.mask is not None:
        w = top_down_area(depth[pix], camera.pixel_rays[pix], T_odom_rgbd)
        xy = (P[:, :2] * w[:, None]).sum(axis=0) / w.sum()
        center = np.array([xy[0], xy[1], top_z])
    elif abs(ray[2]) > 1e-6:
        s = (top_z - origin[2]) / ray[2]
        center = origin + s * ray if s > 0 else P.mean(axis=0)
    else:
        center = P.mean(axis=0)
    radius = 0.5 * max(det.width_px, det.height_px) * d / camera.fx
    step = max(1, P.shape[0] // 400)
    return PlantLocation(
        det, np.asarray(center, dtype=np.float64), float(radius), d, P[::step, :2].copy()
    )


def locate_scene(
    color_bgr: NDArray[np.uint8],
    depth_m: NDArray[np.floating],
    camera: PinholeCamera,
    T_odom_rgbd: Array,
    detector: Detector,
    detections: Sequence[Detection] | None = None,
) -> SceneLocation:
    """Detect (unless ``detections`` are given) and locate every plant of an RGB-D frame."""
    dets = list(detections) if detections is not None else detector.detect(color_bgr)
    P_cam, valid = rgbd_points(depth_m, camera)
    P_odom = transform_points(T_odom_rgbd, P_cam)
    plants = []
    veg = np.zeros(camera.shape, dtype=bool)
    for det in dets:
        loc = locate_plant(det, P_odom, valid, camera, T_odom_rgbd, depth_m)
        veg |= det.bbox_mask(camera.shape)
        if loc is not None:
            plants.append(loc)
    ground = valid & ~veg
    ground_z = float(np.median(P_odom[ground][:, 2])) if np.count_nonzero(ground) > 50 else None
    return SceneLocation(plants, ground_z, T_odom_rgbd, camera.shape)


def nearest_plant(scene: SceneLocation, xy: Array) -> PlantLocation | None:
    """The plant whose centre is nearest (horizontally) to ``xy`` (2,) in odom."""
    if not scene.plants:
        return None
    p = np.asarray(xy, dtype=np.float64)[:2]
    return min(scene.plants, key=lambda pl: float(np.linalg.norm(pl.center_odom[:2] - p)))


def in_rows(
    plants: list[PlantLocation],
    *,
    tol_m: float = 0.07,
    min_members: int = 3,
    spacing_m: tuple[float, float] = (0.2, 1.0),
    merge_m: float = 0.15,
) -> set[int]:
    """Indices of plants that stand in a row (crops are sown in rows, weeds are scattered).

    Detections closer than ``merge_m`` are one plant (a plant seen in pieces). A row: at least
    ``min_members`` plants within ``tol_m`` of one line, spaced regularly: every gap along the line
    a whole multiple (a missing plant) of the smallest one, which lies in ``spacing_m``.
    """
    xy = np.array([p.center_odom[:2] for p in plants], dtype=np.float64).reshape(-1, 2)
    n = len(plants)
    # merge pieces: union-find over close detections
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if np.linalg.norm(xy[i] - xy[j]) < merge_m:
                parent[find(i)] = find(j)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    members_of = list(groups.values())
    c = np.array([xy[g].mean(axis=0) for g in members_of]).reshape(-1, 2)
    m = len(members_of)
    out: set[int] = set()
    for i in range(m):
        for j in range(i + 1, m):
            d = c[j] - c[i]
            L = float(np.linalg.norm(d))
            if L < 1e-6:
                continue
            u = d / L
            nrm = np.array([-u[1], u[0]])
            on = np.flatnonzero(np.abs((c - c[i]) @ nrm) <= tol_m)
            if on.size < min_members:
                continue
            t = np.sort((c[on] - c[i]) @ u)
            gaps = np.diff(t)
            base = float(np.min(gaps))
            if not spacing_m[0] <= base <= spacing_m[1]:
                continue
            ratio = gaps / base
            k = np.round(ratio)
            regular = np.all(np.abs(ratio - k) <= 0.2) and np.all(k <= 3)
            # at most one missing plant: every other gap is the base spacing
            if (
                regular
                and np.count_nonzero(k > 1) <= max(1, (on.size - 1) // 3)
                and np.count_nonzero(k == 1) >= 2
            ):
                for k in on:
                    out.update(members_of[int(k)])
    return out
