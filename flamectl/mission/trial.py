"""The trial runner: the paper's pipeline (Fig. 3) end to end, through the hardware interfaces only.

Stages (each emits events into the trial folder, see :mod:`flamectl.mission.trialdir`):

1. ``detect`` — survey views from the end-effector RGB-D camera; every plant is detected
   (:mod:`.detect`) and located in odom (:mod:`.localize`); the target is the nearest plant that is
   a weed to flame (not in a crop row, not too tall, not too small, wholly in view). ``detected``.
2. ``flame_fit`` — the torch is lit at a safe parking pose (nozzle pointing down, where the body
   camera sees the flame side-on; gas only through the safety controller), thermal pairs are
   recorded, the gas closed, the pairs fitted (:mod:`.estimate`). Wind and buoyancy act in the
   world, so the flame is kept in odom axes relative to the nozzle: it tells where the heat of a
   downward nozzle lands for the current wind. ``park``, ``gas_open``, ``flame_confirmed``,
   ``gas_closed`` (from the controller), ``flame_fit`` (one per pair), ``flame_fit_summary``.
3. ``base`` — the stand-off pose (:mod:`.plan_base`) that puts the nozzle position the flame needs
   at the arm's flaming sweet spot; the base walks there. ``workspace``, ``base_goal``,
   ``base_arrived``.
4. ``locate`` — a close-up RGB-D view of the weed: centre, extent, neighbours, ground height
   (walking again if the nozzle target is off the sweet spot; another plant is tried if this one
   turns out to be a crop). ``weed_located`` (``target_rejected``).
5. ``flame_fit`` again at the flaming position (``flame_update``): the estimate updated here and
   now; then ``aim`` — the nozzle position whose predicted heat footprint is centred on the weed
   and stays inside its box (:func:`.aim.plan_aim`), from the height where the estimated flame's tip
   (continued by ``flame_extension``: the hot gas past the visible flame) just reaches the weed
   (the paper's flame-tip approach, ``min_penetration_m`` .. ``max_tip_reach_m`` past its top; the
   base stand-off is planned for that height); the arm moves there, the torch burns for
   ``dwell_s`` (its pairs are recorded and fitted afterwards, ``aim_fit``), the arm retreats.
   ``aim``, ``burn_end``.
6. ``verify`` — post-flame thermal image from the close-up pose, hot spot, reprojection into the
   RGB close-up (occlusion-checked), precision (top-down: inside the weed's box carried onto the
   plane of its top) and centre offset (:mod:`.verify`). ``verified``.

Flame fits longer than ``max_flame_length_m`` are implausible for the torch and not used; if the
pre-aim refit finds no safe parking pose, the first estimate is kept (``flame_update_skipped``).

The torch is only ever driven through :class:`flamectl.safety.TorchController` (arm / burn /
shutdown), whose context closes the gas on any exit; the arm never moves while the gas is open.
Ground truth (``robot.sim``) is never read here; :func:`flamectl.mission.truth.score_truth` adds it
to result.json afterwards.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.config.schema import Config
from flamectl.errors import (
    GeometryError,
    LockoutError,
    MissionAborted,
    SafetyError,
)
from flamectl.flame.params import FitParams
from flamectl.flame.tube import Tube, render_cylinder
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import compose, invert, look_at, transform_points
from flamectl.hardware.interfaces import Pose2D, RgbdFrame, Robot, ThermalFrame
from flamectl.mission.aim import (
    AimError,
    AimPlan,
    AimTarget,
    ArmModel,
    Neighbour,
    heat_footprint,
    mean_tube,
    nominal_tube,
    nozzle_rotation,
    plan_aim,
)
from flamectl.mission.chain import Chain, chain_of
from flamectl.mission.detect import Detector, box_pixels, make_detector
from flamectl.mission.estimate import FlameEstimate, ThermalPair, fit_pairs
from flamectl.mission.localize import (
    PlantLocation,
    SceneLocation,
    in_rows,
    locate_scene,
    nearest_plant,
)
from flamectl.mission.plan_base import (
    BodyShape,
    Plant,
    plan_base,
    sweet_spot,
    weed_in_arm,
)
from flamectl.mission.reach import IkHelper
from flamectl.mission.trialdir import TrialDir
from flamectl.mission.verify import evaluate, hotspot_mask, overlay, reproject_mask
from flamectl.mission.views import aim_camera, disk_points, free_pixel, region_clear

log = logging.getLogger(__name__)

Array = NDArray[np.float64]
STAGES = ("detect", "base", "locate", "flame_fit", "aim", "verify")


class StageError(MissionAborted):
    """A stage could not complete (nothing detected, unreachable, no flame fit...)."""


class NotATarget(StageError):
    """The close-up shows that the chosen plant is not a weed to flame (another is tried)."""


@dataclass
class RunCache:
    """What trials of one run share: the flaming sweet spot per body height, the IK seed table,
    and which camera/nozzle rolls the arm could reach last (tried first next time)."""

    reach_m: dict[tuple[float, float | None], float] = field(default_factory=dict)
    reach_h: dict[tuple[float, float | None], float] = field(default_factory=dict)
    ik_table: tuple[Array, Array, Array] | None = None
    camera_rolls: list[float] = field(default_factory=lambda: [0.0, 180.0, 90.0, -90.0])
    nozzle_rolls: list[float] = field(default_factory=lambda: [0.0, 180.0, 90.0, -90.0])
    tilts: list[float] = field(default_factory=lambda: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0])

    @staticmethod
    def prefer(order: list[float], value: float) -> None:
        """Move ``value`` to the front of ``order``."""
        if value in order:
            order.remove(value)
        order.insert(0, value)


@dataclass
class Mission:
    """One trial on an opened robot. Use :meth:`run` inside a torch-controller context."""

    robot: Robot
    config: Config
    td: TrialDir
    torch: Any  # flamectl.safety.TorchController
    flame_model: str = "arc"
    detector: Detector | None = None
    fit_params: FitParams | None = None
    cache: RunCache = field(default_factory=RunCache)
    on_stage: Callable[[str, str], None] | None = None
    poll: Callable[[], object] | None = None
    q_seed: Array | None = None
    # state filled as the trial goes
    ground_z: float = 0.0
    weed: PlantLocation | None = None
    closeup_q: Array | None = None
    closeup_clear: bool = False  # the close-up shows the weed wholly and off the torch
    closeup_frame: RgbdFrame | None = None
    closeup_T_odom_rgbd: Array | None = None
    neighbours: list[PlantLocation] = field(default_factory=list)
    flame_rel: tuple[Array, Array] | None = None
    flaming_h: float | None = None
    good_fits: list[tuple[Array, Array]] = field(default_factory=list)
    excluded: list[Array] = field(default_factory=list)
    all_plants: list[PlantLocation] = field(default_factory=list)
    rgbd_intrinsics: PinholeCamera | None = None
    _views: Iterator[SceneLocation] | None = None

    def __post_init__(self) -> None:
        self.m = self.config.mission
        self.detector = self.detector or make_detector(self.m)
        self.fit_params = self.fit_params or FitParams()
        self.ev = self.td.events
        self.threshold_K = float(
            self.config.flame_fit.threshold_K or self.config.safety.flame_threshold_K
        )
        self.thermal_cams = {n: c.intrinsics for n, c in self.robot.thermal.items()}
        self.ik = IkHelper(self.robot.arm, table=self.cache.ik_table)
        self.cache.ik_table = self.ik.table()

    # -- helpers ---------------------------------------------------------------------------
    def stage(self, name: str, detail: str = "") -> None:
        if self.poll is not None:
            self.poll()  # scheduled faults (--inject NAME@SECONDS) strike between stages too
        self.ev.emit("stage", name=name, detail=detail)
        if self.on_stage is not None:
            self.on_stage(name, detail)

    def chain(self, q: Array | None = None) -> Chain:
        return chain_of(self.robot, q)

    def arm_model(self, T_odom_body: Array | None = None) -> ArmModel:
        arm = self.robot.arm
        T_ob = np.asarray(self.robot.base.T_odom_body()) if T_odom_body is None else T_odom_body
        return ArmModel(
            lambda T, q: self.ik.solve(T, q),
            np.asarray(arm.joint_lower_rad),
            np.asarray(arm.joint_upper_rad),
            compose(T_ob, self.robot.extrinsics["T_body_arm"]),
            np.asarray(self.robot.extrinsics["T_ee_nozzle"]),
            check=lambda T_arm_ee: self.interlocks_ok(T_arm_ee, T_ob),
        )

    def move_q(self, q: Array) -> None:
        self.robot.arm.move_joints(
            np.asarray(q, dtype=np.float64), timeout_s=self.config.arm.move_timeout_s
        )
        self.q_seed = np.asarray(q, dtype=np.float64)

    def ik_for_camera(self, T_odom_cam: Array, key: str = "T_ee_rgbd") -> Array | None:
        T_odom_ee = compose(T_odom_cam, invert(self.robot.extrinsics[key]))
        T_arm_ee = compose(invert(self.chain().T_odom_arm), T_odom_ee)
        return self.ik.solve(T_arm_ee, self.q_seed)

    def read_rgbd(self, stage: str) -> tuple[RgbdFrame, Array]:
        if self.robot.rgbd is None:
            msg = "the mission needs the end-effector RGB-D camera (cameras.rgbd)"
            raise StageError(msg)
        frame = self.robot.rgbd.read(timeout_s=2.0)
        self.rgbd_intrinsics = frame.intrinsics
        ch = self.chain()
        T = ch.T_odom_rgbd
        self.td.add_rgbd(
            frame.color_bgr, frame.depth_m, frame.intrinsics, frame.t, stage, T, ch.T_body_rgbd
        )
        return frame, T

    def look_at_ground(
        self, target: Array, eyes: list[Array], accept: Callable[[Array], bool] | None = None
    ) -> Array | None:
        """Joint angles putting the RGB-D camera at one of ``eyes`` looking at ``target`` (odom).

        The camera's roll about its axis is free (detection does not care which way is up): the
        roll that worked last is tried first."""
        for eye in eyes:
            for roll in list(self.cache.camera_rolls):
                a = np.radians(roll)
                Rz = np.eye(4)
                Rz[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
                T = compose(look_at(eye, target, up=(0.0, 0.0, 1.0)), Rz)
                q = self.ik_for_camera(T)
                if q is not None and (accept is None or accept(q)):
                    RunCache.prefer(self.cache.camera_rolls, roll)
                    return q
        return None

    def torch_mask(
        self, key: str, camera: PinholeCamera, head_only: bool = False
    ) -> NDArray[np.bool_]:
        """The torch (burner head and its neck) in an end-effector camera's image (``key``: its
        ``T_ee_*`` extrinsic), dilated: both are mounted on the flange, so it never moves there."""
        ext = self.robot.extrinsics
        return self.head_mask(
            camera, compose(invert(ext[key]), ext["T_ee_nozzle"]), 0.5 if head_only else 1.0
        )

    def head_mask(
        self, camera: PinholeCamera, T_cam_nozzle: Array, safety_length_frac: float = 1.0
    ) -> NDArray[np.bool_]:
        """The burner head in a camera's image, dilated: the larger of the safety config's head
        (its length scaled by ``safety_length_frac``) and the flame fit's, with a margin."""
        import cv2

        p = self.fit_params
        assert p is not None
        sc = self.config.safety
        radius = max(getattr(sc, "nozzle_head_radius_m", 0.0), p.burner_radius_m) * 1.3
        sc_len = getattr(sc, "nozzle_head_length_m", 0.0) * safety_length_frac
        length = max(sc_len, p.burner_length_m) * 1.1
        m = render_cylinder(radius, -length, 0.01, camera, T_cam_nozzle)
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))
        return cv2.dilate(m.astype(np.uint8), k).astype(bool)

    def clear_view(
        self,
        target: Array,
        eyes: list[Array],
        key: str,
        camera: PinholeCamera,
        region: Array,
        blocked: NDArray[np.bool_] | None,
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
                    q = self.ik_for_camera(T, key)
                    if q is not None:
                        return q
        return None

    # -- 1. detect ---------------------------------------------------------------------------
    def survey(self) -> tuple[SceneLocation, PlantLocation]:
        """Look ahead (then to the sides) from a raised arm until a flaming target is in view."""
        self.stage("detect", "survey")
        if self._views is None:
            self._views = iter(self.survey_views())
        seen = 0
        for scene in self._views:
            seen += len(scene.plants)
            if scene.plants:
                try:
                    return scene, self.pick_target(scene)
                except StageError:
                    continue
        msg = f"detect: no weed to flame in any survey view ({seen} plants seen: crop rows or too tall)"
        raise StageError(msg)

    def explore(self) -> tuple[SceneLocation, PlantLocation]:
        """Survey; if no weed is in view, walk ahead (feet clear of every plant seen) and again."""
        for step in range(self.m.max_explore_steps + 1):
            try:
                return self.survey()
            except StageError:
                if step == self.m.max_explore_steps:
                    raise
            self.stage("detect", "walking on to look further")
            cur = self.robot.base.pose()
            body = BodyShape()
            goal = None
            for ahead in (
                self.m.explore_step_m,
                0.7 * self.m.explore_step_m,
                1.3 * self.m.explore_step_m,
            ):
                c, s_ = np.cos(cur.yaw), np.sin(cur.yaw)
                g = Pose2D(cur.x + ahead * c, cur.y + ahead * s_, cur.yaw, "odom")
                if not any(
                    body.covers(
                        g, p.center_odom[:2], p.radius_m, float(p.center_odom[2] - self.ground_z)
                    )
                    for p in self.all_plants
                ):
                    goal = g
                    break
            if goal is None:
                break
            self.stow()
            self.robot.base.walk_to(goal, timeout_s=self.config.base.walk_timeout_s)
            self._views = None
        msg = "detect: no weed to flame found while exploring"
        raise StageError(msg)

    def survey_views(self) -> Iterator[SceneLocation]:
        """The survey views, taken lazily, from where the robot stood when it started."""
        ch = self.chain()
        arm_p = ch.T_odom_arm[:3, 3]
        yaw = float(np.arctan2(ch.T_odom_body[1, 0], ch.T_odom_body[0, 0]))
        for turn_deg in (0.0, 35.0, -35.0, 65.0, -65.0):
            a = yaw + np.radians(turn_deg)
            d = np.array([np.cos(a), np.sin(a), 0.0])
            ground = np.array([arm_p[0], arm_p[1], self.ground_z]) + self.m.survey_range_m * d
            eyes = [
                arm_p + fwd * d + np.array([0.0, 0.0, up])
                for fwd, up in ((0.5, 0.15), (0.4, 0.25), (0.6, 0.05))
            ]
            q = self.look_at_ground(ground, eyes)
            if q is None:
                continue
            self.move_q(q)
            frame, T = self.read_rgbd("survey")
            scene = locate_scene(frame.color_bgr, frame.depth_m, frame.intrinsics, T, self.detector)
            if scene.ground_z is not None:
                self.ground_z = scene.ground_z
            self.all_plants.extend(scene.plants)
            yield scene

    def pick_target(self, scene: SceneLocation) -> PlantLocation:
        """The nearest flaming target (see :meth:`targets`)."""
        return self.targets(scene)[0]

    def targets(self, scene: SceneLocation) -> list[PlantLocation]:
        """Plants that are flaming targets, nearest first: not in a crop row, not taller than
        ``max_target_height_m`` (flaming works on young weeds; tall plants are crops or too big),
        not smaller than ``min_target_radius_m``, wholly in view, not excluded already."""
        body = self.robot.base.T_odom_body()[:2, 3]
        rows = in_rows(scene.plants)
        shape = scene.shape
        ok = [
            p
            for k, p in enumerate(scene.plants)
            if k not in rows
            and float(p.center_odom[2] - self.ground_z) <= self.m.max_target_height_m
            and p.radius_m >= self.m.min_target_radius_m
            and not touches_border(p.detection.bbox, shape)
            and not any(np.linalg.norm(p.center_odom[:2] - x) < 0.05 for x in self.excluded)
        ]
        if not ok:
            msg = f"detect: {len(scene.plants)} plants in view, none a flaming target (crop rows or too tall)"
            raise StageError(msg)
        return sorted(ok, key=lambda p: float(np.linalg.norm(p.center_odom[:2] - body)))

    # -- 2. base -----------------------------------------------------------------------------
    def burn(self, seconds: float, on_frames: Callable[[dict[str, ThermalFrame]], None]) -> Any:
        """Arm at the current flange pose and burn; one more ignition trial if the first fails
        (the controller enforces the purge time and locks out after its limit)."""
        for attempt in range(2):
            self.torch.arm(self.robot.arm.forward_kinematics())
            n_failed = len(self.ev.of("ignition_failed"))
            try:
                return self.torch.burn(seconds, on_frames=on_frames)
            except SafetyError:
                failed_ignition = len(self.ev.of("ignition_failed")) > n_failed
                if (
                    not failed_ignition
                    or attempt == 1
                    or isinstance(sys.exc_info()[1], LockoutError)
                ):
                    raise
                self.stage(
                    self.ev.of("stage")[-1].get("name", "flame_fit"), "ignition failed: retrying"
                )
        msg = "unreachable"  # pragma: no cover
        raise AssertionError(msg)

    def orientations(self, azimuth_rad: float) -> list[tuple[float, float, Array]]:
        """Candidate nozzle orientations (tilt°, roll°, R), the ones that worked last first."""
        return [
            (t, r, nozzle_rotation(azimuth_rad, np.radians(t), np.radians(r)))
            for t in self.cache.tilts
            for r in self.cache.nozzle_rolls
        ]

    def remember(self, tilt: float, roll: float) -> None:
        RunCache.prefer(self.cache.tilts, tilt)
        RunCache.prefer(self.cache.nozzle_rolls, roll)

    def vertical(self, roll_deg: float) -> Array:
        """The nozzle pointing straight down (the flaming orientation), rolled about its axis."""
        return nozzle_rotation(0.0, 0.0, np.radians(roll_deg))

    def nozzle_reach(self, flaming_h: float | None = None) -> tuple[float, float]:
        """(distance ahead of the arm base, height above the ground) of the flaming sweet spot for
        the nozzle: straight ahead, pointing down, the middle of the distances the arm reaches
        at the flaming height ``flaming_h`` (None or lower than the arm gets: just above the lowest
        it can get there)."""
        T_ob = np.asarray(self.robot.base.T_odom_body())
        h = round(float(T_ob[2, 3] - self.ground_z), 2)
        want = None if flaming_h is None else round(float(flaming_h) / 0.02) * 0.02
        key = (h, want)
        if key in self.cache.reach_m:
            return self.cache.reach_m[key], self.cache.reach_h[key]
        self.stage("base", "finding the flaming workspace")
        T0 = np.eye(4)
        T0[2, 3] = self.ground_z + h
        arm = self.arm_model(T0)
        ax = arm.T_odom_arm[:3, 3]

        def ok(r: float, hz: float) -> bool:
            for roll in list(self.cache.nozzle_rolls):
                T = np.eye(4)
                T[:3, :3] = self.vertical(roll)
                T[:3, 3] = [ax[0] + r, ax[1], self.ground_z + hz]
                if arm.solve(T, None) is not None:
                    RunCache.prefer(self.cache.nozzle_rolls, roll)
                    return True
            return False

        # the lowest height reachable half a metre ahead, then the distances at 3 cm above it
        # (or at the flaming height asked for, if higher)
        hz = None
        for cand in np.arange(
            max(self.m.min_nozzle_height_m, 0.15), self.m.max_nozzle_height_m, 0.02
        ):
            if ok(0.5, float(cand)):
                hz = float(cand)
                break
        if hz is None:
            msg = "base planning: the arm cannot point the nozzle down anywhere half a metre ahead"
            raise StageError(msg)
        hz = max(hz + 0.03, min(want, self.m.max_nozzle_height_m) if want is not None else 0.0)
        r = sweet_spot(lambda d: ok(d, hz), lo_m=0.3, hi_m=0.75, step_m=0.025)
        self.cache.reach_m[key] = r
        self.cache.reach_h[key] = hz
        self.ev.emit("workspace", reach_m=r, nozzle_height_m=round(hz, 3), body_height_m=h)
        return r, hz

    def flaming_height(self, weed_top_z: float) -> float | None:
        """The nozzle height above the ground at which the estimated flame's tip (continued by
        ``flame_extension``) just reaches the weed's top (the paper's flame-tip approach), or None
        (no estimate yet, or tip-aiming off)."""
        if self.flame_rel is None or self.m.max_tip_reach_m is None:
            return None
        from flamectl.mission.aim import extend_tube

        t = extend_tube(Tube(self.flame_rel[0], self.flame_rel[1]), self.m.flame_extension)
        drop = -float(np.min(t.center[:, 2]))
        return (
            weed_top_z
            - self.ground_z
            + drop
            - 0.5 * (self.m.min_penetration_m + self.m.max_tip_reach_m)
        )

    def nozzle_target(self, weed_xy: Array, weed_top_z: float) -> Array:
        """Where the nozzle must be (odom x, y) for the estimated flame's heat to land on the weed."""
        if self.flame_rel is None:
            return np.asarray(weed_xy, dtype=np.float64)[:2]
        self.flaming_h = self.flaming_height(weed_top_z)
        _, hz = self.nozzle_reach(self.flaming_h)
        fp = heat_footprint(
            Tube(self.flame_rel[0], self.flame_rel[1]),
            np.eye(3),
            weed_top_z - (self.ground_z + hz),
            0.004,
            self.m.flame_extension,
        )
        if fp.empty:
            return np.asarray(weed_xy, dtype=np.float64)[:2]
        return np.asarray(weed_xy, dtype=np.float64)[:2] - fp.centroid

    def plan_and_walk(self, aim_xy: Array, plants: list[PlantLocation]) -> None:
        """Walk so that ``aim_xy`` (where the nozzle must be) lies at the arm's flaming sweet spot."""
        self.stage("base", "planning")
        reach, _ = self.nozzle_reach(self.flaming_h)
        others = [
            Plant(
                (float(p.center_odom[0]), float(p.center_odom[1])),
                p.radius_m,
                float(p.center_odom[2] - self.ground_z),
            )
            for p in plants
        ]
        cur = self.robot.base.pose()
        goal = plan_base(
            aim_xy,
            cur,
            others,
            arm_xy=self.robot.extrinsics["T_body_arm"][:2, 3],
            reach_m=reach,
            body=BodyShape(),
        )
        self.ev.emit(
            "base_goal",
            reach_m=round(reach, 3),
            aim_xy=[round(float(v), 4) for v in aim_xy[:2]],
            **goal.to_record(),
        )
        self.stage("base", f"walking {np.hypot(goal.pose.x - cur.x, goal.pose.y - cur.y):.2f} m")
        self.stow()
        self.robot.base.walk_to(goal.pose, timeout_s=self.config.base.walk_timeout_s)
        got = self.robot.base.pose()
        self.ev.emit(
            "base_arrived",
            pose={"x": round(got.x, 4), "y": round(got.y, 4), "yaw": round(got.yaw, 4)},
            error_m=round(float(np.hypot(got.x - goal.pose.x, got.y - goal.pose.y)), 4),
        )

    def stow(self) -> None:
        """Arm folded over the body for walking (the first survey seed pose kept as IK seed)."""
        q = np.asarray(self.robot.arm.joint_positions(), dtype=np.float64)
        lo, hi = (
            np.asarray(self.robot.arm.joint_lower_rad),
            np.asarray(self.robot.arm.joint_upper_rad),
        )
        home = np.clip(np.zeros_like(q), lo + 1e-3, hi - 1e-3)
        if np.max(np.abs(q - home)) > 1e-2:
            self.robot.arm.move_joints(home, timeout_s=self.config.arm.move_timeout_s)

    # -- 3. locate ---------------------------------------------------------------------------
    def closeup(self, expect_xy: Array, radius_m: float | None = None) -> PlantLocation:
        """The close-up RGB-D view of the weed expected at ``expect_xy`` (of about ``radius_m``):
        the weed wholly in view and clear of the torch (which hangs in the lower middle of the
        image), so that neither its box nor the hot spot later is cut by it."""
        self.stage("locate", "close-up")
        ch = self.chain()
        arm_xy = ch.T_odom_arm[:3, 3]
        tgt = np.array([expect_xy[0], expect_xy[1], self.ground_z])
        d = tgt - arm_xy
        d[2] = 0.0
        d /= max(float(np.linalg.norm(d)), 1e-9)
        hgt = self.m.closeup_height_m
        eyes = [
            tgt - back * d + np.array([0.0, 0.0, h])
            for h in (hgt, hgt - 0.08, hgt + 0.08)
            for back in (0.2, 0.3, 0.1)
        ]
        q = None
        if self.m.clear_closeup and self.rgbd_intrinsics is not None and radius_m is not None:
            cam = self.rgbd_intrinsics
            blocked = self.torch_mask("T_ee_rgbd", cam)
            for grow in (1.3, 1.1):
                region = disk_points(tgt, grow * radius_m + 0.02, self.ground_z)
                q = self.clear_view(tgt, eyes, "T_ee_rgbd", cam, region, blocked)
                if q is not None:
                    break
        self.closeup_clear = q is not None
        if q is None:
            q = self.look_at_ground(tgt, eyes)
        if q is None:
            msg = (
                f"locate: no arm pose gives a close-up of the weed at ({tgt[0]:.2f}, {tgt[1]:.2f})"
            )
            raise StageError(msg)
        self.move_q(q)
        frame, T = self.read_rgbd("closeup")
        scene = locate_scene(frame.color_bgr, frame.depth_m, frame.intrinsics, T, self.detector)
        if scene.ground_z is not None:
            self.ground_z = scene.ground_z
        weed = nearest_plant(scene, expect_xy)
        if weed is None or np.linalg.norm(weed.center_odom[:2] - expect_xy[:2]) > 0.25:
            msg = "locate: the weed is not in the close-up view"
            raise StageError(msg)
        height = float(weed.center_odom[2] - self.ground_z)
        if height > self.m.max_target_height_m:
            msg = f"locate: the plant is {height:.2f} m tall in the close-up: not a weed to flame (crop?)"
            raise NotATarget(msg)
        self.weed = weed
        self.neighbours = [p for p in scene.plants if p is not weed]
        self.closeup_q = np.asarray(self.robot.arm.joint_positions(), dtype=np.float64)
        self.closeup_frame = frame
        self.closeup_T_odom_rgbd = T
        self.td.write_image("verify/closeup_rgb.png", frame.color_bgr)
        return weed

    def locate(self, scene: SceneLocation, target: PlantLocation) -> PlantLocation:
        """Walk to the weed, take the close-up; walk again if the nozzle target is off the sweet spot."""
        others = [p for p in scene.plants if p is not target]
        aim_xy = self.nozzle_target(target.center_odom[:2], float(target.center_odom[2]))
        self.plan_and_walk(aim_xy, [*others, target])
        expect = target.center_odom[:2]
        arm_xy = self.robot.extrinsics["T_body_arm"][:2, 3]
        radius = target.radius_m
        for attempt in range(self.m.max_base_corrections + 1):
            weed = self.closeup(expect, radius)
            radius = weed.radius_m
            aim_xy = self.nozzle_target(weed.center_odom[:2], float(weed.center_odom[2]))
            wx, wy = weed_in_arm(self.robot.base.pose(), weed.center_odom, arm_xy)
            nx, ny = weed_in_arm(self.robot.base.pose(), aim_xy, arm_xy)
            reach, _ = self.nozzle_reach(self.flaming_h)
            off = float(np.hypot(nx - reach, ny))
            self.ev.emit(
                "weed_located",
                attempt=attempt,
                ground_z=round(self.ground_z, 4),
                weed_in_arm=[round(wx, 4), round(wy, 4)],
                nozzle_in_arm=[round(nx, 4), round(ny, 4)],
                off_sweet_spot_m=round(off, 4),
                neighbours=[p.to_record() for p in self.neighbours],
                **weed.to_record(),
            )
            if off <= self.m.reach_tolerance_m or attempt == self.m.max_base_corrections:
                return weed
            expect = weed.center_odom[:2]
            self.plan_and_walk(aim_xy, [*self.neighbours, weed])
        return weed  # pragma: no cover

    # -- 4./5. flame, aim --------------------------------------------------------------------
    def interlocks_ok(self, T_arm_ee: Array, T_odom_body: Array | None = None) -> bool:
        """Whether the safety controller's pose interlocks would allow a burn at this flange pose."""
        from flamectl.safety import interlocks as il

        model = self.torch.model
        T_ob = np.asarray(self.robot.base.T_odom_body()) if T_odom_body is None else T_odom_body
        T_bn = model.T_body_nozzle(T_arm_ee)
        return (
            il.check_nozzle_horizon(T_ob, T_bn, self.config.safety) is None
            and il.check_keep_out(model, T_arm_ee, self.config.safety) is None
        )

    def aim_target(self) -> AimTarget:
        """The weed as the aim planner sees it: centre, extent, its box on the target plane."""
        assert (
            self.weed is not None
            and self.closeup_frame is not None
            and self.closeup_T_odom_rgbd is not None
        )
        z = float(self.weed.center_odom[2]) if self.m.aim_plane == "plant" else self.ground_z
        nbs = tuple(
            Neighbour((float(p.center_odom[0]), float(p.center_odom[1])), p.radius_m)
            for p in self.neighbours
        )
        region = box_on_plane(
            self.weed.detection.bbox, self.closeup_frame.intrinsics, self.closeup_T_odom_rgbd, z
        )
        return AimTarget(
            (float(self.weed.center_odom[0]), float(self.weed.center_odom[1]), z),
            self.weed.radius_m,
            self.ground_z,
            nbs,
            region=region,
            margin_m=self.m.footprint_margin_m,
        )

    def park_pose(
        self, R: Array, tube: Tube, arm: ArmModel, q_near: Array | None = None
    ) -> tuple[Array, Array] | None:
        """A safe pose of orientation ``R`` where the body camera sees the whole flame side-on.

        The nominal flame's middle is put on the body camera's optical axis, as near as the flame
        (with its tip bent up to ``bend`` either way) still fits in the image with a margin; the
        flame, stretched by 30 %, must stay clear of the ground and of every known plant."""
        ch = self.chain()
        cam = "cam0" if "cam0" in self.robot.thermal else next(iter(self.robot.thermal))
        T_oc = ch.T_odom_cam(cam)
        intr = self.thermal_cams[cam]
        n = len(tube.center)
        mid_h = tube.center[n // 2]
        length = float(np.sum(np.linalg.norm(np.diff(tube.center, axis=0), axis=1)))
        bend = 0.2 * length
        tip = tube.center[-1]
        probes_h = [tube.center, tip + [[bend, 0, 0], [-bend, 0, 0], [0, bend, 0], [0, -bend, 0]]]
        probes = np.concatenate(probes_h)
        long_h = tube.center * 1.1
        plants = [*([self.weed] if self.weed else []), *self.neighbours]
        for dist in np.arange(0.40, 0.95, 0.025):
            m = T_oc[:3, 3] + dist * T_oc[:3, 2]
            T = np.eye(4)
            T[:3, :3] = R
            T[:3, 3] = m - R @ mid_h
            uv = intr.project(transform_points(invert(T_oc), transform_points(T, probes)))
            if not np.all(intr.in_image(uv, margin_px=3)):
                continue
            if not intr.in_image(uv[:1], margin_px=10)[
                0
            ]:  # the nozzle well inside (burner masking)
                continue
            low = transform_points(T, long_h)
            floor = self.ground_z + 0.03
            for p in plants:
                near = np.min(np.linalg.norm(low[:, :2] - p.center_odom[:2], axis=1))
                if near < p.radius_m + 0.1:
                    floor = max(floor, float(p.center_odom[2]) + 0.06)
            if float(np.min(low[:, 2])) - float(np.max(tube.radius)) < floor:
                continue
            sol = arm.solve(T, q_near if q_near is not None else self.q_seed)
            if sol is None:
                continue
            q, T_arm_ee, _ = sol
            if not self.interlocks_ok(T_arm_ee):
                continue
            return q, T_arm_ee
        return None

    def record_pairs(
        self, stage: str, sink: list[ThermalPair]
    ) -> Callable[[dict[str, ThermalFrame]], None]:
        """An ``on_frames`` callback: store each complete pair (capture session + memory)."""
        ses = self.td.session(self.thermal_cams, self.threshold_K)
        wind = self.config.sim.wind if self.robot.sim is not None else None

        def on_frames(frames: dict[str, ThermalFrame]) -> None:
            if len(frames) < len(self.thermal_cams):
                return
            if any(f.ffc_in_progress for f in frames.values()):
                return
            ch = self.chain()
            Tcn = {n: ch.T_cam_nozzle(n) for n in frames}
            g = ch.gravity_nozzle()
            images = {n: f.temp_K for n, f in frames.items()}
            t = max(f.t for f in frames.values())
            labels: dict[str, Any] = {"stage": stage}
            if wind:
                labels["wind"] = wind
            fid = ses.add(images, Tcn, t, g, labels)
            sink.append(ThermalPair(images, Tcn, g, t, fid))

        return on_frames

    def fit(self, pairs: list[ThermalPair], stage: str) -> FlameEstimate:
        def on_record(rec: dict[str, Any]) -> None:
            rec = {**rec, "stage": stage}
            self.td.add_fit(rec)
            if "error" in rec:
                self.ev.emit("flame_fit", id=rec["id"], stage=stage, error=rec["error"])
            else:
                score = rec.get("score", {})
                self.ev.emit(
                    "flame_fit",
                    id=rec["id"],
                    stage=stage,
                    model=rec.get("model"),
                    ms=rec.get("ms"),
                    tip=rec["center"][-1],
                    iou={c: s.get("iou") for c, s in score.items()},
                )

        return fit_pairs(
            pairs, self.thermal_cams, self.threshold_K, self.flame_model, self.fit_params, on_record
        )

    def estimate_flame(self, stage: str) -> FlameEstimate:
        """Light the torch at a safe parking pose (nozzle pointing down, where the body camera
        sees the flame), record thermal pairs, close the gas, fit them. The flame is kept in odom
        axes relative to the nozzle (``flame_rel``): wind and buoyancy act in the world, so for a
        nozzle pointing straight down it holds for any position and roll."""
        self.stage("flame_fit", "parking pose")
        arm = self.arm_model()
        nominal = nominal_tube(self.m.nominal_flame_length_m)
        chosen = None
        for roll in list(self.cache.nozzle_rolls):
            R = self.vertical(roll)
            park = self.park_pose(R, nominal, arm)
            if park is not None:
                chosen = (roll, R, park)
                RunCache.prefer(self.cache.nozzle_rolls, roll)
                break
        if chosen is None:
            msg = "flame_fit: no safe parking pose where the thermal cameras see the flame"
            raise StageError(msg)
        roll, R, (q_park, _) = chosen
        self.move_q(q_park)
        T_park = self.chain().T_odom_nozzle
        self.ev.emit(
            "park",
            stage=stage,
            q=[round(float(v), 5) for v in q_park],
            roll_deg=roll,
            nozzle_odom=[round(float(v), 4) for v in T_park[:3, 3]],
            nozzle_dir_odom=[round(float(v), 4) for v in T_park[:3, 2]],
        )
        pairs: list[ThermalPair] = []
        self.stage("flame_fit", "burning")
        seconds = min(max(self.m.fit_frames / 8.0 + 0.25, 0.5), self.config.safety.max_burn_s)
        self.burn(seconds, self.record_pairs(stage, pairs))
        self.stage("flame_fit", f"fitting {min(len(pairs), self.m.fit_frames)} pairs")
        est = self.fit(pairs[-self.m.fit_frames :], stage)
        if not est.ok:
            msg = f"flame_fit: {len(est.errors)} pairs, none fitted ({est.errors[:1]})"
            raise StageError(msg)
        Rp = T_park[:3, :3]
        good = [
            (t.center @ Rp.T, t.radius)
            for t, rec in zip(est.tubes, [r for r in est.records if "error" not in r], strict=True)
            if fit_iou(rec) >= self.m.min_fit_iou and tube_length(t) <= self.m.max_flame_length_m
        ]
        self.ev.emit(
            "flame_fit_summary", stage=stage, roll_deg=roll, n_good=len(good), **est.summary()
        )
        self.good_fits.extend(good)
        if not self.good_fits:
            msg = (
                f"flame_fit: no fit reproduces the thermal views (IoU >= {self.m.min_fit_iou:g}) "
                f"with a plausible length (<= {self.m.max_flame_length_m:g} m)"
            )
            raise StageError(msg)
        med = mean_tube(
            consensus([Tube(c, r) for c, r in self.good_fits[-2 * self.m.fit_frames :]])
        )
        self.flame_rel = (med.center, med.radius)
        return est

    def plan_flaming(self) -> tuple[Array, Tube, AimPlan]:
        """The flaming pose for the estimated flame (nozzle down; the roll the arm reaches)."""
        assert self.flame_rel is not None
        self.stage("aim", "planning")
        arm = self.arm_model()
        target = self.aim_target()
        last: AimError | None = None
        for roll in list(self.cache.nozzle_rolls):
            R = self.vertical(roll)
            tube = Tube(self.flame_rel[0] @ R, self.flame_rel[1])  # odom axes → this {H}
            try:
                plan = plan_aim(
                    tube,
                    R,
                    target,
                    arm,
                    min_nozzle_height_m=self.m.min_nozzle_height_m,
                    max_nozzle_height_m=self.m.max_nozzle_height_m,
                    q_seed=self.q_seed,
                    max_ik=6,
                    model=self.m.aim_footprint,
                    extension=self.m.flame_extension,
                    min_penetration_m=self.m.min_penetration_m,
                    max_tip_reach_m=self.m.max_tip_reach_m,
                )
            except AimError as err:
                last = err
                continue
            RunCache.prefer(self.cache.nozzle_rolls, roll)
            return R, tube, plan
        raise StageError(str(last) if last else "aim: no flaming pose")

    def aim_and_flame(self, R: Array, tube: Tube, plan: AimPlan) -> None:
        self.stage("aim", "moving to the flaming pose")
        self.ev.emit("aim", model=self.flame_model, **plan.to_record())
        self.move_to_plan(plan)
        pairs: list[ThermalPair] = []
        remaining = self.m.dwell_s
        burned = 0.0
        for _ in range(3):
            self.stage("aim", f"flaming {remaining:.1f} s")
            res = self.burn(
                min(remaining, self.config.safety.max_burn_s), self.record_pairs("aim_fit", pairs)
            )
            burned += res.burn_s
            remaining = self.m.dwell_s - burned
            if res.completed or remaining < 0.2:
                break
        self.ev.emit("burn_end", burn_s=round(burned, 3), dwell_s=self.m.dwell_s)
        self.stage("aim", "retreat")
        self.retreat(plan)
        if pairs and self.m.update_frames > 0:
            est = self.fit(pairs[-self.m.update_frames :], "aim_fit")
            if est.ok:
                self.ev.emit("flame_fit_summary", stage="aim_fit", **est.summary())

    def sight(self, R: Array, tube: Tube, plan: AimPlan) -> tuple[Array, Tube, AimPlan]:
        """A short sighting burn at the flaming pose, then the hot spot it left measured as the
        verification does; the flame estimate is corrected by where that heat landed relative to
        where the planner meant it to land and the flaming pose planned again (if that fails, or the
        measurement is not to be trusted, the first plan stands). Whatever the fit got wrong steadily
        (model error, the side camera's depth, calibration) shows up there; the wind's changes
        from second to second do not, which is why the shift is capped."""
        assert self.weed is not None and self.flame_rel is not None
        self.stage("aim", "sighting burn")
        self.ev.emit("aim", model=self.flame_model, sighting=True, **plan.to_record())
        self.move_to_plan(plan)
        pairs: list[ThermalPair] = []
        res = self.burn(
            min(self.m.sighting_s, self.config.safety.max_burn_s),
            self.record_pairs("sighting", pairs),
        )
        self.retreat(plan)

        def keep(reason: str, **kw: Any) -> tuple[Array, Tube, AimPlan]:
            self.ev.emit("sighting", corrected=False, reason=reason, **kw)
            return R, tube, plan

        if not res.completed or res.burn_s < 0.5 * self.m.sighting_s:
            return keep(f"the sighting burn ended early ({res.burn_s:.2f} s)")
        hidden = self.weed_hidden_by_torch()
        if hidden > self.m.max_sighting_hidden:
            # the measured hot spot would lose the part behind the torch: a false miss
            return keep(f"{100 * hidden:.0f} % of the weed's close-up box is behind the torch")
        try:
            vr, _ = self.measure_hotspot("sighting")
        except (StageError, GeometryError) as err:
            return keep(f"no measurement: {err}")
        if vr.hotspot_center_odom is None:
            return keep("no hot spot")
        # against where the planner meant the heat to land (it may keep off a neighbour on purpose)
        miss = np.asarray(vr.hotspot_center_odom[:2]) - np.asarray(plan.footprint_center[:2])
        miss_r = [round(float(v), 4) for v in miss]
        n = float(np.linalg.norm(miss))
        if n > self.m.max_sighting_shift_m:
            return keep(f"miss {n:.3f} m > max_sighting_shift_m", miss_m=miss_r)
        plane_depth = float(plan.T_odom_nozzle[2, 3]) - float(self.aim_target().center[2])
        if plane_depth < 0.05:
            return keep(f"the nozzle is only {plane_depth:.3f} m above the weed", miss_m=miss_r)
        before = self.flame_rel
        self.flame_rel = (shear_flame(before[0], miss, plane_depth), before[1])
        try:
            R2, tube2, plan2 = self.plan_flaming()
        except StageError as err:
            self.flame_rel = before
            return keep(f"no flaming pose for the corrected flame: {err}", miss_m=miss_r)
        self.ev.emit(
            "sighting",
            corrected=True,
            miss_m=miss_r,
            nozzle_shift_m=[
                round(float(v), 4) for v in plan2.T_odom_nozzle[:2, 3] - plan.T_odom_nozzle[:2, 3]
            ],
        )
        return R2, tube2, plan2

    def weed_hidden_by_torch(self) -> float:
        """Share (0..1) of the weed's box in the close-up that the torch covers."""
        assert self.weed is not None and self.closeup_frame is not None
        if self.closeup_clear:
            return 0.0
        blocked = self.torch_mask("T_ee_rgbd", self.closeup_frame.intrinsics)
        x0, y0, x1, y1 = box_pixels(self.weed.detection.bbox, blocked.shape)
        box = blocked[y0:y1, x0:x1]
        return float(box.mean()) if box.size else 1.0

    def above_plan(self, plan: AimPlan, dz_m: float) -> None:
        """To the flaming pose's nozzle raised by ``dz_m`` (same orientation), if reachable."""
        T = plan.T_odom_nozzle.copy()
        T[2, 3] += dz_m
        sol = self.arm_model().solve(T, plan.q)
        if sol is not None:
            self.move_q(sol[0])

    def move_to_plan(self, plan: AimPlan) -> None:
        """To the flaming pose, from above (the flame path stays clear of the weed on the way)."""
        self.above_plan(plan, 0.08)
        self.move_q(plan.q)

    def retreat(self, plan: AimPlan) -> None:
        self.above_plan(plan, 0.12)

    # -- 6. verify ---------------------------------------------------------------------------
    def measure_hotspot(self, label: str) -> tuple[Any, dict[str, Any]]:
        """The hot spot on the weed now, measured as the paper does (post-flame thermal image,
        thresholded, reprojected into the RGB close-up; :func:`flamectl.mission.verify.evaluate`):
        the result and its details; images are written under ``verify/<label>_*``."""
        assert (
            self.closeup_q is not None and self.closeup_frame is not None and self.weed is not None
        )
        assert self.closeup_T_odom_rgbd is not None
        cam = "cam1" if "cam1" in self.robot.thermal else next(iter(self.robot.thermal))
        q_post = self.verify_q(cam) if self.m.verify_view == "thermal" else None
        self.move_q(self.closeup_q if q_post is None else q_post)
        self.ev.emit("verify_pose", closeup=q_post is None)
        tf = self.robot.thermal[cam].read(timeout_s=2.0)
        for _ in range(10):
            if not tf.ffc_in_progress:
                break
            tf = self.robot.thermal[cam].read(timeout_s=2.0)
        _, T_post = self.read_rgbd(label)
        ch = self.chain()
        T_odom_th = ch.T_odom_cam(cam)
        intr = self.thermal_cams[cam]
        burner = self.burner_mask(cam, ch)
        # every hot region counts (heat blown off the weed in a second patch is flamed area too)
        hot_th, thr = hotspot_mask(
            tf.temp_K, self.m.hotspot_delta_K, exclude=burner, keep="all", min_area_px=3
        )
        pre = self.closeup_frame
        T_th_rgbd = compose(invert(T_odom_th), self.closeup_T_odom_rgbd)
        hot_rgb = reproject_mask(hot_th, intr, pre.depth_m, pre.intrinsics, T_th_rgbd)
        # the torch in the close-up is no flamed surface (it is elsewhere when the thermal image is
        # taken, and could borrow the hot spot behind it)
        hot_rgb &= ~self.torch_mask("T_ee_rgbd", pre.intrinsics)
        bbox = self.weed.detection.bbox
        vr = evaluate(
            hot_rgb,
            bbox,
            pre.depth_m,
            pre.intrinsics,
            self.closeup_T_odom_rgbd,
            self.weed.center_odom,
            thr,
            region_odom=box_on_plane(
                bbox, pre.intrinsics, self.closeup_T_odom_rgbd, float(self.weed.center_odom[2])
            ),
        )
        ses = self.td.session(self.thermal_cams, self.threshold_K)
        ses.add(
            {cam: tf.temp_K},
            {cam: ch.T_cam_nozzle(cam)},
            tf.t,
            ch.gravity_nozzle(),
            {"stage": label},
        )
        pfx = "verify/" if label == "post_flame" else f"verify/{label}_"
        self.td.write_thermal(f"{pfx}post_thermal.png", tf.temp_K)
        self.td.write_image(f"{pfx}hotspot_thermal.png", (hot_th * 255).astype(np.uint8))
        self.td.write_image(f"{pfx}hotspot_rgb.png", (hot_rgb * 255).astype(np.uint8))
        self.td.write_image(f"{pfx}overlay.png", overlay(pre.color_bgr, hot_rgb, bbox))
        details = {
            **vr.to_record(),
            "camera": cam,
            "hot_thermal_px": int(hot_th.sum()),
            "weed_bbox": list(bbox),
            "weed_center_px": list(self.weed.detection.center_px),
            "weed_center_odom": self.weed.center_odom.tolist(),
            "weed_radius_m": self.weed.radius_m,
            "T_odom_thermal": T_odom_th.tolist(),
            "T_odom_rgbd_closeup": self.closeup_T_odom_rgbd.tolist(),
            "T_odom_rgbd_post": T_post.tolist(),
        }
        self.td.write_json(f"{pfx}verify.json", details)
        return vr, details

    def verify(self) -> dict[str, Any]:
        self.stage("verify", "post-flame images")
        assert self.weed is not None
        vr, _ = self.measure_hotspot("post_flame")
        bbox = self.weed.detection.bbox
        thr = vr.threshold_K
        self.ev.emit(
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
        return {
            "precision": vr.precision,
            "center_offset_cm": vr.center_offset_cm,
            "weed_bbox": [round(float(v), 2) for v in bbox],
            "hotspot_center": [round(v, 2) for v in vr.hotspot_center]
            if vr.hotspot_center
            else None,
            "weed_center_odom": [round(float(v), 5) for v in self.weed.center_odom],
            "hotspot_center_odom": [round(v, 5) for v in vr.hotspot_center_odom]
            if vr.hotspot_center_odom
            else None,
        }

    def verify_q(self, cam: str) -> Array | None:
        """A post-flame pose for the end-effector thermal camera: the weed (its box on the plane
        of its top, with a margin for heat blown past it) wholly in view, clear of the burner head,
        from above; None if the camera is not on the end effector or no such pose is reachable."""
        key = f"T_ee_{cam}"
        if key not in self.robot.extrinsics or self.weed is None or self.closeup_frame is None:
            return None
        assert self.closeup_T_odom_rgbd is not None
        intr = self.thermal_cams[cam]
        blocked = self.torch_mask(key, intr, head_only=True)
        w = self.weed.center_odom
        corners = box_on_plane(
            self.weed.detection.bbox,
            self.closeup_frame.intrinsics,
            self.closeup_T_odom_rgbd,
            float(w[2]),
        )
        r = self.weed.radius_m
        if corners is not None:
            r = max(float(np.max(np.linalg.norm(np.asarray(corners) - w[:2], axis=1))), r)
        # from where the close-up was taken (along its line of sight to the weed, farther if the
        # weed does not fit in the free part of the image): the thermal view and the close-up depth
        # then see the same surfaces (little parallax for the reprojection)
        eye0 = self.closeup_T_odom_rgbd[:3, 3]
        tgt = np.array([w[0], w[1], float(w[2])])
        los = eye0 - tgt
        d0 = float(np.linalg.norm(los))
        los /= max(d0, 1e-9)
        up = np.array([0.0, 0.0, 1.0])
        dirs = [los, up, (los + up) / np.linalg.norm(los + up)]
        for margin in (0.05, 0.03, 0.0):
            region = disk_points(tgt, r + margin, float(w[2]))
            for dirn in dirs:
                eyes = [tgt + dist * dirn for dist in (d0, d0 + 0.1, d0 + 0.2, d0 + 0.3, d0 + 0.4)]
                q = self.clear_view(tgt, eyes, key, intr, region, blocked)
                if q is not None:
                    return q
        return None

    def burner_mask(self, cam: str, ch: Chain) -> NDArray[np.bool_]:
        """The torch head in a thermal view (hot metal after a burn, not flamed ground)."""
        return self.head_mask(self.thermal_cams[cam], ch.T_cam_nozzle(cam))

    # -- all ---------------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        t0 = self.robot.clock.now()
        self.robot.base.stand()
        self.ground_z = 0.0  # odom z = 0 at the ground where the base started; refined from depth
        scene, target = self.explore()
        self.ev.emit(
            "detected",
            n=len(scene.plants),
            detector=self.detector.name if self.detector else None,
            target=target.to_record(),
            plants=[p.to_record() for p in scene.plants],
        )
        self.estimate_flame("flame_fit")  # the flame for this wind, before choosing where to stand
        for attempt in range(3):
            try:
                self.locate(scene, target)
                break
            except NotATarget as err:
                self.ev.emit(
                    "target_rejected",
                    reason=str(err),
                    center_odom=[round(float(v), 4) for v in target.center_odom],
                )
                self.excluded.append(target.center_odom[:2].copy())
                if self.weed is not None:
                    self.excluded.append(self.weed.center_odom[:2].copy())
                self.weed = None
                if attempt == 2:
                    raise
                pool = SceneLocation(self.all_plants, self.ground_z, scene.T_odom_rgbd, None)
                try:
                    target = self.pick_target(pool)
                    scene = pool
                except StageError:
                    self._views = None  # survey again from where the robot stands now
                    scene, target = self.survey()
        if self.m.refit_before_aim:
            try:
                self.estimate_flame("flame_update")  # again, here and now
            except StageError as err:
                if self.flame_rel is None:
                    raise
                # no safe parking pose here (the weed under it) or no fit: keep the first estimate
                self.ev.emit("flame_update_skipped", reason=str(err))
        R, tube, plan = self.plan_flaming()
        if self.m.sighting_s > 0:
            R, tube, plan = self.sight(R, tube, plan)
        self.aim_and_flame(R, tube, plan)
        out = self.verify()
        self.stow()
        out["sim_time_s"] = round(self.robot.clock.now() - t0, 3)
        return out


def shear_flame(center: Array, shift_xy: Array, plane_depth_m: float) -> Array:
    """The flame (centre points (N, 3) relative to a nozzle pointing down, odom axes) moved so
    that it lands ``shift_xy`` (m) further where it crosses the plane ``plane_depth_m`` below the
    nozzle: each point shifted in proportion to its depth (the nozzle stays put)."""
    c = np.asarray(center, dtype=np.float64)
    depth = np.clip(-c[:, 2], 0.0, None) / max(plane_depth_m, 1e-3)
    out = c.copy()
    out[:, :2] += depth[:, None] * np.asarray(shift_xy, dtype=np.float64)[None, :2]
    return out


def consensus(tubes: list[Tube], min_tol_m: float = 0.04) -> list[Tube]:
    """The fits that agree: tips within ``max(min_tol_m, 2 × median deviation)`` of the median tip
    (a fit caught on a flicker or a partial view is dropped before the point-wise median)."""
    if len(tubes) < 3:
        return tubes
    tips = np.array([t.center[-1] for t in tubes])
    dev = np.linalg.norm(tips - np.median(tips, axis=0), axis=1)
    tol = max(min_tol_m, 2.0 * float(np.median(dev)))
    keep = [t for t, d in zip(tubes, dev, strict=True) if d <= tol]
    return keep or tubes


def tube_length(t: Tube) -> float:
    """Length (m) of a tube's centre line."""
    return float(np.sum(np.linalg.norm(np.diff(np.asarray(t.center), axis=0), axis=1)))


def fit_iou(rec: dict[str, Any]) -> float:
    """Mean reprojection IoU of a fit record over its views (0 if none)."""
    sc = rec.get("score") or {}
    v = [float(x.get("iou", 0.0)) for x in sc.values()]
    return float(np.mean(v)) if v else 0.0


def touches_border(
    bbox: tuple[float, float, float, float], shape: tuple[int, int] | None, margin_px: float = 3.0
) -> bool:
    """Whether a box reaches the image border (the plant is only partly in view)."""
    if shape is None:
        return False
    h, w = shape
    x0, y0, x1, y1 = bbox
    return x0 <= margin_px or y0 <= margin_px or x1 >= w - margin_px or y1 >= h - margin_px


def box_on_plane(
    bbox: tuple[float, float, float, float], camera: PinholeCamera, T_odom_cam: Array, z: float
) -> tuple[tuple[float, float], ...] | None:
    """The image box's corners carried onto the horizontal plane at height ``z`` (odom x, y)."""
    x0, y0, x1, y1 = bbox
    corners = np.array(
        [[x0 - 0.5, y0 - 0.5], [x1 - 0.5, y0 - 0.5], [x1 - 0.5, y1 - 0.5], [x0 - 0.5, y1 - 0.5]]
    )
    o = T_odom_cam[:3, 3]
    rays = camera.backproject(corners) @ T_odom_cam[:3, :3].T
    if np.any(rays[:, 2] > -1e-6):
        return None
    s = (z - o[2]) / rays[:, 2]
    pts = o + s[:, None] * rays
    return tuple((float(p[0]), float(p[1])) for p in pts)
