"""A fake of Unitree's ``unitree_arm_interface`` binding + the ``z1_ctrl`` it talks to.

Point ``arm.sdk_lib_dir`` at this folder: the Z1 backend imports it in its worker process exactly
as it would the real ``.so``. It behaves as the vendor's code does, so a test can disagree with
our reading of it:

- ``ArmFSMState`` is numbered like the C++ enum (z1_sdk ``include/unitree_arm_sdk/message/
  arm_common.h``: MOVEJ=4, TOSTATE=8, LOWCMD=16), not like the binding's stub file
  (``examples_py/unitree_arm_interface.pyi``: TOSTATE=9, LOWCMD=12). Like the pybind11 enum
  (``examples_py/arm_python_interface.cpp``) it does not export every C++ state: in
  ``backToStart`` the controller reports the bare number 14 (BACKTOSTART).
- ``setFsm`` / ``startTrack`` / ``MoveJ`` / ``MoveL`` / ``backToStart`` spin on ``usleep`` until
  the controller reports the state (z1_sdk ``src/control/unitreeArm.cpp``), and **hold the GIL**
  while they do (the binding has no ``gil_scoped_release``): the sleep is a ``ctypes.PyDLL``
  ``usleep``, so no other Python thread of the process runs meanwhile.
- ``backToStart`` goes to the controller's ``startFlat`` pose ``[0, 0, -0.005, -0.074, 0, 0]``
  (z1_controller ``config/savedArmStates.csv``) and returns only when back in JOINTCTRL.
- After ``loopOn`` z1_ctrl reports PASSIVE (its FSM is built with ``State_Passive`` first:
  z1_controller ``main.cpp``), the arm resting at ``startFlat``; only ``setArmCmd``
  moves the joints in JOINTCTRL (after ``startTrack``, which sets ``track``); writing ``arm.q``
  commands nothing (the pybind11 attribute is not what the send loop reads in the current SDK).
- ``_ctrlComp.armModel.forwardKinematics(q, 6)``: the controller's own model, written here as a
  product of exponentials (``ArmModel.h``: ``_Slist``, ``_M``), independently of flamectl's chain.

Test knobs (environment, read when ``ArmInterface`` is created, i.e. in the worker process):
``FAKE_Z1_CONTROLLER=0`` z1_ctrl not running (state stays INVALID); ``FAKE_Z1_DIE=<call>`` z1_ctrl
dies when that call is made (the call then spins forever); ``FAKE_Z1_STUCK=1`` the joints do not
move; ``FAKE_Z1_FK_BIAS_M=<m>`` the controller model's x offset; ``FAKE_Z1_LOG=<path>`` every call
appended as a JSON line.
"""

from __future__ import annotations

import ctypes
import enum
import json
import os
import time
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

_libc = ctypes.PyDLL(None)  # PyDLL: the GIL stays held during the call, as in the real binding
_libc.usleep.argtypes = [ctypes.c_uint]
_libc.pause.argtypes = []

START_FLAT = np.array([0.0, 0.0, -0.005, -0.074, 0.0, 0.0])
DT = 0.002  # CtrlComponents dt (500 Hz)
BACKTOSTART = 14  # C++ ArmFSMState::BACKTOSTART, not exported by the binding
BACKTOSTART_SPEED = 1.5  # rad/s of the controller's JointSpaceTraj home move


class ArmFSMState(enum.IntEnum):
    INVALID = 0
    PASSIVE = 1
    JOINTCTRL = 2
    CARTESIAN = 3
    MOVEJ = 4
    MOVEL = 5
    MOVEC = 6
    TRAJECTORY = 7
    TOSTATE = 8
    SAVESTATE = 9
    TEACH = 10
    TEACHREPEAT = 11
    LOWCMD = 16


# z1_description robot.xacro joint origins (link i-1 -> i) and axes; the model's home frames
_ORIGINS = np.array(
    [[0, 0, 0.0585], [0, 0, 0.045], [-0.35, 0, 0], [0.218, 0, 0.057], [0.07, 0, 0], [0.0492, 0, 0]]
)
_AXES = np.array([[0, 0, 1], [0, 1, 0], [0, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 0]], float)
_P_HOME = np.cumsum(_ORIGINS, axis=0)  # joint positions at q = 0 (all joint frames unrotated)


def _sleep_holding_gil(seconds: float) -> None:
    """One native sleep: no other thread of this process runs until it returns."""
    _libc.usleep(max(1, min(int(seconds * 1e6), 2**32 - 1)))


def _block_forever_holding_gil() -> None:
    """What the binding's spin does when z1_ctrl never reports the state: one native call that
    never returns (``pause()``), the GIL held; only a signal that kills the process ends it."""
    while True:
        _libc.pause()


class _Model:
    """ArmModel: forwardKinematics by product of exponentials, limits, an IK for MoveJ."""

    def __init__(self, bias_m: float) -> None:
        self.bias_m = bias_m

    def forwardKinematics(self, q: Any, index: int = 6) -> np.ndarray:
        q = np.asarray(q, dtype=np.float64).reshape(6)
        T = np.eye(4)
        for i in range(index):
            R = Rotation.from_rotvec(_AXES[i] * q[i]).as_matrix()
            E = np.eye(4)
            E[:3, :3], E[:3, 3] = R, (np.eye(3) - R) @ _P_HOME[i]
            T = T @ E
        M = np.eye(4)
        M[:3, 3] = _P_HOME[index - 1] if index > 0 else 0.0
        M[0, 3] += self.bias_m
        return T @ M

    def getJointQMin(self) -> list[float]:
        return list(np.radians([-150.0, 0.0, -165.0, -87.0, -77.0, -160.0]))

    def getJointQMax(self) -> list[float]:
        return list(np.radians([150.0, 170.0, 0.0, 87.0, 77.0, 160.0]))

    def inverseKinematics(self, T: Any, q_past: Any) -> np.ndarray | None:
        T = np.asarray(T, dtype=np.float64)
        lo, hi = np.array(self.getJointQMin()), np.array(self.getJointQMax())

        def res(q: np.ndarray) -> np.ndarray:
            F = self.forwardKinematics(q)
            return np.concatenate([F[:3, 3] - T[:3, 3], 0.2 * (F[:3, :3] - T[:3, :3]).ravel()])

        for q0 in (np.clip(q_past, lo + 1e-6, hi - 1e-6), np.array([0, 1.2, -1.4, 0.2, 0, 0])):
            r = least_squares(res, q0, bounds=(lo, hi), xtol=1e-12, ftol=1e-12, gtol=1e-12)
            if np.linalg.norm(r.fun) < 1e-5:
                return np.asarray(r.x)
        return None


class LowlevelState:
    def __init__(self, ctl: ArmInterface) -> None:
        self._ctl = ctl

    def getQ(self) -> np.ndarray:
        self._ctl._advance()
        return self._ctl._q.copy()

    def getQd(self) -> np.ndarray:
        self._ctl._advance()
        return self._ctl._qd.copy()

    def getQdd(self) -> np.ndarray:
        return np.zeros(6)

    def getQTau(self) -> np.ndarray:
        return np.zeros(6)


def postureToHomo(posture: Any) -> np.ndarray:
    p = np.asarray(posture, dtype=np.float64)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", p[:3]).as_matrix()  # robotics::rpyToRotMat
    T[:3, 3] = p[3:]
    return T


def homoToPosture(T: Any) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    return np.concatenate([Rotation.from_matrix(T[:3, :3]).as_euler("xyz"), T[:3, 3]])


class ArmInterface:
    """unitreeArm + z1_ctrl: the controller advances (time-based) whenever anything is read."""

    def __init__(self, hasGripper: bool = True) -> None:
        env = os.environ
        self.hasGripper = hasGripper
        self._running = env.get("FAKE_Z1_CONTROLLER", "1") != "0"
        self._die_on = env.get("FAKE_Z1_DIE", "")
        self._stuck = env.get("FAKE_Z1_STUCK", "0") == "1"
        self._log_path = env.get("FAKE_Z1_LOG") or None
        self._dead = False
        self._loop = False
        self._state: int = ArmFSMState.INVALID
        self._q = START_FLAT.copy()
        self._qd = np.zeros(6)
        self._cmd_q = self._q.copy()
        self._cmd_qd = np.zeros(6)
        self._track = False
        self._wait = True
        self._goal: np.ndarray | None = None
        self._speed = 1.0
        self._from = self._q.copy()
        self._t_move = 0.0
        self._t = time.monotonic()
        self.q = np.zeros(6)  # def_readwrite attributes: writing them moves nothing
        self.qd = np.zeros(6)
        self.tau = np.zeros(6)
        self.lowstate = LowlevelState(self)
        self._ctrlComp = SimpleNamespace(
            dt=DT, armModel=_Model(float(env.get("FAKE_Z1_FK_BIAS_M", "0") or 0.0))
        )

    # -- the controller --------------------------------------------------------------------
    def _log(self, call: str, *args: Any) -> None:
        if self._log_path:
            rec = {"t": time.monotonic(), "call": call, "args": [_jsonable(a) for a in args]}
            with open(self._log_path, "a") as f:
                f.write(json.dumps(rec) + "\n")

    def _maybe_die(self, call: str) -> None:
        if self._die_on == call:
            self._dead = True

    def _advance(self) -> None:
        now = time.monotonic()
        if self._dead or not self._loop or not self._running:
            self._t = now
            return
        if self._state in (ArmFSMState.MOVEJ, ArmFSMState.MOVEL, BACKTOSTART) and not self._stuck:
            assert self._goal is not None
            d = self._goal - self._from
            duration = self._move_duration()
            s = min(1.0, (now - self._t_move) / duration)
            self._q = self._from + s * d
            self._qd = d / duration if s < 1.0 else np.zeros(6)
            if s >= 1.0:
                self._state = ArmFSMState.JOINTCTRL
                self._cmd_q, self._track = self._q.copy(), False
        elif self._state == ArmFSMState.JOINTCTRL and self._track and not self._stuck:
            self._q, self._qd = self._cmd_q.copy(), self._cmd_qd.copy()
        else:
            self._qd = np.zeros(6)
        self._t = now

    def _move_duration(self) -> float:
        assert self._goal is not None
        return max(float(np.max(np.abs(self._goal - self._from))) / self._speed, 0.01)

    def _eta(self, fsm: int) -> float | None:
        """Seconds until the controller reports ``fsm``, or None if it never will."""
        if self._state == fsm:
            return 0.0
        if self._dead or not self._loop or not self._running or self._stuck:
            return None
        moving = self._state in (ArmFSMState.MOVEJ, ArmFSMState.MOVEL, BACKTOSTART)
        if fsm == ArmFSMState.JOINTCTRL and moving:
            return max(0.0, self._t_move + self._move_duration() - time.monotonic())
        return None

    def _request(self, fsm: int) -> None:
        """What the controller does with sendCmd.state (accepted within a cycle)."""
        if self._dead or not self._running or not self._loop:
            return
        self._advance()
        if fsm in (ArmFSMState.MOVEJ, ArmFSMState.MOVEL, BACKTOSTART):
            self._from, self._t_move = self._q.copy(), time.monotonic()
        if fsm == ArmFSMState.JOINTCTRL:
            self._cmd_q, self._cmd_qd = self._q.copy(), np.zeros(6)
        self._state = fsm

    def _spin_until(self, fsm: int) -> None:
        # unitreeArm.cpp: while (_ctrlComp->recvState.state != fsm) usleep(dt * 1e6); -- all of it
        # inside one native call, so the GIL is held from start to end (one sleep for the time
        # the state takes to come, or forever if it never comes)
        while True:
            self._advance()
            if self._state == fsm:
                return
            eta = self._eta(fsm)
            if eta is None:
                _block_forever_holding_gil()
            else:
                _sleep_holding_gil(eta + DT)

    # -- the binding's API -----------------------------------------------------------------
    def loopOn(self) -> None:
        self._log("loopOn")
        self._loop = True
        if self._running:
            self._state = ArmFSMState.PASSIVE

    def loopOff(self) -> None:
        self._advance()
        st = self._state
        self._log("loopOff", ArmFSMState(st).name if st in set(ArmFSMState) else st, self._q)
        self._loop = False

    def getCurrentState(self) -> Any:
        self._advance()
        return ArmFSMState(self._state) if self._state in set(ArmFSMState) else int(self._state)

    def setWait(self, flag: bool) -> None:
        self._log("setWait", flag)
        self._wait = bool(flag)

    def setFsm(self, fsm: ArmFSMState) -> None:
        self._log("setFsm", ArmFSMState(fsm).name)
        self._maybe_die("setFsm")
        self._request(int(fsm))
        if fsm != ArmFSMState.LOWCMD:
            self._spin_until(int(fsm))

    def startTrack(self, fsm: ArmFSMState) -> None:
        self._log("startTrack", ArmFSMState(fsm).name)
        self._maybe_die("startTrack")
        if fsm == ArmFSMState.JOINTCTRL:
            self._request(int(fsm))
            self._spin_until(int(fsm))
            _sleep_holding_gil(0.01)  # "wait for statePast changed"
            self._track = True

    def setArmCmd(self, q: Any, qd: Any, tau: Any) -> None:
        self._log("setArmCmd", q, qd)
        self._advance()
        self._cmd_q = np.asarray(q, dtype=np.float64).reshape(6).copy()
        self._cmd_qd = np.asarray(qd, dtype=np.float64).reshape(6).copy()

    def _move(self, name: str, fsm: ArmFSMState, posture: Any, speed: float) -> bool:
        self._log(name, posture, speed)
        self._maybe_die(name)
        self._advance()
        q = self._ctrlComp.armModel.inverseKinematics(postureToHomo(posture), self._q)
        if q is None:
            return False
        self._goal, self._speed = q, float(speed) if name == "MoveJ" else 3.0
        self._request(int(fsm))
        self._spin_until(int(fsm))
        if self._wait:
            self._spin_until(ArmFSMState.JOINTCTRL)
        return True

    def MoveJ(self, posture: Any, *args: float) -> bool:  # (posture, maxSpeed) | (.., gripper, ..)
        return self._move("MoveJ", ArmFSMState.MOVEJ, posture, args[-1])

    def MoveL(self, posture: Any, *args: float) -> bool:
        return self._move("MoveL", ArmFSMState.MOVEL, posture, args[-1])

    def backToStart(self) -> None:
        self._log("backToStart")
        self._maybe_die("backToStart")
        self._advance()
        self._goal, self._speed = START_FLAT.copy(), BACKTOSTART_SPEED
        self._request(BACKTOSTART)
        self._spin_until(BACKTOSTART)
        self._spin_until(ArmFSMState.JOINTCTRL)


def _jsonable(a: Any) -> Any:
    if isinstance(a, np.ndarray):
        return a.tolist()
    if isinstance(a, (np.floating, np.integer)):
        return a.item()
    return a
