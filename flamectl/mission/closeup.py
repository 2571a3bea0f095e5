"""Stage: the close-up (locate). A close-up RGB-D view of the weed: its centre, extent, neighbours
and the ground height, with the weed wholly in view and clear of the torch (which hangs in the
lower middle of the image), so that neither its box nor the hot spot later is cut by it. Returns a
:class:`Closeup`; a plant the close-up shows too tall to be a weed raises :class:`NotATarget`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flamectl.geometry.camera import PinholeCamera
from flamectl.hardware.interfaces import RgbdFrame
from flamectl.mission.camera_poses import clear_view, look_at_ground, torch_mask
from flamectl.mission.context import NotATarget, StageContext, StageError
from flamectl.mission.detect import box_pixels
from flamectl.mission.localize import PlantLocation, locate_scene, nearest_plant
from flamectl.mission.views import disk_points

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Closeup:
    """The weed as the close-up saw it: the plant, its neighbours in the view, the ground height
    (odom z, m), the joint angles (rad) the view was taken from, the frame and its ``T_odom_rgbd``,
    and whether the weed is wholly clear of the torch in it (``clear``)."""

    weed: PlantLocation
    neighbours: tuple[PlantLocation, ...]
    ground_z: float
    q: Array
    frame: RgbdFrame
    T_odom_rgbd: Array
    clear: bool

    def hidden_by_torch(self, ctx: StageContext) -> float:
        """Share (0..1) of the weed's box in the close-up that the torch covers."""
        if self.clear:
            return 0.0
        blocked = torch_mask(ctx, "T_ee_rgbd", self.frame.intrinsics)
        x0, y0, x1, y1 = box_pixels(self.weed.detection.bbox, blocked.shape)
        box = blocked[y0:y1, x0:x1]
        return float(box.mean()) if box.size else 1.0


def take_closeup(
    ctx: StageContext,
    expect_xy: Array,
    radius_m: float,
    ground_z: float,
    camera: PinholeCamera,
) -> Closeup:
    """The close-up of the weed expected at ``expect_xy`` (odom) of about ``radius_m``, on the
    ground at ``ground_z``, with the RGB-D ``camera`` (see the module docstring)."""
    m = ctx.m
    ctx.stage("locate", "close-up")
    ch = ctx.chain()
    arm_xy = ch.T_odom_arm[:3, 3]
    tgt = np.array([expect_xy[0], expect_xy[1], ground_z])
    d = tgt - arm_xy
    d[2] = 0.0
    d /= max(float(np.linalg.norm(d)), 1e-9)
    hgt = m.closeup_height_m
    eyes = [
        tgt - back * d + np.array([0.0, 0.0, h])
        for h in (hgt, hgt - 0.08, hgt + 0.08)
        for back in (0.2, 0.3, 0.1)
    ]
    q = None
    if m.clear_closeup:
        blocked = torch_mask(ctx, "T_ee_rgbd", camera)
        for grow in (1.3, 1.1):
            region = disk_points(tgt, grow * radius_m + 0.02, ground_z)
            q = clear_view(ctx, tgt, eyes, "T_ee_rgbd", camera, region, blocked)
            if q is not None:
                break
    clear = q is not None
    if q is None:
        q = look_at_ground(ctx, tgt, eyes)
    if q is None:
        msg = f"locate: no arm pose gives a close-up of the weed at ({tgt[0]:.2f}, {tgt[1]:.2f})"
        raise StageError(msg)
    ctx.move_q(q)
    frame, T = ctx.read_rgbd("closeup")
    scene = locate_scene(frame.color_bgr, frame.depth_m, frame.intrinsics, T, ctx.detector)
    if scene.ground_z is not None:
        ground_z = scene.ground_z
    weed = nearest_plant(scene, expect_xy)
    if weed is None or np.linalg.norm(weed.center_odom[:2] - expect_xy[:2]) > 0.25:
        msg = "locate: the weed is not in the close-up view"
        raise StageError(msg)
    height = float(weed.center_odom[2] - ground_z)
    if height > m.max_target_height_m:
        msg = (
            f"locate: the plant is {height:.2f} m tall in the close-up: not a weed to flame (crop?)"
        )
        raise NotATarget(msg, ground_z)
    ctx.weed(weed)
    q_now = np.asarray(ctx.robot.arm.joint_positions(), dtype=np.float64)
    ctx.td.write_image("verify/closeup_rgb.png", frame.color_bgr)
    neighbours = tuple(p for p in scene.plants if p is not weed)
    return Closeup(weed, neighbours, ground_z, q_now, frame, T, clear)
