"""Stage: verification. The hot spot on the weed measured as the paper does: a post-flame thermal
image (from a pose that sees the weed wholly and clear of the burner head), thresholded, reprojected
into the RGB close-up (occlusion-checked), precision (top-down: inside the weed's box carried onto
the plane of its top) and centre offset (:mod:`.verify`). Returns a :class:`Verification`.

:func:`measure_hotspot` is also the sighting burn's measurement (:mod:`.sighting`). Events:
``verify_pose``, ``verified``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import compose, invert, transform_points
from flamectl.mission.camera_poses import clear_view, head_mask, ik_for_camera, torch_mask
from flamectl.mission.closeup import Closeup
from flamectl.mission.context import StageContext, StageError
from flamectl.mission.verify import (
    VerifyResult,
    evaluate,
    hotspot_mask,
    overlay,
    reproject_mask,
    rgbd_points,
)
from flamectl.mission.views import aim_camera, box_on_plane, disk_points, free_pixel, region_clear

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Verification:
    """The trial's result: precision (0..1), centre offset (cm), the weed's box (px) in the
    close-up, the hot spot's centre (px; odom) and the weed's centre (odom, m)."""

    precision: float
    center_offset_cm: float | None
    weed_bbox: list[float]
    hotspot_center: list[float] | None
    weed_center_odom: list[float]
    hotspot_center_odom: list[float] | None

    def to_record(self) -> dict[str, Any]:
        """The fields of result.json, in its order."""
        return {
            "precision": self.precision,
            "center_offset_cm": self.center_offset_cm,
            "weed_bbox": self.weed_bbox,
            "hotspot_center": self.hotspot_center,
            "weed_center_odom": self.weed_center_odom,
            "hotspot_center_odom": self.hotspot_center_odom,
        }


def verify(ctx: StageContext, cu: Closeup, from_here: bool = False) -> Verification:
    """The post-flame measurement; StageError if there is no hot spot, or none on the weed.
    ``from_here``: see :func:`measure_hotspot`."""
    ctx.stage("verify", "post-flame images")
    vr = measure_hotspot(ctx, cu, "post_flame", from_here)
    bbox = cu.weed.detection.bbox
    thr = vr.threshold_K
    ctx.ev.emit(
        "verified",
        precision=vr.precision,
        center_offset_cm=vr.center_offset_cm,
        hot_px=vr.hot_px,
        threshold_K=round(thr, 2),
    )
    if vr.precision is None:
        msg = "verify: no hot spot in the post-flame thermal image"
        raise StageError(msg)
    if vr.precision <= 0.0:
        msg = "verify: the only hot spot in view is off the weed (the flame missed it)"
        raise StageError(msg)
    return Verification(
        precision=vr.precision,
        center_offset_cm=vr.center_offset_cm,
        weed_bbox=[round(float(v), 2) for v in bbox],
        hotspot_center=[round(v, 2) for v in vr.hotspot_center] if vr.hotspot_center else None,
        weed_center_odom=[round(float(v), 5) for v in cu.weed.center_odom],
        hotspot_center_odom=[round(v, 5) for v in vr.hotspot_center_odom]
        if vr.hotspot_center_odom
        else None,
    )


def measure_hotspot(
    ctx: StageContext,
    cu: Closeup,
    label: str,
    from_here: bool = False,
    delta_K: float | None = None,
    near_heat: tuple[Array, float] | None = None,
) -> VerifyResult:
    """The hot spot on the weed now (see the module docstring); images and details are written
    under ``verify/<label>_*`` (``verify/`` for the post-flame one). ``from_here`` (the plot):
    the thermal image is taken from where the arm is if that view passes the same test as the
    verification pose's (:func:`sees_weed`), which saves the arm a move there and back.
    ``delta_K``: the hot spot's rise over the image median (default ``hotspot_delta_K``; the
    plot's sighting burn, shorter than a dwell, uses less). ``near_heat`` (odom x, y; radius, m): only
    the hot regions that come that close to the point count (:func:`near_regions`)."""
    robot = ctx.robot
    cam = "cam1" if "cam1" in robot.thermal else next(iter(robot.thermal))
    q_post, near = None, False
    if ctx.m.verify_view == "thermal":
        q_post = near_view_q(ctx, cu, cam) if from_here else None
        near = q_post is not None
        if q_post is None:
            q_post = verify_q(ctx, cu, cam)
    ctx.move_q(cu.q if q_post is None else q_post)
    ctx.ev.emit("verify_pose", closeup=q_post is None, **({"near": True} if near else {}))
    tf = robot.thermal[cam].read(timeout_s=2.0)
    for _ in range(10):
        if not tf.ffc_in_progress:
            break
        tf = robot.thermal[cam].read(timeout_s=2.0)
    _, T_post = ctx.read_rgbd(label)
    ch = ctx.chain()
    T_odom_th = ch.T_odom_cam(cam)
    intr = ctx.thermal_cams[cam]
    # the torch head in the thermal view: hot metal after a burn, not flamed ground
    burner = head_mask(ctx, intr, ch.T_cam_nozzle(cam))
    # every hot region counts (heat blown off the weed in a second patch is flamed area too)
    hot_th, thr = hotspot_mask(
        tf.temp_K,
        ctx.m.hotspot_delta_K if delta_K is None else delta_K,
        exclude=burner,
        keep="all",
        min_area_px=3,
    )
    pre = cu.frame
    T_th_rgbd = compose(invert(T_odom_th), cu.T_odom_rgbd)
    hot_rgb = reproject_mask(hot_th, intr, pre.depth_m, pre.intrinsics, T_th_rgbd)
    # the torch in the close-up is no flamed surface (it is elsewhere when the thermal image is
    # taken, and could borrow the hot spot behind it)
    hot_rgb &= ~torch_mask(ctx, "T_ee_rgbd", pre.intrinsics)
    if near_heat is not None:
        hot_rgb = near_regions(hot_rgb, pre.depth_m, pre.intrinsics, cu.T_odom_rgbd, *near_heat)
    weed = cu.weed
    bbox = weed.detection.bbox
    vr = evaluate(
        hot_rgb,
        bbox,
        pre.depth_m,
        pre.intrinsics,
        cu.T_odom_rgbd,
        weed.center_odom,
        thr,
        region_odom=box_on_plane(bbox, pre.intrinsics, cu.T_odom_rgbd, float(weed.center_odom[2])),
    )
    ses = ctx.td.session(ctx.thermal_cams, ctx.threshold_K)
    ses.add(
        {cam: tf.temp_K}, {cam: ch.T_cam_nozzle(cam)}, tf.t, ch.gravity_nozzle(), {"stage": label}
    )
    pfx = "verify/" if label == "post_flame" else f"verify/{label}_"
    ctx.td.write_thermal(f"{pfx}post_thermal.png", tf.temp_K)
    ctx.td.write_image(f"{pfx}hotspot_thermal.png", (hot_th * 255).astype(np.uint8))
    ctx.td.write_image(f"{pfx}hotspot_rgb.png", (hot_rgb * 255).astype(np.uint8))
    ctx.td.write_image(f"{pfx}overlay.png", overlay(pre.color_bgr, hot_rgb, bbox))
    details = {
        **vr.to_record(),
        "camera": cam,
        "hot_thermal_px": int(hot_th.sum()),
        "weed_bbox": list(bbox),
        "weed_center_px": list(weed.detection.center_px),
        "weed_center_odom": weed.center_odom.tolist(),
        "weed_radius_m": weed.radius_m,
        "T_odom_thermal": T_odom_th.tolist(),
        "T_odom_rgbd_closeup": cu.T_odom_rgbd.tolist(),
        "T_odom_rgbd_post": T_post.tolist(),
    }
    ctx.td.write_json(f"{pfx}verify.json", details)
    return vr


def near_regions(
    hot_rgb: NDArray[np.bool_],
    depth_m: NDArray[np.floating],
    camera: PinholeCamera,
    T_odom_rgbd: Array,
    xy: Array,
    radius_m: float,
) -> NDArray[np.bool_]:
    """The connected hot regions of ``hot_rgb`` (the close-up's pixels) with a point within
    ``radius_m`` (horizontally) of ``xy`` (odom): heat farther off is another burn's (a parking
    burn's, an earlier weed's dwell), which the flame aimed at ``xy`` cannot have left."""
    n, labels = cv2.connectedComponents(hot_rgb.astype(np.uint8), connectivity=8)
    if n <= 1:
        return hot_rgb
    P, valid = rgbd_points(depth_m, camera)
    sel = hot_rgb & valid
    X = transform_points(T_odom_rgbd, P[sel])
    d = np.hypot(X[:, 0] - float(xy[0]), X[:, 1] - float(xy[1]))
    keep = np.unique(labels[sel][d <= radius_m])
    return np.isin(labels, keep[keep > 0]) & hot_rgb


def _view_radius(cu: Closeup) -> float:
    """The weed's radius (m) on the plane of its top: its close-up box's corners included."""
    w = cu.weed.center_odom
    corners = box_on_plane(cu.weed.detection.bbox, cu.frame.intrinsics, cu.T_odom_rgbd, float(w[2]))
    r = cu.weed.radius_m
    if corners is not None:
        r = max(float(np.max(np.linalg.norm(np.asarray(corners) - w[:2], axis=1))), r)
    return r


def near_view_q(ctx: StageContext, cu: Closeup, cam: str) -> Array | None:
    """Of the poses :func:`verify_q` tries with its widest margin, and of the views from where
    the camera is now (and raised), re-aimed at the weed, the one the arm reaches soonest (the
    smallest largest joint move: the Z1's joints move together); the weed clear of the whole
    torch, not only its head; None if none passes."""
    key = f"T_ee_{cam}"
    if key not in ctx.robot.extrinsics:
        return None
    intr = ctx.thermal_cams[cam]
    # the whole torch, as the measurement leaves out (its burner-head mask): a view close to
    # the head must not lose the hot spot behind that mask
    blocked = torch_mask(ctx, key, intr)
    tgt, dirs, d0 = _view_lines(cu)
    region = disk_points(tgt, _view_radius(cu) + 0.05, float(tgt[2]))
    here = ctx.chain().T_odom_cam(cam)[:3, 3]
    eyes = [here + np.array([0.0, 0.0, dz]) for dz in (0.0, 0.1, 0.2)]
    eyes += [tgt + dist * d for d in dirs for dist in (d0, d0 + 0.1, d0 + 0.2, d0 + 0.3, d0 + 0.4)]
    q_now = np.asarray(ctx.robot.arm.joint_positions(), dtype=np.float64)
    best: tuple[float, Array] | None = None
    for pixel in (free_pixel(blocked, intr), None):
        for eye in eyes:
            for roll in (0.0, 180.0, 90.0, -90.0):
                T = aim_camera(eye, tgt, intr, pixel, np.radians(roll))
                if not region_clear(region, intr, T, blocked):
                    continue
                q = ik_for_camera(ctx, T, key)
                if q is None:
                    continue
                cost = float(np.max(np.abs(np.asarray(q) - q_now)))
                if best is None or cost < best[0]:
                    best = (cost, np.asarray(q, dtype=np.float64))
    return None if best is None else best[1]


def _view_lines(cu: Closeup) -> tuple[Array, list[Array], float]:
    """The weed's centre (odom), the directions the verification views come from (the close-up's
    line of sight, straight up, between the two) and the close-up's distance (m)."""
    w = cu.weed.center_odom
    eye0 = cu.T_odom_rgbd[:3, 3]
    tgt = np.array([w[0], w[1], float(w[2])])
    los = eye0 - tgt
    d0 = float(np.linalg.norm(los))
    los /= max(d0, 1e-9)
    up = np.array([0.0, 0.0, 1.0])
    return tgt, [los, up, (los + up) / np.linalg.norm(los + up)], d0


def verify_q(ctx: StageContext, cu: Closeup, cam: str) -> Array | None:
    """A post-flame pose for the end-effector thermal camera: the weed (its box on the plane
    of its top, with a margin for heat blown past it) wholly in view, clear of the burner head,
    from above; None if the camera is not on the end effector or no such pose is reachable."""
    key = f"T_ee_{cam}"
    if key not in ctx.robot.extrinsics:
        return None
    intr = ctx.thermal_cams[cam]
    blocked = torch_mask(ctx, key, intr, head_only=True)
    r = _view_radius(cu)
    # from where the close-up was taken (along its line of sight to the weed, farther if the
    # weed does not fit in the free part of the image): the thermal view and the close-up depth
    # then see the same surfaces (little parallax for the reprojection)
    tgt, dirs, d0 = _view_lines(cu)
    for margin in (0.05, 0.03, 0.0):
        region = disk_points(tgt, r + margin, float(tgt[2]))
        for dirn in dirs:
            eyes = [tgt + dist * dirn for dist in (d0, d0 + 0.1, d0 + 0.2, d0 + 0.3, d0 + 0.4)]
            q = clear_view(ctx, tgt, eyes, key, intr, region, blocked)
            if q is not None:
                return q
    return None
