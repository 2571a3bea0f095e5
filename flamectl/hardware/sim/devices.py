"""Simulated devices: thin adapters from the hardware Protocols onto the shared :class:`SimWorld`.

Factories (``registry.BACKENDS``): ``open_thermal``, ``open_rgbd``, ``open_base``, ``open_arm``,
``open_torch``, each ``factory(section, ctx)`` with ``ctx.world`` the shared world. Intrinsics and
calibration reported by devices are the *believed* ones (from the calibration files), as a real
device's would be; the world renders with the true ones.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import HardwareError
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import compose, se2_matrix
from flamectl.hardware.interfaces import BaseHealth, Pose2D, RgbdFrame, ThermalFrame
from flamectl.hardware.kinematics import z1
from flamectl.hardware.sim import mounts
from flamectl.hardware.sim.world import THERMAL_CAMERAS, SimWorld
from flamectl.io.calibfile import load_calibration

Array = NDArray[np.float64]

_FFC_DURATION_S = 0.4
_FFC_WARNING_S = 2.0


def _world(ctx: Any, what: str) -> SimWorld:
    w = getattr(ctx, "world", None)
    if not isinstance(w, SimWorld):
        msg = f"{what}: the sim backend needs the simulator world (open it through open_robot)"
        raise HardwareError(msg)
    return w


class _Device:
    def __init__(self, world: SimWorld, name: str) -> None:
        self.world = world
        self.name = name
        self._closed = False

    def _check_open(self) -> None:
        if self._closed:
            msg = f"{self.name}: device is closed"
            raise HardwareError(msg)

    def close(self) -> None:
        self._closed = True


class SimThermalCamera(_Device):
    """A simulated Lepton 3.5 (frames at ``sim.thermal_fps``, automatic FFC every ``ffc_period_s``)."""

    def __init__(
        self, world: SimWorld, name: str, intrinsics: PinholeCamera, phase_s: float
    ) -> None:
        super().__init__(world, name)
        self._intrinsics = intrinsics
        self.period_s = 1.0 / world.sim.thermal_fps
        self.phase_s = phase_s
        self._last_k = -1
        self._last_img: NDArray[np.float32] | None = None
        self._ffc_t = world.t  # last FFC (cameras do one at power-up)
        self.ffc_period_s = world.sim.ffc_period_s

    @property
    def intrinsics(self) -> PinholeCamera:
        return self._intrinsics

    def _frame_time(self, k: int) -> float:
        return self.phase_s + k * self.period_s

    def read(self, timeout_s: float = 1.0) -> ThermalFrame:
        self._check_open()
        w = self.world
        clock = w.clock
        if w.has_fault("thermal-dropout", self.name):
            clock.sleep(timeout_s)
            msg = f"{self.name}: no frame within {timeout_s:g} s (camera stopped streaming)"
            raise HardwareError(msg)
        now = clock.now()
        k_now = math.floor((now - self.phase_s) / self.period_s + 1e-9)
        k = max(self._last_k + 1, k_now)
        wait = self._frame_time(k) - now
        if wait > timeout_s:
            clock.sleep(timeout_s)
            msg = f"{self.name}: no frame within {timeout_s:g} s"
            raise HardwareError(msg)
        if wait > 0:
            clock.sleep(wait)
        if w.has_fault("thermal-dropout", self.name):  # it may have started while we waited
            clock.sleep(max(timeout_s - max(wait, 0.0), 0.0))
            msg = f"{self.name}: no frame within {timeout_s:g} s (camera stopped streaming)"
            raise HardwareError(msg)
        t = self._frame_time(k)
        # automatic flat-field correction
        if w.t - self._ffc_t >= self.ffc_period_s:
            self._ffc_t = w.t
        in_ffc = w.t - self._ffc_t < _FFC_DURATION_S and self._last_img is not None
        imminent = self._ffc_t + self.ffc_period_s - w.t < _FFC_WARNING_S
        if in_ffc:
            img = self._last_img
        else:
            drift = 0.3 * (w.t - self._ffc_t) / 60.0  # offset drift between FFCs, K
            img = w.render_thermal(self.name, drift)
            self._last_img = img
        self._last_k = k
        assert img is not None
        return ThermalFrame(img.copy(), t, k, in_ffc, bool(imminent and not in_ffc))

    def run_ffc(self) -> None:
        self._check_open()
        if self.world.has_fault("thermal-dropout", self.name):
            msg = f"{self.name}: not answering (FFC command timed out)"
            raise HardwareError(msg)
        self._ffc_t = self.world.t


class SimRgbdCamera(_Device):
    """A simulated RealSense D435 (30 fps colour + aligned depth)."""

    def __init__(self, world: SimWorld, name: str, intrinsics: PinholeCamera, fps: int) -> None:
        super().__init__(world, name)
        self.intrinsics = intrinsics
        self.period_s = 1.0 / fps
        self._last_k = -1

    def read(self, timeout_s: float = 1.0) -> RgbdFrame:
        self._check_open()
        clock = self.world.clock
        now = clock.now()
        k = max(self._last_k + 1, math.floor(now / self.period_s + 1e-9))
        wait = k * self.period_s - now
        if wait > timeout_s:
            clock.sleep(timeout_s)
            msg = f"{self.name}: no frame within {timeout_s:g} s"
            raise HardwareError(msg)
        if wait > 0:
            clock.sleep(wait)
        self._last_k = k
        bgr, depth = self.world.render_rgbd()
        return RgbdFrame(bgr, depth, self.intrinsics, k * self.period_s)


class SimBase(_Device):
    """Spot: SE(2) walking with velocity/acceleration limits, odometry that drifts."""

    def __init__(self, world: SimWorld, name: str, walk_timeout_s: float) -> None:
        super().__init__(world, name)
        self.walk_timeout_s = walk_timeout_s

    def pose(self) -> Pose2D:
        self._check_open()
        b = self.world.base
        return Pose2D(b.ox, b.oy, b.oyaw, "odom")

    def T_odom_body(self) -> Array:
        self._check_open()
        return self.world.base.T_odom_body_measured()

    def stand(self) -> None:
        self._check_open()
        self.world.base.stand(True)
        self._settle()

    def sit(self) -> None:
        self._check_open()
        self.world.base.stand(False)
        self._settle()

    def _settle(self) -> None:
        w = self.world
        for _ in range(200):
            target = mounts.BODY_HEIGHT_M if w.base.standing else mounts.SIT_HEIGHT_M
            if abs(w.base.height - target) < 1e-4:
                return
            w.clock.sleep(0.05)

    def walk_to(self, goal: Pose2D, timeout_s: float | None = None) -> None:
        self._check_open()
        w = self.world
        timeout = self.walk_timeout_s if timeout_s is None else timeout_s
        if goal.frame == "body":
            T = compose(self.T_odom_body(), se2_matrix(goal.x, goal.y, goal.yaw))
            gx, gy, gyaw = T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])
        elif goal.frame == "odom":
            gx, gy, gyaw = goal.x, goal.y, goal.yaw
        else:
            msg = f"base: walk_to goal frame must be 'odom' or 'body', got {goal.frame!r}"
            raise HardwareError(msg)
        w.base.command_goal(gx, gy, gyaw)
        t0 = w.clock.now()
        while True:
            b = w.base
            b.check()
            if b.goal is None:
                msg = "base: walk interrupted (stopped)"
                raise HardwareError(msg)
            err = math.hypot(gx - b.ox, gy - b.oy)
            yerr = abs((gyaw - b.oyaw + math.pi) % (2 * math.pi) - math.pi)
            if err < 0.02 and yerr < math.radians(1.0) and not b.moving():
                b.stop()
                return
            if err < 0.02 and yerr < math.radians(1.0):
                # arrived: let it come to rest
                pass
            if w.clock.now() - t0 > timeout:
                b.stop()
                msg = f"base: did not reach the goal within {timeout:g} s ({err:.2f} m away)"
                raise HardwareError(msg)
            w.clock.sleep(0.05)

    def health(self) -> BaseHealth:
        self._check_open()
        w = self.world
        return BaseHealth(
            estop_engaged=w.has_fault("estop"),
            estop_keepalive_age_s=0.0,
            lease_ok=not w.has_fault("lease-loss"),
            moving=w.base.moving(),
        )

    def stop(self) -> None:
        self.world.base.stop()


class SimArm(_Device):
    """The Z1 with its real kinematics and joint limits (``flamectl.hardware.kinematics.z1``)."""

    @property
    def joint_lower_rad(self) -> Array:
        return z1.JOINT_LOWER_RAD.copy()

    @property
    def joint_upper_rad(self) -> Array:
        return z1.JOINT_UPPER_RAD.copy()

    def joint_positions(self) -> Array:
        self._check_open()
        return np.asarray(self.world.arm.q, dtype=np.float64).copy()

    def forward_kinematics(self, q: Array | None = None) -> Array:
        return z1.forward_kinematics(self.joint_positions() if q is None else q)

    def inverse_kinematics(self, T_arm_ee: Array, q_seed: Array | None = None) -> Array | None:
        return z1.inverse_kinematics(T_arm_ee, self.joint_positions() if q_seed is None else q_seed)

    def move_joints(self, q: Array, timeout_s: float = 10.0) -> None:
        self._check_open()
        w = self.world
        w.arm.command(q)
        t0 = w.clock.now()
        while not w.arm.at_target(1e-4):
            if w.has_fault("arm-fault"):
                msg = "arm: fault during motion (motors disabled)"
                raise HardwareError(msg)
            if w.clock.now() - t0 > timeout_s:
                w.arm.stop()
                msg = f"arm: motion not finished within {timeout_s:g} s"
                raise HardwareError(msg)
            w.clock.sleep(0.02)

    def move_pose(self, T_arm_ee: Array, timeout_s: float = 10.0) -> None:
        self._check_open()
        q = self.inverse_kinematics(T_arm_ee)
        if q is None:
            p = np.round(np.asarray(T_arm_ee)[:3, 3], 3).tolist()
            msg = (
                f"arm: pose unreachable within the joint limits (flange at {p} m in the arm frame)"
            )
            raise HardwareError(msg)
        self.move_joints(q, timeout_s)

    def stop(self) -> None:
        self.world.arm.stop()


class SimRelay(_Device):
    """The torch's relay board (channels numbered from 1, as in the config)."""

    def __init__(self, world: SimWorld, name: str) -> None:
        super().__init__(world, name)
        self.channels = len(world.torch["channels"])

    def set(self, channel: int, on: bool) -> None:
        self._check_open()
        self.world.set_channel(channel, on)

    def get(self, channel: int) -> bool | None:
        self._check_open()
        return self.world.get_channel(channel)


class SimTorch(_Device):
    """Gas valve + igniter on the simulated relay (optionally a flame sensor and a dead-man timer:
    ``sim.torch_flame_sensor``, ``sim.torch_hardware_watchdog``).

    After ``relay-disconnect`` every call raises HardwareError — including :meth:`close_gas`, since
    the command cannot be delivered — while the valve itself has already closed (it is a
    normally-closed spring-return solenoid: no power, no gas)."""

    def __init__(self, world: SimWorld, name: str, gas_channel: int, igniter_channel: int) -> None:
        super().__init__(world, name)
        self.relay = SimRelay(world, f"{name}.relay")
        self.gas_channel = gas_channel
        self.igniter_channel = igniter_channel

    @property
    def hardware_watchdog(self) -> bool:
        return bool(self.world.sim.torch_hardware_watchdog)

    def open_gas(self) -> None:
        self._check_open()
        self.relay.set(self.gas_channel, True)

    def close_gas(self) -> None:
        # must work from any state, even after close()
        self.world.set_channel(self.gas_channel, False)

    def set_igniter(self, on: bool) -> None:
        self._check_open()
        self.relay.set(self.igniter_channel, on)

    def gas_is_open(self) -> bool:
        return (
            bool(self.world.get_channel(self.gas_channel))
            and not self.world.torch["watchdog_tripped"]
        )

    def heartbeat(self) -> None:
        self.world.heartbeat()

    def flame_sensor(self) -> bool | None:
        if not self.world.sim.torch_flame_sensor:
            return None
        if not self.world.torch["connected"]:
            msg = "torch unit: disconnected (no answer on its port)"
            raise HardwareError(msg)
        return bool(self.world.torch["intensity"] > 0.5)

    def close(self) -> None:
        try:
            if self.world.torch["connected"]:
                self.world.set_channel(self.igniter_channel, False)
                self.world.set_channel(self.gas_channel, False)
        finally:
            self._closed = True


# ---------------------------------------------------------------------- factories
def open_thermal(section: Any, ctx: Any) -> SimThermalCamera:
    world = _world(ctx, ctx.name)
    if ctx.name not in THERMAL_CAMERAS:
        msg = f"{ctx.name}: the simulator has thermal cameras cam0 (body) and cam1 (end effector) only"
        raise HardwareError(msg)
    expected = "body" if ctx.name == "cam0" else "ee"
    if section.mount != expected:
        msg = f"{ctx.name}: the simulator mounts it on the {expected}, the config says {section.mount!r}"
        raise HardwareError(msg)
    cal = load_calibration(section.calibration, ctx.name)
    if cal.camera is None:
        msg = f"{section.calibration}: no camera block (K, dist, width, height) for {ctx.name}"
        raise HardwareError(msg)
    # both Leptons run off one frame clock (a shared sync line), so cam0 and cam1 frames of the same
    # index show the same instant: "synchronised pairs"
    return SimThermalCamera(world, ctx.name, cal.camera, 0.0)


def open_rgbd(section: Any, ctx: Any) -> SimRgbdCamera:
    world = _world(ctx, ctx.name)
    cal = load_calibration(section.calibration, ctx.name)
    if cal.camera is None:
        msg = f"{section.calibration}: no camera block for {ctx.name}"
        raise HardwareError(msg)
    true = world.rig.true_intrinsics["rgbd"]
    if (section.width, section.height) != (true.width, true.height):
        msg = f"{ctx.name}: the simulated D435 streams {true.width}x{true.height}, config asks {section.width}x{section.height}"
        raise HardwareError(msg)
    return SimRgbdCamera(world, ctx.name, cal.camera, section.fps)


def open_base(section: Any, ctx: Any) -> SimBase:
    return SimBase(_world(ctx, ctx.name), ctx.name, section.walk_timeout_s)


def open_arm(section: Any, ctx: Any) -> SimArm:
    return SimArm(_world(ctx, ctx.name), ctx.name)


def open_torch(section: Any, ctx: Any) -> SimTorch:
    world = _world(ctx, ctx.name)
    return SimTorch(world, ctx.name, section.gas_channel, section.igniter_channel)
