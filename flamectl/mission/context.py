"""What every mission stage is given: the robot, the config, the trial folder, the torch controller,
the run's shared cache — and the few robot-level helpers all stages use (moving the arm, the
kinematic chain, the arm model for planning, stowing, reading the RGB-D camera).

A stage is a function (or a small class) taking a :class:`StageContext` and the previous stage's
frozen record and returning its own (see :mod:`flamectl.mission.trial` for the pipeline). Nothing
in the context belongs to one stage: it holds what the robot *is* (devices, calibration, the arm's
last commanded joints as the next IK seed), not what a stage found.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from flamectl.config.schema import Config, MissionConfig
from flamectl.errors import MissionAborted
from flamectl.flame.params import FitParams
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import compose
from flamectl.hardware.interfaces import RgbdFrame, Robot
from flamectl.io.events import EventLog
from flamectl.mission.aim import ArmModel, nozzle_rotation
from flamectl.mission.chain import Chain, chain_of
from flamectl.mission.detect import Detector
from flamectl.mission.localize import PlantLocation
from flamectl.mission.reach import IkHelper
from flamectl.mission.trialdir import TrialDir
from flamectl.safety import TorchController
from flamectl.safety import interlocks as il

Array = NDArray[np.float64]


class StageError(MissionAborted):
    """A stage could not complete (nothing detected, unreachable, no flame fit...)."""


class NotATarget(StageError):
    """The close-up shows that the chosen plant is not a weed to flame (another is tried).

    ``ground_z``: the ground height (odom, m) the close-up measured; ``located``: plants already
    located as this target before it was rejected (excluded from the next pick too)."""

    def __init__(self, msg: str, ground_z: float, located: tuple[PlantLocation, ...] = ()) -> None:
        super().__init__(msg)
        self.ground_z = ground_z
        self.located = located


@dataclass
class RunCache:
    """What trials of one run share: the flaming sweet spot per (body height, flaming height) key,
    the IK seed table, and which camera/nozzle rolls (degrees) the arm could reach last (tried
    first next time)."""

    reach_m: dict[tuple[float, float | None], float] = field(default_factory=dict)
    reach_height_m: dict[tuple[float, float | None], float] = field(default_factory=dict)
    ik_table: tuple[Array, Array, Array] | None = None
    camera_rolls_deg: list[float] = field(default_factory=lambda: [0.0, 180.0, 90.0, -90.0])
    nozzle_rolls_deg: list[float] = field(default_factory=lambda: [0.0, 180.0, 90.0, -90.0])

    @staticmethod
    def prefer(order: list[float], value: float) -> None:
        """Move ``value`` to the front of ``order``."""
        if value in order:
            order.remove(value)
        order.insert(0, value)


@dataclass
class ArmSeed:
    """The arm's last commanded joint angles (rad): the IK seed of the next motion."""

    q: Array | None = None


@dataclass(frozen=True, eq=False)
class StageContext:
    """One trial's robot, config, folder, torch controller and run cache (see the module doc).

    ``on_stage(name, detail)`` reports progress; ``poll()`` fires scheduled faults between stages;
    ``on_weed(plant | None)`` is told the weed the trial is on (for an aborted trial's result)."""

    robot: Robot
    config: Config
    td: TrialDir
    torch: TorchController
    detector: Detector
    fit_params: FitParams
    cache: RunCache
    flame_model: str = "arc"
    on_stage: Callable[[str, str], None] | None = None
    poll: Callable[[], object] | None = None
    on_weed: Callable[[PlantLocation | None], None] | None = None
    seed: ArmSeed = field(default_factory=ArmSeed)

    @cached_property
    def m(self) -> MissionConfig:
        return self.config.mission

    @property
    def ev(self) -> EventLog:
        return self.td.events

    @cached_property
    def threshold_K(self) -> float:
        return float(self.config.flame_fit.threshold_K or self.config.safety.flame_threshold_K)

    @cached_property
    def thermal_cams(self) -> dict[str, PinholeCamera]:
        return {n: c.intrinsics for n, c in self.robot.thermal.items()}

    @cached_property
    def ik(self) -> IkHelper:
        ik = IkHelper(self.robot.arm, table=self.cache.ik_table)
        self.cache.ik_table = ik.table()
        return ik

    def stage(self, name: str, detail: str = "") -> None:
        if self.poll is not None:
            self.poll()  # scheduled faults (--inject NAME@SECONDS) strike between stages too
        self.ev.emit("stage", name=name, detail=detail)
        if self.on_stage is not None:
            self.on_stage(name, detail)

    def weed(self, plant: PlantLocation | None) -> None:
        if self.on_weed is not None:
            self.on_weed(plant)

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

    def interlocks_ok(self, T_arm_ee: Array, T_odom_body: Array | None = None) -> bool:
        """Whether the safety controller's pose interlocks would allow a burn at this flange pose."""
        model = self.torch.model
        T_ob = np.asarray(self.robot.base.T_odom_body()) if T_odom_body is None else T_odom_body
        T_bn = model.T_body_nozzle(T_arm_ee)
        return (
            il.check_nozzle_horizon(T_ob, T_bn, self.config.safety) is None
            and il.check_keep_out(model, T_arm_ee, self.config.safety) is None
        )

    def move_q(self, q: Array) -> None:
        self.robot.arm.move_joints(
            np.asarray(q, dtype=np.float64), timeout_s=self.config.arm.move_timeout_s
        )
        self.seed.q = np.asarray(q, dtype=np.float64)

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

    def read_rgbd(self, label: str) -> tuple[RgbdFrame, Array]:
        """An RGB-D frame and its ``T_odom_rgbd``, recorded in the trial folder under ``label``."""
        if self.robot.rgbd is None:
            msg = "the mission needs the end-effector RGB-D camera (cameras.rgbd)"
            raise StageError(msg)
        frame = self.robot.rgbd.read(timeout_s=2.0)
        ch = self.chain()
        T = ch.T_odom_rgbd
        self.td.add_rgbd(
            frame.color_bgr, frame.depth_m, frame.intrinsics, frame.t, label, T, ch.T_body_rgbd
        )
        return frame, T


def vertical(roll_deg: float) -> Array:
    """The nozzle pointing straight down (the flaming orientation), rolled about its axis."""
    return nozzle_rotation(0.0, 0.0, np.radians(roll_deg))
