"""Unitree Z1 arm through Unitree's Python binding ``unitree_arm_interface`` (built from the z1_sdk).

The binding is not on PyPI: build it for the Python in use (docs/hardware.md) and either install the
``.so`` on ``sys.path`` or point ``arm.sdk_lib_dir`` at the SDK's ``lib/`` folder. It talks UDP to
Unitree's ``z1_ctrl`` controller process, which must be running.

- :meth:`Z1Arm.move_pose`: ``MoveJ`` (joint-space path, ``max_joint_speed_rad_s``) or ``MoveL``
  (straight line, ``max_linear_speed_mps``) to a flange pose, non-blocking on the SDK side
  (``setWait(False)``) and supervised here with a timeout: done when the controller is back in
  ``JOINTCTRL`` and the measured pose is within tolerance.
- :meth:`Z1Arm.move_joints`: a speed-limited joint-space ramp streamed in ``JOINTCTRL``.
- :meth:`Z1Arm.back_to_start`: the controller's ``backToStart`` (home), also on :meth:`close`.
- State read-back: ``lowstate.getQ()`` / ``getQd()``; FK/IK are the pure Z1 kinematics of
  :mod:`flamectl.hardware.kinematics.z1` (shared with the simulator).

FSM states are always referred to **by name** (``ArmFSMState.JOINTCTRL``): the binding's stub file
numbers them differently from the C++ enum it wraps, so numbers are never used.
"""

from __future__ import annotations

import importlib
import logging
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from flamectl.errors import HardwareError
from flamectl.hardware.kinematics import z1 as kin

log = logging.getLogger(__name__)

BINDING = "unitree_arm_interface"
Array = NDArray[np.float64]


def import_binding(sdk_lib_dir: Path | str | None = None) -> Any:
    """Import ``unitree_arm_interface`` (``sdk_lib_dir`` first on ``sys.path``), or HardwareError."""
    if sdk_lib_dir is not None and str(sdk_lib_dir) not in sys.path:
        sys.path.insert(0, str(sdk_lib_dir))
    try:
        return importlib.import_module(BINDING)
    except ImportError as err:
        msg = (
            f"the Unitree Z1 Python binding `{BINDING}` is not importable: build it from the "
            f"z1_sdk (see docs/hardware.md)"
        )
        if sdk_lib_dir is not None:
            msg += f"; looked in arm.sdk_lib_dir={sdk_lib_dir}"
        raise HardwareError(msg) from err


def posture_from_T(T: Array) -> Array:
    """Unitree's posture ``(roll, pitch, yaw, x, y, z)`` of a pose; R = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    T = np.asarray(T, dtype=np.float64)
    rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")
    return np.concatenate([rpy, T[:3, 3]])


def T_from_posture(posture: Array) -> Array:
    """The pose of a Unitree posture ``(roll, pitch, yaw, x, y, z)``, shape (4, 4)."""
    p = np.asarray(posture, dtype=np.float64).reshape(6)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", p[:3]).as_matrix()
    T[:3, 3] = p[3:]
    return T


def ramp(q0: Array, q1: Array, max_speed_rad_s: float) -> tuple[float, Array]:
    """Duration (s) and constant joint velocity (rad/s) of a ramp q0 → q1 at ``max_speed_rad_s``."""
    dq = np.asarray(q1, dtype=np.float64) - np.asarray(q0, dtype=np.float64)
    duration = float(np.max(np.abs(dq))) / max_speed_rad_s
    if duration <= 0:
        return 0.0, np.zeros(6)
    return duration, dq / duration


def _guarded(what: str, fn: Callable[..., Any], *args: Any, timeout_s: float) -> Any:
    """Run a binding call that may block forever (no controller) in a thread, with a timeout."""
    result: dict[str, Any] = {}

    def run() -> None:
        try:
            result["value"] = fn(*args)
        except BaseException as err:
            result["error"] = err

    t = threading.Thread(target=run, name=f"z1-{what}", daemon=True)
    t.start()
    t.join(timeout_s)
    if t.is_alive():
        msg = (
            f"Z1: {what} did not return within {timeout_s:g} s (is z1_ctrl running and the arm on?)"
        )
        raise HardwareError(msg)
    if "error" in result:
        err = result["error"]
        msg = f"Z1: {what} failed: {type(err).__name__}: {err}"
        raise HardwareError(msg) from err
    return result.get("value")


class Z1Arm:
    """The :class:`~flamectl.hardware.interfaces.Arm` on a real Unitree Z1."""

    def __init__(self, binding: Any, arm: Any, section: Any) -> None:
        self.mod = binding
        self.arm = arm
        self.S = binding.ArmFSMState
        self.max_joint_speed_rad_s = float(section.max_joint_speed_rad_s)
        self.max_linear_speed_mps = float(getattr(section, "max_linear_speed_mps", 0.2))
        self.move_timeout_s = float(section.move_timeout_s)
        self.pose_motion = str(getattr(section, "pose_motion", "movej"))
        self.call_timeout_s = float(getattr(section, "connect_timeout_s", 2.0))
        self.joint_tol_rad = float(getattr(section, "joint_tolerance_rad", 0.01))
        self.pos_tol_m = float(getattr(section, "position_tolerance_m", 0.005))
        self.rot_tol_rad = float(getattr(section, "rotation_tolerance_rad", 0.02))
        self.home_on_close = bool(getattr(section, "home_on_close", True))
        offset = np.eye(4)
        offset[:3, 3] = np.asarray(
            getattr(section, "tcp_offset_m", (0.0, 0.0, 0.0)), dtype=np.float64
        )
        self.T_ee_tcp = offset  # flange {E} → the tool frame z1_ctrl's postures refer to
        self.poll_s = 0.02
        self._lower = np.array(kin.JOINT_LOWER_RAD, dtype=np.float64)
        self._upper = np.array(kin.JOINT_UPPER_RAD, dtype=np.float64)
        self._intersect_controller_limits()
        self._lock = threading.RLock()
        self._closed = False

    def _intersect_controller_limits(self) -> None:
        """Narrow the URDF limits by the controller's model limits where the binding reports them."""
        try:
            model = self.arm._ctrlComp.armModel
            lo = np.asarray(model.getJointQMin(), dtype=np.float64).reshape(-1)[:6]
            hi = np.asarray(model.getJointQMax(), dtype=np.float64).reshape(-1)[:6]
        except Exception:
            return
        if lo.shape == (6,) and hi.shape == (6,) and np.all(lo < hi):
            self._lower = np.maximum(self._lower, lo)
            self._upper = np.minimum(self._upper, hi)

    # -- state ------------------------------------------------------------------------------
    @property
    def joint_lower_rad(self) -> Array:
        return self._lower.copy()

    @property
    def joint_upper_rad(self) -> Array:
        return self._upper.copy()

    def joint_positions(self) -> Array:
        try:
            q = np.asarray(self.arm.lowstate.getQ(), dtype=np.float64).reshape(-1)[:6]
        except Exception as err:
            msg = f"Z1: reading the joint state failed: {err}"
            raise HardwareError(msg) from err
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            msg = f"Z1: bad joint state from the controller: {q!r}"
            raise HardwareError(msg)
        return q

    def joint_velocities(self) -> Array:
        return np.asarray(self.arm.lowstate.getQd(), dtype=np.float64).reshape(-1)[:6]

    def fsm_state(self) -> Any:
        return self.arm.getCurrentState()

    def _in_state(self, name: str) -> bool:
        return bool(self.fsm_state() == getattr(self.S, name))

    def forward_kinematics(self, q: Array | None = None) -> Array:
        return kin.forward_kinematics(self.joint_positions() if q is None else q)

    def inverse_kinematics(self, T_arm_ee: Array, q_seed: Array | None = None) -> Array | None:
        q = kin.inverse_kinematics(T_arm_ee, self.joint_positions() if q_seed is None else q_seed)
        if q is None or np.any(q < self._lower - 1e-9) or np.any(q > self._upper + 1e-9):
            return None
        return q

    # -- motion -----------------------------------------------------------------------------
    def _to_jointctrl(self) -> None:
        _guarded(
            "startTrack(JOINTCTRL)",
            self.arm.startTrack,
            self.S.JOINTCTRL,
            timeout_s=self.call_timeout_s,
        )

    def _command(self, q: Array, qd: Array) -> None:
        tau = np.zeros(6)
        if hasattr(self.arm, "setArmCmd"):
            self.arm.setArmCmd(q, qd, tau)
        else:  # older bindings: the send/receive thread forwards these attributes
            self.arm.q, self.arm.qd, self.arm.tau = q, qd, tau

    def move_joints(self, q: Array, timeout_s: float | None = None) -> None:
        """Speed-limited ramp to ``q`` in JOINTCTRL; blocks until measured within tolerance."""
        target = np.asarray(q, dtype=np.float64).reshape(-1)
        if target.shape != (6,) or not np.all(np.isfinite(target)):
            msg = f"Z1: joint target must be 6 finite angles, got {q!r}"
            raise HardwareError(msg)
        if np.any(target < self._lower) or np.any(target > self._upper):
            msg = f"Z1: joint target {np.round(target, 3).tolist()} outside the joint limits"
            raise HardwareError(msg)
        timeout = self.move_timeout_s if timeout_s is None else float(timeout_s)
        with self._lock:
            self._check_open()
            q0 = self.joint_positions()
            duration, qd = ramp(q0, target, self.max_joint_speed_rad_s)
            if duration > timeout:
                msg = f"Z1: move needs {duration:.1f} s at {self.max_joint_speed_rad_s:g} rad/s (timeout {timeout:g} s)"
                raise HardwareError(msg)
            self._to_jointctrl()
            t0 = time.monotonic()
            dt = float(getattr(getattr(self.arm, "_ctrlComp", None), "dt", 0.002) or 0.002)
            while True:
                s = min(1.0, (time.monotonic() - t0) / duration) if duration > 0 else 1.0
                self._command(q0 + s * (target - q0), qd if s < 1.0 else np.zeros(6))
                if s >= 1.0:
                    break
                time.sleep(dt)
            self._wait(
                "joint move",
                lambda: (
                    float(np.max(np.abs(self.joint_positions() - target))) <= self.joint_tol_rad
                ),
                t0 + timeout,
            )

    def move_pose(self, T_arm_ee: Array, timeout_s: float | None = None) -> None:
        """MoveJ / MoveL (``arm.pose_motion``) of the flange to ``T_arm_ee``; blocks until there."""
        T = np.asarray(T_arm_ee, dtype=np.float64)
        if self.inverse_kinematics(T) is None:
            p = np.round(T[:3, 3], 3).tolist() if T.shape == (4, 4) else T.shape
            msg = f"Z1: pose at {p} m is unreachable within the joint limits"
            raise HardwareError(msg)
        timeout = self.move_timeout_s if timeout_s is None else float(timeout_s)
        posture = self._posture(T @ self.T_ee_tcp)
        with self._lock:
            self._check_open()
            t0 = time.monotonic()
            self.arm.setWait(False)
            if self.pose_motion == "movel":
                name, speed = "MoveL", self.max_linear_speed_mps
            else:
                name, speed = "MoveJ", self.max_joint_speed_rad_s
            ok = _guarded(
                name, getattr(self.arm, name), posture, speed, timeout_s=self.call_timeout_s
            )
            if ok is False:
                msg = f"Z1: z1_ctrl refused {name} to {np.round(posture, 3).tolist()} (no IK in its model)"
                raise HardwareError(msg)

            def arrived() -> bool:
                dp, dr = kin.pose_error(self.forward_kinematics(), T)
                return (
                    dp <= self.pos_tol_m and dr <= self.rot_tol_rad and self._in_state("JOINTCTRL")
                )

            self._wait(name, arrived, t0 + timeout)

    def back_to_start(self, timeout_s: float | None = None) -> None:
        """The controller's home (``backToStart``); blocks until back in JOINTCTRL at home."""
        timeout = self.move_timeout_s if timeout_s is None else float(timeout_s)
        with self._lock:
            self._check_open()
            t0 = time.monotonic()
            self.arm.setWait(False)
            _guarded("backToStart", self.arm.backToStart, timeout_s=self.call_timeout_s)
            home = np.asarray(kin.HOME_Q, dtype=np.float64)
            self._wait(
                "backToStart",
                lambda: (
                    float(np.max(np.abs(self.joint_positions() - home)))
                    <= 2 * self.joint_tol_rad + 0.01
                    and self._in_state("JOINTCTRL")
                ),
                t0 + timeout,
            )

    def _posture(self, T: Array) -> Array:
        fn = getattr(self.mod, "homoToPosture", None)
        return (
            np.asarray(fn(T), dtype=np.float64).reshape(6) if fn is not None else posture_from_T(T)
        )

    def _wait(self, what: str, done: Callable[[], bool], deadline: float) -> None:
        while not done():
            if time.monotonic() >= deadline:
                self._hold_quietly()
                q = np.round(self.joint_positions(), 3).tolist()
                msg = f"Z1: {what} did not finish in time (joints now {q} rad)"
                raise HardwareError(msg)
            time.sleep(self.poll_s)

    def _check_open(self) -> None:
        if self._closed:
            msg = "Z1: arm is closed"
            raise HardwareError(msg)

    def stop(self) -> None:
        """Hold the current joint positions (JOINTCTRL, zero velocity)."""
        if self._closed:
            return
        q = self.joint_positions()
        self._to_jointctrl()
        self._command(q, np.zeros(6))

    def _hold_quietly(self) -> None:
        try:
            self.stop()
        except HardwareError:
            log.warning("Z1: holding position failed", exc_info=True)

    def close(self) -> None:
        """Home (``arm.home_on_close``), then stop the SDK's send/receive loop."""
        with self._lock:
            if self._closed:
                return
            try:
                if self.home_on_close:
                    self.back_to_start()
            finally:
                self._closed = True
                try:
                    self.arm.loopOff()
                except Exception:
                    log.warning("Z1: loopOff failed", exc_info=True)


def connect(binding: Any, section: Any) -> Any:
    """Create the ArmInterface, start its loop, and wait until z1_ctrl reports a state."""
    timeout = float(getattr(section, "connect_timeout_s", 2.0))
    has_gripper = bool(getattr(section, "has_gripper", False))
    arm = _guarded("ArmInterface()", binding.ArmInterface, has_gripper, timeout_s=timeout)
    _guarded("loopOn", arm.loopOn, timeout_s=timeout)
    invalid = binding.ArmFSMState.INVALID
    deadline = time.monotonic() + timeout
    while True:
        try:
            state = arm.getCurrentState()
        except AttributeError:  # very old binding without getCurrentState: cannot check
            log.warning("Z1 binding has no getCurrentState(); cannot verify z1_ctrl is answering")
            return arm
        if state != invalid:
            return arm
        if time.monotonic() >= deadline:
            try:
                arm.loopOff()
            except Exception:
                log.debug("loopOff failed", exc_info=True)
            msg = (
                f"Z1: no answer from z1_ctrl within {timeout:g} s (is the controller running and "
                "the arm powered? see docs/hardware.md)"
            )
            raise HardwareError(msg)
        time.sleep(0.02)


def open_arm(section: Any, ctx: Any) -> Z1Arm:
    """Registry factory for ``arm.backend: z1`` (section: :class:`ArmConfig`)."""
    binding = import_binding(getattr(section, "sdk_lib_dir", None))
    arm = connect(binding, section)
    return Z1Arm(binding, arm, section)
