"""Arm poses for the end-effector cameras, and where the torch hides part of their images.

Shared by the stages that look at the ground (survey, close-up, verification): joint angles that
put a camera at an eye point looking at a target (:func:`look_at_ground`, :func:`clear_view`), and
the torch's silhouette in a camera's image (:func:`torch_mask`, :func:`head_mask`).
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np
from numpy.typing import NDArray

from flamectl.flame.outline import render_cylinder
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import compose, invert, look_at
from flamectl.mission.context import RunCache, StageContext
from flamectl.mission.views import aim_camera, free_pixel, region_clear

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]


def ik_for_camera(ctx: StageContext, T_odom_cam: Array, key: str = "T_ee_rgbd") -> Array | None:
    """Joint angles putting the end-effector camera ``key`` (its ``T_ee_*``) at ``T_odom_cam``."""
    T_odom_ee = compose(T_odom_cam, invert(ctx.robot.extrinsics[key]))
    T_arm_ee = compose(invert(ctx.chain().T_odom_arm), T_odom_ee)
    return ctx.ik.solve(T_arm_ee, ctx.seed.q)


def look_at_ground(
    ctx: StageContext,
    target: Array,
    eyes: list[Array],
    accept: Callable[[Array], bool] | None = None,
) -> Array | None:
    """Joint angles putting the RGB-D camera at one of ``eyes`` looking at ``target`` (odom).

    The camera's roll about its axis is free (detection does not care which way is up): the
    roll that worked last is tried first."""
    rolls = ctx.cache.camera_rolls_deg
    for eye in eyes:
        for roll in list(rolls):
            a = np.radians(roll)
            Rz = np.eye(4)
            Rz[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
            T = compose(look_at(eye, target, up=(0.0, 0.0, 1.0)), Rz)
            q = ik_for_camera(ctx, T)
            if q is not None and (accept is None or accept(q)):
                RunCache.prefer(rolls, roll)
                return q
    return None


def clear_view(
    ctx: StageContext,
    target: Array,
    eyes: list[Array],
    key: str,
    camera: PinholeCamera,
    region: Array,
    blocked: Mask | None,
) -> Array | None:
    """Joint angles putting the camera ``key`` at one of ``eyes``, seeing ``target`` where the
    torch leaves the most room (and at the image centre if that fails), with every ``region``
    point (odom) in view and off the torch; None if no candidate passes."""
    pixels = [free_pixel(blocked, camera), None]
    for pixel in pixels:
        for eye in eyes:
            for roll in (0.0, 180.0, 90.0, -90.0):
                T = aim_camera(eye, target, camera, pixel, np.radians(roll))
                if not region_clear(region, camera, T, blocked):
                    continue
                q = ik_for_camera(ctx, T, key)
                if q is not None:
                    return q
    return None


def head_mask(
    ctx: StageContext, camera: PinholeCamera, T_cam_nozzle: Array, safety_length_frac: float = 1.0
) -> Mask:
    """The burner head in a camera's image, dilated: the larger of the safety config's head
    (its length scaled by ``safety_length_frac``) and the flame fit's, with a margin."""
    p = ctx.fit_params
    sc = ctx.config.safety
    radius = max(getattr(sc, "nozzle_head_radius_m", 0.0), p.burner_radius_m) * 1.3
    sc_len = getattr(sc, "nozzle_head_length_m", 0.0) * safety_length_frac
    length = max(sc_len, p.burner_length_m) * 1.1
    m = render_cylinder(radius, -length, 0.01, camera, T_cam_nozzle)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))
    return cv2.dilate(m.astype(np.uint8), k).astype(bool)


def torch_mask(ctx: StageContext, key: str, camera: PinholeCamera, head_only: bool = False) -> Mask:
    """The torch (burner head and its neck) in an end-effector camera's image (``key``: its
    ``T_ee_*`` extrinsic), dilated: both are mounted on the flange, so it never moves there."""
    ext = ctx.robot.extrinsics
    return head_mask(
        ctx, camera, compose(invert(ext[key]), ext["T_ee_nozzle"]), 0.5 if head_only else 1.0
    )
