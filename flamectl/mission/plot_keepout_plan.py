"""The crop keep-out judged before the walk to a stop (issue 14, time per weed): a weed of the
stop whose every flaming plan would touch a crop is skipped ``too close to crop`` from the survey
map, without the walk, the approach and the close-up it would cost (on main a weed alone at its
stop cost 17 s, a 14 s walk of it, only to be skipped at its close-up).

The prediction runs the **same check** as the weed's own (:func:`.plot_aim.plan_clear`: the
default aim, then the flame turned away from the crop; :func:`.keepout.clearance` with the margin
and the estimate's tip spread, :func:`.plot_aim.required_gap_m`) with the flame estimate the stop
starts from, for the weed as the survey mapped it, seen from straight above
(:func:`map_closeup`), and the arm as it would stand where the approach would walk
(:func:`predicted_pose`: the stop itself when the weed is in reach from it). Map and close-up
differ by a centimetre or two (the survey's far views), so a weed is skipped here only when its
best plan falls short of the required clearance by more than ``plot.keepout_plan_slack_m``;
every other weed goes on to its close-up, whose keep-out decides before any burn as before.
Nothing moves here: the arm model and the interlock check of :class:`PlannedRobot` are asked
where the base would be, and it has no motion commands.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.config.schema import PlotConfig
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import se2_matrix
from flamectl.hardware.interfaces import Pose2D, RgbdFrame
from flamectl.mission.approach import nozzle_reach, nozzle_target
from flamectl.mission.closeup import Closeup
from flamectl.mission.context import StageContext, StageError
from flamectl.mission.detect import Detection
from flamectl.mission.flame_estimate import FlameEstimate
from flamectl.mission.localize import PlantLocation
from flamectl.mission.plan_base import BodyShape, PlanningError, Plant, plan_base
from flamectl.mission.plot_aim import ClearPlan, plan_clear
from flamectl.mission.plot_map import MapPlant, PlotMap, as_location
from flamectl.mission.plot_run import dist
from flamectl.mission.plot_weed import plot_context

Array = NDArray[np.float64]

#: The virtual nadir view of :func:`map_closeup`: focal length (px), image side (px), height above
#: the weed's top (m). Any values give the same box on the plane; these keep it inside the image.
VIEW_F_PX = 400.0
VIEW_SIDE_PX = 640
VIEW_HEIGHT_M = 0.4


class PlannedBase:
    """The base as it would stand at ``pose`` (odom), at the real base's body height; read only:
    the aim's arm model and the interlock check ask where the body is, nothing can move it."""

    def __init__(self, base: Any, pose: Pose2D) -> None:
        self._pose = pose
        self._z = float(np.asarray(base.T_odom_body())[2, 3])

    def pose(self) -> Pose2D:
        return self._pose

    def T_odom_body(self) -> Array:
        return se2_matrix(self._pose.x, self._pose.y, self._pose.yaw, self._z)


class KinematicArm:
    """The arm's kinematics and joint limits only (what the aim's IK asks); no motion commands."""

    def __init__(self, arm: Any) -> None:
        self._arm = arm
        self.joint_lower_rad = arm.joint_lower_rad
        self.joint_upper_rad = arm.joint_upper_rad

    def forward_kinematics(self, q: Array | None = None) -> Array:
        return np.asarray(self._arm.forward_kinematics(q), dtype=np.float64)

    def inverse_kinematics(self, T_arm_ee: Array, q_seed: Array | None = None) -> Any:
        return self._arm.inverse_kinematics(T_arm_ee, q_seed)


class PlannedRobot:
    """``robot`` with its base at a planned pose (:class:`PlannedBase`), its arm kinematics only
    (:class:`KinematicArm`), its extrinsics and clock: a planning view that cannot move."""

    def __init__(self, robot: Any, pose: Pose2D) -> None:
        self.base = PlannedBase(robot.base, pose)
        self.arm = KinematicArm(robot.arm)
        self.extrinsics = robot.extrinsics
        self.clock = robot.clock
        self.sim = None  # (no ground truth is scored from a plan)


def at_pose(ctx: StageContext, pose: Pose2D) -> StageContext:
    """``ctx`` as if the base stood at ``pose`` (for planning only)."""
    return replace(ctx, robot=PlannedRobot(ctx.robot, pose))  # type: ignore[arg-type]


def map_closeup(
    ctx: StageContext, w: MapPlant, neighbours: tuple[PlantLocation, ...], ground_z: float
) -> Closeup:
    """The mapped weed as an ideal close-up from straight above: its box on the aim's target plane
    (:func:`.flaming_plan.aim_target`) is the square around its mapped canopy disk."""
    top_z = float(w.top_z)
    plane_z = top_z if ctx.m.aim_plane == "plant" else ground_z
    cam_z = top_z + VIEW_HEIGHT_M
    c = 0.5 * VIEW_SIDE_PX
    K = np.array([[VIEW_F_PX, 0.0, c], [0.0, VIEW_F_PX, c], [0.0, 0.0, 1.0]])
    camera = PinholeCamera(K, np.zeros(5), VIEW_SIDE_PX, VIEW_SIDE_PX, name="map view")
    # camera x along odom +x, y along odom -y, z (the view) straight down
    T_odom_cam = np.eye(4)
    T_odom_cam[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T_odom_cam[:3, 3] = [w.xy[0], w.xy[1], cam_z]
    half = VIEW_F_PX * float(w.radius_m) / (cam_z - plane_z)
    # pixel-edge box (detect.py): edge e is at pixel coordinate e - 0.5
    bbox = (c - half + 0.5, c - half + 0.5, c + half + 0.5, c + half + 0.5)
    loc = as_location(w)
    weed = replace(loc, detection=Detection(bbox, 1.0, w.kind))
    frame = RgbdFrame(
        np.zeros((1, 1, 3), dtype=np.uint8), np.zeros((1, 1), dtype=np.float32), camera, 0.0
    )
    q = np.asarray(ctx.seed.q, dtype=np.float64)
    return Closeup(weed, neighbours, ground_z, q, frame, T_odom_cam, True)


def predicted_pose(
    ctx: StageContext,
    flame: FlameEstimate,
    pmap: PlotMap,
    w: MapPlant,
    stop_pose: Pose2D,
    in_reach: Any,
) -> Pose2D | None:
    """Where the approach would put the base for ``w`` from the stop (:func:`.approach.approach`
    and its crops-only retry, :mod:`.plot_weed`): the stop itself if the weed is in reach from it,
    else :func:`.plan_base.plan_base`'s pose; None if no approach is found (the weed's own stage
    then decides)."""
    plant = as_location(w)
    gz = pmap.ground_z
    at_stop = at_pose(ctx, stop_pose)
    aim_xy, flaming_h = nozzle_target(at_stop, flame, plant, gz)
    if in_reach is not None and in_reach(at_stop, aim_xy, gz, flaming_h):
        return stop_pose
    reach, _ = nozzle_reach(at_stop, gz, flaming_h)
    arm_xy = ctx.robot.extrinsics["T_body_arm"][:2, 3]
    near = [p for p in pmap.plants if p.id != w.id and dist(p.xy, w.xy) < 1.0]
    crops = [p for p in near if p.kind == "crop"]
    for obstacles in (near, crops):
        plants = [Plant(p.xy, p.radius_m, float(p.top_z - gz)) for p in (*obstacles, w)]
        try:
            goal = plan_base(
                aim_xy, stop_pose, plants, arm_xy=arm_xy, reach_m=reach, body=BodyShape()
            )
        except PlanningError:
            continue
        return goal.pose
    return None


@dataclass(frozen=True)
class PlannedKeepout:
    """The keep-out predicted for a weed before the walk: its best plan's clearance and whether
    the weed is skipped for it (short of the required clearance by more than the slack)."""

    weed: str
    best: ClearPlan
    skip: bool
    pose: Pose2D

    def to_record(self) -> dict[str, object]:
        p = self.pose
        return {
            "weed": self.weed,
            "skip": self.skip,
            "base_pose": {"x": round(p.x, 4), "y": round(p.y, 4), "yaw": round(p.yaw, 4)},
            **self.best.to_record(),
        }


def predict_keepout(
    ctx: StageContext,
    plot: PlotConfig,
    pmap: PlotMap,
    w: MapPlant,
    flame: FlameEstimate,
    stop_pose: Pose2D,
    in_reach: Any = None,
) -> PlannedKeepout | None:
    """The weed's keep-out predicted from the map (module docstring); None if it cannot be
    predicted (no approach, no aim at all): the weed's own stages decide then."""
    ctx = plot_context(ctx, plot)
    try:
        pose = predicted_pose(ctx, flame, pmap, w, stop_pose, in_reach)
        if pose is None:
            return None
        pctx = at_pose(ctx, pose)
        # the neighbours the weed's aim gets (plot_weed._treat): the plants a close-up would see
        # and the crops with the crop margin
        seen = tuple(as_location(p) for p in pmap.plants if p.id != w.id and dist(p.xy, w.xy) < 0.3)
        crops = tuple(
            as_location(p, plot.crop_margin_m) for p in pmap.crops if dist(p.xy, w.xy) < 0.8
        )
        cu = map_closeup(pctx, w, (*seen, *crops), pmap.ground_z)
        burn = "predicted"
        best = plan_clear(pctx, plot, cu, flame, pmap.canopies(), burn)
    except (StageError, PlanningError):
        return None
    short = best.required_m - best.gap.gap_m
    return PlannedKeepout(w.id, best, bool(short > plot.keepout_plan_slack_m), pose)
