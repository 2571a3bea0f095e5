"""The plot's survey stage (folder ``survey/``): walk the corridors between the rows once, stopping
every ``SURVEY_STEP_M`` for two RGB-D views (ahead-left and ahead-right, each from the walk line to
beyond the row on its side), the arm held out between stops (no burn in the survey, and stowing
and unstowing at every stop would cost more than the walk), merge the plants of every view into one
map in odom (:mod:`.plot_map`); written to plot.json before any gas opens."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from flamectl.config.schema import PlotConfig
from flamectl.hardware.interfaces import Pose2D
from flamectl.mission.camera_poses import look_at_ground
from flamectl.mission.context import StageContext, StageError
from flamectl.mission.localize import PlantLocation, SceneLocation, locate_scene
from flamectl.mission.plan_base import BodyShape
from flamectl.mission.plot_map import PlotMap, merge_views
from flamectl.mission.plot_plan import walk_lines
from flamectl.mission.plot_run import PlotRun, pose_record
from flamectl.mission.plot_truth import map_truth
from flamectl.mission.survey import touches_border

SURVEY_STEP_M = 0.6
#: The survey's views from each stop: (ahead, left, eye raise) in metres — the ground point a
#: view centres on, ahead of the arm base and to the left of the walk line, and how much higher
#: than the default eye the camera looks from.
# Two views 0.2 m higher than the close-ups' eye, 1.2 m ahead, each from the walk line to
# beyond the row on its side, about 1.8 m deep; a stop every 0.6 m sees a plant from two or three
# stops, one of them near (a stop every 1.2 m missed a weed 5 cm from a crop, seen only from afar).
SURVEY_VIEWS = ((1.2, 0.45, 0.2), (1.2, -0.45, 0.2))


def survey_map(run: PlotRun) -> PlotMap:
    """The plot's map: from plot.json if a previous run surveyed it, else surveyed now."""
    head = run.pd.header
    if head.get("map") is not None:
        return PlotMap.from_record(head["map"])
    run.status(stop=None, weed=None, stage="survey", detail="")
    res = run.unit("survey", lambda ctx: _survey(run, ctx))
    if res.get("status") != "ok":
        msg = f"survey: {res.get('reason')}"
        raise StageError(msg)
    pmap = PlotMap.from_record(res["map"])
    run.pd.update_header(map=pmap.to_record())
    if getattr(run.robot, "sim", None) is not None:
        run.pd.truth({"unit": "survey", "map": map_truth(run.robot, pmap.weeds)})
    run.pd.events.emit(
        "survey_done", weeds=len(pmap.weeds), crops=len(pmap.crops), plants=len(pmap.plants)
    )
    return pmap


def _survey(run: PlotRun, ctx: StageContext) -> dict[str, Any]:
    located: list[PlantLocation] = []
    ground = [0.0]
    body = BodyShape()
    for k, pose in enumerate(survey_poses(run.plot)):
        g = clear_pose(pose, located, ground[0], body)
        ctx.stage("survey", f"walking to ({g.x:.2f}, {g.y:.2f})")
        _walk_looking(ctx, g)
        # the views' order alternates, so that a stop starts with the view the last one ended
        # with (the same arm pose in the body frame): one arm move less per stop
        views = SURVEY_VIEWS if k % 2 == 0 else SURVEY_VIEWS[::-1]
        for scene in _survey_views(run, ctx, ground, views):
            located.extend(
                p for p in scene.plants if not touches_border(p.detection.bbox, scene.shape)
            )
    ctx.stow()
    pmap = merge_views(located, ground[0], run.plot, ctx.m)
    ctx.ev.emit("survey_map", **pmap.to_record())
    return {"map": pmap.to_record()}


def _walk_looking(ctx: StageContext, goal: Pose2D) -> None:
    """Walk to the next survey pose with the camera held where it looked (no torch burns during
    the survey, and the arm stays above the plants): no stow and unstow at every stop."""
    ctx.robot.base.walk_to(goal, timeout_s=ctx.config.base.walk_timeout_s)
    ctx.ev.emit("base_arrived", pose=pose_record(ctx.robot.base.pose()))


def survey_poses(plot: PlotConfig) -> Iterator[Pose2D]:
    """Along every walk line, alternating direction (a boustrophedon), every ``SURVEY_STEP_M``."""
    for k, ln in enumerate(walk_lines(plot.rows)):
        a, b = (ln if k % 2 == 0 else ln[::-1]).astype(float)
        L = float(np.linalg.norm(b - a))
        d = (b - a) / max(L, 1e-9)
        yaw = float(np.arctan2(d[1], d[0]))
        for s in np.arange(-0.9, L - 0.6, SURVEY_STEP_M):
            p = a + s * d
            yield Pose2D(float(p[0]), float(p[1]), yaw, "odom")


def clear_pose(
    pose: Pose2D, plants: list[PlantLocation], ground_z: float, body: BodyShape
) -> Pose2D:
    """``pose``, or the nearest sideways shift of it whose feet keep clear of the plants."""
    c, s = np.cos(pose.yaw), np.sin(pose.yaw)
    for off in (0.0, 0.08, -0.08, 0.16, -0.16, 0.24, -0.24):
        g = Pose2D(pose.x - s * off, pose.y + c * off, pose.yaw, "odom")
        if not any(
            body.covers(g, p.center_odom[:2], p.radius_m, float(p.center_odom[2] - ground_z))
            for p in plants
        ):
            return g
    return pose


def _survey_views(
    run: PlotRun,
    ctx: StageContext,
    ground: list[float],
    views: Sequence[tuple[float, float, float]],
) -> Iterator[SceneLocation]:
    ch = ctx.chain()
    arm_p = ch.T_odom_arm[:3, 3]
    yaw = float(np.arctan2(ch.T_odom_body[1, 0], ch.T_odom_body[0, 0]))
    fwd = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    left = np.array([-fwd[1], fwd[0], 0.0])
    for ahead, lat, raise_m in views:
        gp = arm_p + ahead * fwd + lat * left
        gp[2] = ground[0]
        d = gp - arm_p
        d[2] = 0.0
        d /= max(float(np.linalg.norm(d)), 1e-9)
        eyes = [
            arm_p + f * d + np.array([0.0, 0.0, up + raise_m])
            for f, up in ((0.5, 0.15), (0.4, 0.25), (0.6, 0.05))
        ]
        q = look_at_ground(ctx, gp, eyes)
        if q is None:
            continue
        ctx.move_q(q)
        frame, T = ctx.read_rgbd("survey")
        run.rgbd_camera = frame.intrinsics  # the weeds' close-ups reuse it
        scene = locate_scene(frame.color_bgr, frame.depth_m, frame.intrinsics, T, ctx.detector)
        if scene.ground_z is not None:
            ground[0] = scene.ground_z
        yield scene
