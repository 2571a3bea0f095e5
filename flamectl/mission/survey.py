"""Stage 1, survey/detect: from a raised arm, look ahead (then to the sides) with the end-effector
RGB-D camera, detect and locate every plant (:mod:`.detect`, :mod:`.localize`), and pick the
target: the nearest plant that is a weed to flame (not in a crop row, not too tall, not too small,
wholly in view). If none is in view the robot walks on (feet clear of every plant seen) and looks
again. Returns a :class:`Target`.

:class:`Survey` keeps what detection has seen so far (every plant, the plants rejected as targets,
the views not yet taken) so that a target the close-up rejects is replaced by the next one.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flamectl.geometry.camera import PinholeCamera
from flamectl.hardware.interfaces import Pose2D
from flamectl.mission.camera_poses import look_at_ground
from flamectl.mission.context import NotATarget, StageContext, StageError
from flamectl.mission.localize import PlantLocation, SceneLocation, in_rows, locate_scene
from flamectl.mission.plan_base import BodyShape

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Target:
    """The plant to flame as the survey saw it: the plant, every plant of its scene, the ground
    height (odom z, m) measured so far, and the RGB-D camera's intrinsics (for the close-up)."""

    plant: PlantLocation
    scene: SceneLocation
    ground_z: float
    rgbd_camera: PinholeCamera


class Survey:
    """The survey/detect stage of one trial (see the module docstring)."""

    def __init__(self, ctx: StageContext) -> None:
        self.ctx = ctx
        self.ground_z = 0.0  # odom z = 0 at the ground where the base started; refined from depth
        self.all_plants: list[PlantLocation] = []
        self.excluded: list[Array] = []
        self._views: Iterator[tuple[SceneLocation, PinholeCamera]] | None = None

    def explore(self) -> Target:
        """Survey; if no weed is in view, walk ahead (feet clear of every plant seen) and again."""
        ctx, m = self.ctx, self.ctx.m
        for step in range(m.max_explore_steps + 1):
            try:
                return self.survey()
            except StageError:
                if step == m.max_explore_steps:
                    raise
            ctx.stage("detect", "walking on to look further")
            goal = self._clear_step_ahead(ctx.robot.base.pose())
            if goal is None:
                break
            ctx.stow()
            ctx.robot.base.walk_to(goal, timeout_s=ctx.config.base.walk_timeout_s)
            self._views = None
        msg = "detect: no weed to flame found while exploring"
        raise StageError(msg)

    def _clear_step_ahead(self, cur: Pose2D) -> Pose2D | None:
        """A pose a step ahead whose footprint covers no plant seen, or None."""
        body = BodyShape()
        step_m = self.ctx.m.explore_step_m
        for ahead in (step_m, 0.7 * step_m, 1.3 * step_m):
            c, s_ = np.cos(cur.yaw), np.sin(cur.yaw)
            g = Pose2D(cur.x + ahead * c, cur.y + ahead * s_, cur.yaw, "odom")
            if not any(
                body.covers(
                    g, p.center_odom[:2], p.radius_m, float(p.center_odom[2] - self.ground_z)
                )
                for p in self.all_plants
            ):
                return g
        return None

    def survey(self) -> Target:
        """Look ahead (then to the sides) from a raised arm until a flaming target is in view."""
        self.ctx.stage("detect", "survey")
        if self._views is None:
            self._views = iter(self.survey_views())
        seen = 0
        for scene, camera in self._views:
            seen += len(scene.plants)
            if scene.plants:
                try:
                    return self.pick_target(scene, camera)
                except StageError:
                    continue
        msg = f"detect: no weed to flame in any survey view ({seen} plants seen: crop rows or too tall)"
        raise StageError(msg)

    def survey_views(self) -> Iterator[tuple[SceneLocation, PinholeCamera]]:
        """The survey views (with the camera that took them), taken lazily, from where the robot
        stood when it started."""
        ctx = self.ctx
        ch = ctx.chain()
        arm_p = ch.T_odom_arm[:3, 3]
        yaw = float(np.arctan2(ch.T_odom_body[1, 0], ch.T_odom_body[0, 0]))
        for turn_deg in (0.0, 35.0, -35.0, 65.0, -65.0):
            a = yaw + np.radians(turn_deg)
            d = np.array([np.cos(a), np.sin(a), 0.0])
            ground = np.array([arm_p[0], arm_p[1], self.ground_z]) + ctx.m.survey_range_m * d
            eyes = [
                arm_p + fwd * d + np.array([0.0, 0.0, up])
                for fwd, up in ((0.5, 0.15), (0.4, 0.25), (0.6, 0.05))
            ]
            q = look_at_ground(ctx, ground, eyes)
            if q is None:
                continue
            ctx.move_q(q)
            frame, T = ctx.read_rgbd("survey")
            scene = locate_scene(frame.color_bgr, frame.depth_m, frame.intrinsics, T, ctx.detector)
            if scene.ground_z is not None:
                self.ground_z = scene.ground_z
            self.all_plants.extend(scene.plants)
            yield scene, frame.intrinsics

    def pick_target(self, scene: SceneLocation, camera: PinholeCamera) -> Target:
        """The nearest flaming target (see :meth:`targets`) in ``scene`` (seen by ``camera``)."""
        return Target(self.targets(scene)[0], scene, self.ground_z, camera)

    def targets(self, scene: SceneLocation) -> list[PlantLocation]:
        """Plants that are flaming targets, nearest first: not in a crop row, not taller than
        ``max_target_height_m`` (flaming works on young weeds; tall plants are crops or too big),
        not smaller than ``min_target_radius_m``, wholly in view, not excluded already."""
        m = self.ctx.m
        body = self.ctx.robot.base.T_odom_body()[:2, 3]
        rows = in_rows(scene.plants)
        shape = scene.shape
        ok = [
            p
            for k, p in enumerate(scene.plants)
            if k not in rows
            and float(p.center_odom[2] - self.ground_z) <= m.max_target_height_m
            and p.radius_m >= m.min_target_radius_m
            and not touches_border(p.detection.bbox, shape)
            and not any(np.linalg.norm(p.center_odom[:2] - x) < 0.05 for x in self.excluded)
        ]
        if not ok:
            msg = f"detect: {len(scene.plants)} plants in view, none a flaming target (crop rows or too tall)"
            raise StageError(msg)
        return sorted(ok, key=lambda p: float(np.linalg.norm(p.center_odom[:2] - body)))

    def reject(self, rejected: Target, err: NotATarget) -> None:
        """The close-up showed ``rejected`` is no weed to flame: never pick it (or what the
        close-up located as it) again; the ground is where the close-up measured it."""
        self.ctx.ev.emit(
            "target_rejected",
            reason=str(err),
            center_odom=[round(float(v), 4) for v in rejected.plant.center_odom],
        )
        self.excluded.append(rejected.plant.center_odom[:2].copy())
        self.excluded.extend(p.center_odom[:2].copy() for p in err.located)
        self.ground_z = err.ground_z

    def next_target(self, rejected: Target) -> Target:
        """The next target after :meth:`reject`: from every plant seen so far, else from the
        survey views again (taken from where the robot stands now)."""
        pool = SceneLocation(self.all_plants, self.ground_z, rejected.scene.T_odom_rgbd, None)
        try:
            return self.pick_target(pool, rejected.rgbd_camera)
        except StageError:
            self._views = None
            return self.survey()


def touches_border(
    bbox: tuple[float, float, float, float], shape: tuple[int, int] | None, margin_px: float = 3.0
) -> bool:
    """Whether a box reaches the image border (the plant is only partly in view)."""
    if shape is None:
        return False
    h, w = shape
    x0, y0, x1, y1 = bbox
    return x0 <= margin_px or y0 <= margin_px or x1 >= w - margin_px or y1 >= h - margin_px
