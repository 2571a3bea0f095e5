"""Unitree Z1 arm through Unitree's Python binding ``unitree_arm_interface`` (built from the z1_sdk).

The binding is not on PyPI: build it for the Python in use (docs/hardware.md) and either install the
``.so`` on ``sys.path`` or point ``arm.sdk_lib_dir`` at the SDK's ``lib/`` folder. It talks UDP to
Unitree's ``z1_ctrl`` controller process, which must be running.

**The binding runs in a worker process** (:mod:`~flamectl.hardware.real.z1_worker`, reached through
:mod:`~flamectl.hardware.real.z1_link`): it never releases the GIL and its FSM calls spin until
z1_ctrl answers, so in this process it would freeze every thread, the torch's watchdog included.
Each call here has a timeout; one that overruns kills the worker and raises :class:`HardwareError`
(the torch controller closes the gas on any exception), and the arm is unusable from then on.

- :meth:`Z1Arm.move_pose`: ``MoveJ`` (joint-space path, ``max_joint_speed_rad_s``) or ``MoveL``
  (straight line, ``max_linear_speed_mps``) to a flange pose, non-blocking on the SDK side
  (``setWait(False)``) and supervised here with a timeout: done when the controller is back in
  ``JOINTCTRL`` and the measured pose is within tolerance.
- :meth:`Z1Arm.move_joints`: a quintic joint-space profile (zero velocity and acceleration at both
  ends; peak speed <= ``max_joint_speed_rad_s``, peak acceleration <= :data:`MAX_JOINT_ACCEL_RAD_S2`)
  streamed by the worker through ``setArmCmd`` in ``JOINTCTRL`` — the only command path that moves
  the arm in the current SDK (no ``arm.q = ...`` attribute writes).
- :meth:`Z1Arm.back_to_start`: the controller's ``backToStart``, which ends at its ``startFlat``
  pose (:data:`~flamectl.hardware.kinematics.z1.START_FLAT_Q`); :meth:`close` homes, then sets
  ``PASSIVE`` (motors limp, the folded arm resting on its stops), then stops the SDK loop.
- At connect, flamectl's kinematics are checked against the controller's own
  ``armModel.forwardKinematics(q, 6)``: beyond :data:`FK_CHECK_POSITION_TOL_M` /
  :data:`FK_CHECK_ROTATION_TOL_RAD` the arm refuses to run (a wrong model aims the flame wrong).

FSM states are always referred to **by name** (``JOINTCTRL``): the binding's stub file numbers them
differently from the C++ enum it wraps, so numbers are never used.
"""

from __future__ import annotations

import importlib.machinery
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
from flamectl.geometry.transforms import rotation_angle_deg, translation_error_m
from flamectl.hardware.kinematics import z1 as kin
from flamectl.hardware.real.z1_link import START_TIMEOUT_S, Z1Link
from flamectl.hardware.real.z1_worker import BINDING

log = logging.getLogger(__name__)

Array = NDArray[np.float64]

MAX_JOINT_ACCEL_RAD_S2 = 4.0
"""Peak joint acceleration of :meth:`Z1Arm.move_joints` (``arm.max_joint_accel_rad_s2``)."""
FK_CHECK_POSITION_TOL_M = 0.002
FK_CHECK_ROTATION_TOL_RAD = 0.01
# joint sets for the kinematics cross-check: startFlat and poses spread over the workspace
FK_CHECK_Q: Array = np.array(
    [
        kin.START_FLAT_Q,
        [0.0, 1.5, -1.0, -0.54, 0.0, 0.0],  # savedArmStates.csv "forward"
        [0.3, 1.0, -1.2, 0.3, 0.2, 0.1],
        [-1.0, 0.9, -1.0, -0.3, 0.5, -1.0],
        [1.2, 2.0, -2.4, 0.8, -0.6, 1.5],
    ]
)


def binding_present(sdk_lib_dir: Path | str | None = None) -> None:
    """HardwareError (one line) unless ``unitree_arm_interface`` can be found (not imported: it
    is imported only in the worker process)."""
    path = ([str(sdk_lib_dir)] if sdk_lib_dir is not None else []) + sys.path
    if importlib.machinery.PathFinder.find_spec(BINDING, path) is not None:
        return
    msg = (
        f"the Unitree Z1 Python binding `{BINDING}` is not importable: build it from the "
        f"z1_sdk (see docs/hardware.md)"
    )
    if sdk_lib_dir is not None:
        msg += f"; looked in arm.sdk_lib_dir={sdk_lib_dir}"
    raise HardwareError(msg)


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


def quintic_duration(
    q0: Array, q1: Array, max_speed_rad_s: float, max_accel_rad_s2: float
) -> float:
    """Shortest duration (s) of the quintic q0 → q1 within both limits.

    s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ peaks at speed 1.875·Δ/T and acceleration (10/√3)·Δ/T²."""
    d = float(np.max(np.abs(np.asarray(q1, np.float64) - np.asarray(q0, np.float64))))
    if d <= 0:
        return 0.0
    return max(
        1.875 * d / max_speed_rad_s, float(np.sqrt(10.0 / np.sqrt(3.0) * d / max_accel_rad_s2))
    )


def kinematics_disagreement(
    model_T: list[Array], qs: Array, T_ee_tcp: Array
) -> tuple[float, float, Array]:
    """Worst (position m, rotation rad, q) between the controller's FK and flamectl's."""
    worst = (0.0, 0.0, qs[0])
    for q, T_ctrl in zip(qs, model_T, strict=True):
        T_ours = kin.forward_kinematics(q) @ T_ee_tcp
        dp = translation_error_m(T_ours, T_ctrl)
        dr = float(np.radians(rotation_angle_deg(T_ours, T_ctrl)))
        if dp > worst[0] or dr > worst[1]:
            worst = (max(dp, worst[0]), max(dr, worst[1]), q)
    return worst


class Z1Arm:
    """The :class:`~flamectl.hardware.interfaces.Arm` on a real Unitree Z1 (binding in a worker)."""

    def __init__(self, link: Z1Link, section: Any) -> None:
        self.link = link
        self.max_joint_speed_rad_s = float(section.max_joint_speed_rad_s)
        self.max_joint_accel_rad_s2 = float(
            getattr(section, "max_joint_accel_rad_s2", MAX_JOINT_ACCEL_RAD_S2)
        )
        self.max_linear_speed_mps = float(getattr(section, "max_linear_speed_mps", 0.2))
        self.move_timeout_s = float(section.move_timeout_s)
        self.pose_motion = str(getattr(section, "pose_motion", "movej"))
        self.call_timeout_s = float(getattr(section, "connect_timeout_s", 2.0))
        self.joint_tol_rad = float(getattr(section, "joint_tolerance_rad", 0.01))
        self.pos_tol_m = float(getattr(section, "position_tolerance_m", 0.005))
        self.rot_tol_rad = float(getattr(section, "rotation_tolerance_rad", 0.02))
        self.home_on_close = bool(getattr(section, "home_on_close", True))
        self.start_q = np.asarray(
            getattr(section, "start_q_rad", None) or kin.START_FLAT_Q, dtype=np.float64
        )
        offset = np.eye(4)
        offset[:3, 3] = np.asarray(
            getattr(section, "tcp_offset_m", (0.0, 0.0, 0.0)), dtype=np.float64
        )
        self.T_ee_tcp = offset  # flange {E} → the tool frame z1_ctrl's postures refer to
        self.poll_s = 0.02
        self._lower = np.array(kin.JOINT_LOWER_RAD, dtype=np.float64)
        self._upper = np.array(kin.JOINT_UPPER_RAD, dtype=np.float64)
        self._lock = threading.RLock()
        self._closed = False
        self.dt_s = float(self._call("_ctrlComp.dt", "dt"))
        self._intersect_controller_limits()
        outside = np.flatnonzero((self.start_q < self._lower) | (self.start_q > self._upper))
        if outside.size:
            j = int(outside[0])
            msg = (
                f"arm.start_q_rad: joint {j + 1} at {self.start_q[j]:.3f} rad is outside the Z1's"
                f" limits [{self._lower[j]:.3f}, {self._upper[j]:.3f}] rad"
            )
            raise HardwareError(msg)

    def _call(self, what: str, op: str, *args: Any, timeout_s: float | None = None) -> Any:
        t = self.call_timeout_s if timeout_s is None else timeout_s
        return self.link.call(what, op, *args, timeout_s=t)

    def _intersect_controller_limits(self) -> None:
        """Narrow the URDF limits by the controller's model limits where the binding reports them."""
        limits = self._call("armModel joint limits", "limits")
        if limits is None:
            return
        lo, hi = (np.asarray(a, dtype=np.float64) for a in limits)
        if lo.shape == (6,) and hi.shape == (6,) and np.all(lo < hi):
            self._lower = np.maximum(self._lower, lo)
            self._upper = np.minimum(self._upper, hi)

    def check_kinematics(
        self,
        pos_tol_m: float = FK_CHECK_POSITION_TOL_M,
        rot_tol_rad: float = FK_CHECK_ROTATION_TOL_RAD,
    ) -> None:
        """Compare flamectl's FK with z1_ctrl's ``armModel.forwardKinematics``; refuse beyond tolerance."""
        qs = np.vstack([FK_CHECK_Q, self.joint_positions()])
        model_T = self._call("armModel.forwardKinematics", "model_fk", list(qs))
        if model_T is None:
            log.warning(
                "Z1 binding exposes no armModel: flamectl's kinematics are not cross-checked"
            )
            return
        dp, dr, q = kinematics_disagreement([np.asarray(T) for T in model_T], qs, self.T_ee_tcp)
        if dp > pos_tol_m or dr > rot_tol_rad:
            msg = (
                f"Z1: flamectl's kinematics disagree with z1_ctrl's armModel by {dp * 1000:.1f} mm / "
                f"{np.degrees(dr):.2f}° at q={np.round(q, 3).tolist()} (tolerance "
                f"{pos_tol_m * 1000:g} mm / {np.degrees(rot_tol_rad):.2f}°): check arm.tcp_offset_m "
                "and the controller's model"
            )
            raise HardwareError(msg)

    # -- state ------------------------------------------------------------------------------
    @property
    def joint_lower_rad(self) -> Array:
        return self._lower.copy()

    @property
    def joint_upper_rad(self) -> Array:
        return self._upper.copy()

    def _state(self) -> tuple[Array, Array, str]:
        q, qd, name = self._call("reading the joint state", "state")
        return np.asarray(q, np.float64), np.asarray(qd, np.float64), str(name)

    def joint_positions(self) -> Array:
        q = self._state()[0]
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            msg = f"Z1: bad joint state from the controller: {q!r}"
            raise HardwareError(msg)
        return q

    def joint_velocities(self) -> Array:
        return self._state()[1]

    def fsm_state(self) -> str:
        """The controller's FSM state by name (``#<n>`` for states the binding does not export)."""
        return self._state()[2]

    def _in_state(self, name: str) -> bool:
        return self.fsm_state() == name

    def forward_kinematics(self, q: Array | None = None) -> Array:
        return kin.forward_kinematics(self.joint_positions() if q is None else q)

    def inverse_kinematics(self, T_arm_ee: Array, q_seed: Array | None = None) -> Array | None:
        q = kin.inverse_kinematics(T_arm_ee, self.joint_positions() if q_seed is None else q_seed)
        if q is None or np.any(q < self._lower - 1e-9) or np.any(q > self._upper + 1e-9):
            return None
        return q

    # -- motion -----------------------------------------------------------------------------
    def _to_jointctrl(self) -> None:
        self._call("startTrack(JOINTCTRL)", "startTrack", "JOINTCTRL")

    def move_joints(self, q: Array, timeout_s: float | None = None) -> None:
        """Quintic profile to ``q`` in JOINTCTRL; blocks until measured within tolerance."""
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
            duration = quintic_duration(
                q0, target, self.max_joint_speed_rad_s, self.max_joint_accel_rad_s2
            )
            if duration > timeout:
                msg = (
                    f"Z1: move needs {duration:.1f} s at {self.max_joint_speed_rad_s:g} rad/s, "
                    f"{self.max_joint_accel_rad_s2:g} rad/s² (timeout {timeout:g} s)"
                )
                raise HardwareError(msg)
            t0 = time.monotonic()
            self._to_jointctrl()
            self._call(
                "joint profile",
                "track",
                q0,
                target,
                duration,
                self.dt_s,
                timeout_s=duration + self.call_timeout_s,
            )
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
        posture = posture_from_T(T @ self.T_ee_tcp)
        with self._lock:
            self._check_open()
            t0 = time.monotonic()
            self._call("setWait(False)", "setWait", False)
            if self.pose_motion == "movel":
                name, speed = "MoveL", self.max_linear_speed_mps
            else:
                name, speed = "MoveJ", self.max_joint_speed_rad_s
            ok = self._call(name, name, posture, speed)
            if ok is False:
                msg = f"Z1: z1_ctrl refused {name} to {np.round(posture, 3).tolist()} (no IK in its model)"
                raise HardwareError(msg)

            def arrived() -> bool:
                T_now = self.forward_kinematics()
                dp = translation_error_m(T_now, T)
                dr = float(np.radians(rotation_angle_deg(T_now, T)))
                return (
                    dp <= self.pos_tol_m and dr <= self.rot_tol_rad and self._in_state("JOINTCTRL")
                )

            self._wait(name, arrived, t0 + timeout)

    def back_to_start(self, timeout_s: float | None = None) -> None:
        """The controller's ``backToStart``: blocks until back in JOINTCTRL at ``startFlat``.

        The binding's ``backToStart`` itself waits for the whole motion (z1_sdk
        ``src/control/unitreeArm.cpp``), so its call timeout is the move timeout."""
        timeout = self.move_timeout_s if timeout_s is None else float(timeout_s)
        with self._lock:
            self._check_open()
            t0 = time.monotonic()
            self._call("backToStart", "backToStart", timeout_s=timeout)
            self._wait(
                "backToStart",
                lambda: (
                    float(np.max(np.abs(self.joint_positions() - self.start_q)))
                    <= 2 * self.joint_tol_rad + 0.01
                    and self._in_state("JOINTCTRL")
                ),
                t0 + timeout,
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
        if self._closed or not self.link.alive:
            return
        q = self.joint_positions()
        self._to_jointctrl()
        self._call("setArmCmd", "setArmCmd", q, np.zeros(6))

    def _hold_quietly(self) -> None:
        try:
            self.stop()
        except HardwareError:
            log.warning("Z1: holding position failed", exc_info=True)

    def close(self) -> None:
        """Home to ``startFlat`` and go ``PASSIVE`` (``arm.home_on_close``), stop the SDK loop,
        end the worker. Without homing the arm is left holding where it is (PASSIVE there would
        drop it)."""
        with self._lock:
            if self._closed:
                return
            try:
                if self.home_on_close and self.link.alive:
                    self.back_to_start()
                    self._call("setFsm(PASSIVE)", "setFsm", "PASSIVE")
            finally:
                self._closed = True
                try:
                    if self.link.alive:
                        self._call("loopOff", "loopOff")
                except HardwareError:
                    log.warning("Z1: loopOff failed", exc_info=True)
                finally:
                    self.link.close()


def connect(section: Any, python: str | None = None) -> Z1Link:
    """Start the worker, import the binding there, create the ArmInterface, start its loop, and
    wait until z1_ctrl reports a state. Closes the worker again on any failure."""
    timeout = float(getattr(section, "connect_timeout_s", 2.0))
    has_gripper = bool(getattr(section, "has_gripper", False))
    lib = getattr(section, "sdk_lib_dir", None)
    link = Z1Link(python)
    try:
        link.call(
            f"import {BINDING}",
            "import",
            None if lib is None else str(lib),
            timeout_s=START_TIMEOUT_S + timeout,
        )
        link.call("ArmInterface()", "create", has_gripper, timeout_s=timeout)
        link.call("loopOn", "loopOn", timeout_s=timeout)
        deadline = time.monotonic() + timeout
        while link.call("reading the FSM state", "state", timeout_s=timeout)[2] == "INVALID":
            if time.monotonic() >= deadline:
                try:
                    link.call("loopOff", "loopOff", timeout_s=timeout)
                except HardwareError:
                    log.debug("loopOff failed", exc_info=True)
                msg = (
                    f"Z1: no answer from z1_ctrl within {timeout:g} s (is the controller running "
                    "and the arm powered? see docs/hardware.md)"
                )
                raise HardwareError(msg)
            time.sleep(0.02)
    except BaseException:
        link.close()
        raise
    return link


def open_arm(section: Any, ctx: Any) -> Z1Arm:
    """Registry factory for ``arm.backend: z1`` (section: :class:`ArmConfig`)."""
    binding_present(getattr(section, "sdk_lib_dir", None))
    link = connect(section)
    try:
        arm = Z1Arm(link, section)
        arm.check_kinematics()
    except BaseException:
        try:
            link.call(
                "loopOff", "loopOff", timeout_s=float(getattr(section, "connect_timeout_s", 2.0))
            )
        except HardwareError:
            log.debug("loopOff failed", exc_info=True)
        link.close()
        raise
    return arm
