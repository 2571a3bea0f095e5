"""Pure fakes of the robot for the torch-controller tests (no simulator needed).

A deterministic simulated clock; thermal cameras at 8.7 Hz whose ``read`` advances the clock to the
next frame and paints the flame along the projected nozzle axis when the fake torch burns; a base
and an arm whose health/pose the tests set; a torch that records every call.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flamectl.errors import HardwareError
from flamectl.geometry.camera import PinholeCamera, camera_from_hfov
from flamectl.geometry.transforms import invert
from flamectl.hardware.interfaces import BaseHealth, Pose2D, Robot, ThermalFrame

FRAME_PERIOD = 1 / 8.7

T_BODY_ARM = np.array([[1, 0, 0, 0.15], [0, 1, 0, 0], [0, 0, 1, 0.09], [0, 0, 0, 1.0]])
# nozzle +Z along the flange's +X, 12 cm ahead of the flange
T_EE_NOZZLE = np.array([[0, 0, 1, 0.12], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1.0]])
T_BODY_CAM0 = np.array(
    [
        [0.0, -0.7432941462471663, 0.6689647316224496, 0.45],
        [-1.0, 0.0, 0.0, 0.0],
        [0.0, -0.6689647316224496, -0.7432941462471663, 0.05],
        [0, 0, 0, 1.0],
    ]
)
T_EE_CAM1 = np.array(
    [
        [0.0, -0.16007115855366247, 0.9871054777475852, 0.03],
        [-1.0, 0.0, 0.0, 0.0],
        [0.0, -0.9871054777475852, -0.16007115855366247, 0.06],
        [0, 0, 0, 1.0],
    ]
)


def flaming_pose(down_deg: float = 60.0, x: float = 0.55, z: float = -0.25) -> np.ndarray:
    """A flange pose in the arm frame with the nozzle ``down_deg`` below the horizon, ahead."""
    a = np.radians(down_deg)
    xe = np.array([np.cos(a), 0.0, -np.sin(a)])
    ye = np.array([0.0, 1.0, 0.0])
    ze = np.cross(xe, ye)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = xe, ye, ze
    T[:3, 3] = [x, 0.0, z]
    return T


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self.t += seconds


@dataclass
class FakeWorld:
    """Shared state the fakes read; tests flip the fault flags."""

    clock: FakeClock = field(default_factory=FakeClock)
    ignites: bool = True  # the igniter lights the gas
    ignition_delay_s: float = 0.3
    flame: bool = False
    flame_out: bool = False  # the flame is blown out and stays out
    person: dict[str, bool] = field(default_factory=dict)
    gas_opened_t: float | None = None


class FakeTorch:
    def __init__(self, world: FakeWorld, *, hardware_watchdog: bool = True) -> None:
        self.world = world
        self.gas = False
        self.igniter = False
        self.calls: list[str] = []
        self.heartbeats = 0
        self._hw = hardware_watchdog
        self.sensor: bool | None = None
        self.disconnected = False
        self.stuck_open = False

    @property
    def hardware_watchdog(self) -> bool:
        return self._hw

    def unplug(self) -> None:
        """The torch's link is cut. The software cannot close the valve any more; the hardware
        does (a flamectl-tcu's dead-man timer, or a USB relay board losing power and the
        normally-closed valve de-energising), which this fake models as an immediate close."""
        self.disconnected = True
        self.gas = False
        self.world.flame = False

    def _check(self) -> None:
        if self.disconnected:
            raise HardwareError("fake torch unreachable")

    def open_gas(self) -> None:
        self._check()
        self.calls.append("open_gas")
        self.gas = True
        self.world.gas_opened_t = self.world.clock.now()

    def close_gas(self) -> None:
        self.calls.append("close_gas")
        if self.disconnected:
            raise HardwareError("fake torch unreachable")
        if not self.stuck_open:
            self.gas = False
            self.world.flame = False

    def set_igniter(self, on: bool) -> None:
        self._check()
        self.calls.append(f"igniter_{'on' if on else 'off'}")
        self.igniter = on

    def gas_is_open(self) -> bool:
        self._check()
        return self.gas

    def heartbeat(self) -> None:
        self._check()
        self.heartbeats += 1

    def flame_sensor(self) -> bool | None:
        return self.sensor if self.sensor is None else (self.sensor and self.world.flame)

    def close(self) -> None:
        self.close_gas()


class FakeCamera:
    def __init__(self, name: str, robot: FakeRobot) -> None:
        self.name = name
        self.robot = robot
        self._intr = camera_from_hfov(57.0, 160, 120, name=name)
        self.seq = 0
        self.next_t = 0.0
        self.dropout = False
        self.freeze = False
        self.ffc_imminent = False
        self.ffc_in_progress_until = -1.0
        self.ffc_runs = 0

    @property
    def intrinsics(self) -> PinholeCamera:
        return self._intr

    def read(self, timeout_s: float = 1.0) -> ThermalFrame:
        clock = self.robot.world.clock
        if self.dropout:
            clock.sleep(timeout_s)
            raise HardwareError(f"{self.name}: no frame within {timeout_s:.3f} s")
        clock.t = max(clock.t, self.next_t)
        self.next_t = clock.t + FRAME_PERIOD
        self.robot.world_step()
        if not self.freeze:
            self.seq += 1
        img = np.full((120, 160), 293.0, dtype=np.float32)
        if self.robot.world.flame:
            T = self.robot.T_cam_nozzle(self.name)
            z = np.linspace(0.0, 0.3, 60)
            px = self._intr.project_from(T, np.column_stack([0 * z, 0 * z, z]))
            for u, v in px[self._intr.in_image(px)]:
                img[max(0, int(v) - 3) : int(v) + 4, max(0, int(u) - 3) : int(u) + 4] = 900.0
        if self.robot.world.person.get(self.name):
            img[0:70, 10:40] = 307.0  # standing: from the top of the view down
        in_ffc = clock.t < self.ffc_in_progress_until
        return ThermalFrame(
            img, clock.t, self.seq, ffc_in_progress=in_ffc, ffc_imminent=self.ffc_imminent
        )

    def run_ffc(self) -> None:
        self.ffc_runs += 1
        self.ffc_imminent = False
        self.ffc_in_progress_until = self.robot.world.clock.t + 1.0

    def close(self) -> None:
        pass


class FakeBase:
    def __init__(self) -> None:
        self.estop = False
        self.keepalive_age = 0.1
        self.lease_ok = True
        self.moving = False
        self.unreachable = False
        self.T = np.eye(4)
        self.T[2, 3] = 0.5

    def pose(self) -> Pose2D:
        return Pose2D(0.0, 0.0, 0.0)

    def T_odom_body(self) -> np.ndarray:
        return self.T.copy()

    def health(self) -> BaseHealth:
        if self.unreachable:
            raise HardwareError("fake base unreachable")
        return BaseHealth(self.estop, self.keepalive_age, self.lease_ok, self.moving)

    def stand(self) -> None: ...
    def sit(self) -> None: ...
    def walk_to(self, goal: Pose2D, timeout_s: float = 30.0) -> None: ...
    def stop(self) -> None: ...
    def close(self) -> None: ...


class FakeArm:
    def __init__(self) -> None:
        self.T = flaming_pose()
        self.offset = np.eye(4)
        self.fault = False

    joint_lower_rad = np.full(6, -3.0)
    joint_upper_rad = np.full(6, 3.0)

    def joint_positions(self) -> np.ndarray:
        return np.zeros(6)

    def forward_kinematics(self, q: np.ndarray | None = None) -> np.ndarray:
        if self.fault:
            raise HardwareError("fake arm fault")
        return self.T @ self.offset

    def inverse_kinematics(self, T_arm_ee, q_seed=None):
        return np.zeros(6)

    def move_joints(self, q, timeout_s: float = 10.0) -> None: ...

    def move_pose(self, T_arm_ee, timeout_s: float = 10.0) -> None:
        self.T = np.asarray(T_arm_ee, dtype=float)

    def stop(self) -> None: ...
    def close(self) -> None: ...


class FakeRobot(Robot):
    """A :class:`Robot` of fakes; ``world_step`` applies the fake physics (ignition, flame-out)."""

    def __init__(self, *, hardware_watchdog: bool = True) -> None:
        self.world = FakeWorld()
        torch = FakeTorch(self.world, hardware_watchdog=hardware_watchdog)
        super().__init__(
            clock=self.world.clock,
            base=FakeBase(),
            arm=FakeArm(),
            torch=torch,
            thermal={},
            rgbd=None,
            extrinsics={
                "T_body_arm": T_BODY_ARM,
                "T_ee_nozzle": T_EE_NOZZLE,
                "T_body_cam0": T_BODY_CAM0,
                "T_ee_cam1": T_EE_CAM1,
            },
        )
        self.thermal = {"cam0": FakeCamera("cam0", self), "cam1": FakeCamera("cam1", self)}
        self.ftorch = torch

    def T_cam_nozzle(self, cam: str) -> np.ndarray:
        T_arm_ee = self.arm.forward_kinematics() if not self.arm.fault else self.arm.T
        T_body_ee = T_BODY_ARM @ T_arm_ee
        if cam == "cam0":
            return invert(T_BODY_CAM0) @ T_body_ee @ T_EE_NOZZLE
        return invert(T_EE_CAM1) @ T_EE_NOZZLE

    def world_step(self) -> None:
        w = self.world
        t = self.ftorch
        if not t.gas or w.flame_out:
            w.flame = False
        elif not w.flame and t.igniter and w.ignites and w.gas_opened_t is not None:
            w.flame = w.clock.now() - w.gas_opened_t >= w.ignition_delay_s


# -- simulator configs ------------------------------------------------------------------------------


def sim_config_file(folder, **sections):
    """A config file in ``folder`` for the built-in simulator whose calibration files are the
    simulator's design values (written by ``flamectl.hardware.sim.mounts``), with ``sections``
    merged in (e.g. ``torch={"backend": "tcu", "port": ...}``). Returns its path."""
    from pathlib import Path

    import yaml

    from flamectl.config import DEFAULT_CONFIG
    from flamectl.hardware.sim import mounts

    folder = Path(folder)
    mounts.write_calibration_files(folder / "calib")
    data = yaml.safe_load(DEFAULT_CONFIG.read_text())
    for cam in ("cam0", "cam1", "rgbd"):
        data["cameras"][cam]["calibration"] = str(folder / "calib" / f"{cam}.yaml")
    data["arm"]["calibration"] = str(folder / "calib" / "arm.yaml")
    for key, val in sections.items():
        data.setdefault(key, {}).update(val)
    path = folder / "config.yaml"
    path.write_text(yaml.safe_dump(data))
    return path
