"""Z1 backend against a fake ``unitree_arm_interface`` module with the real binding's API surface.

The fake numbers ``ArmFSMState`` like the C++ enum (MOVEJ=4, TOSTATE=8, LOWCMD=16), not like the
binding's stub file (TOSTATE=9, LOWCMD=12): code that used numbers instead of names would fail here.
"""

from __future__ import annotations

import enum
import sys
import threading
import time
import types
from types import SimpleNamespace
from typing import ClassVar

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flamectl.errors import HardwareError
from flamectl.hardware.interfaces import Arm
from flamectl.hardware.kinematics import z1 as kin
from flamectl.hardware.real import z1

pytestmark = pytest.mark.timeout(60)

BACKTOSTART_CPP = 14  # a C++ state the binding's enum does not export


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


class LowlevelState:
    def __init__(self, ctl: FakeArmInterface) -> None:
        self._ctl = ctl

    def getQ(self) -> np.ndarray:
        with self._ctl.lock:
            return self._ctl.q_meas.copy()

    def getQd(self) -> np.ndarray:
        return np.zeros(6)

    def getQdd(self) -> np.ndarray:
        return np.zeros(6)

    def getQTau(self) -> np.ndarray:
        return np.zeros(6)


class FakeArmInterface:
    """Stands in for ArmInterface + z1_ctrl: a 500 Hz 'controller' thread moves the joints."""

    controller_running = True
    stuck = False
    instances: ClassVar[list[FakeArmInterface]] = []

    def __init__(self, hasGripper: bool = True) -> None:
        self.hasGripper = hasGripper
        self.lock = threading.Lock()
        self.q_meas = np.array(kin.HOME_Q, dtype=np.float64)
        self.q, self.qd, self.tau = self.q_meas.copy(), np.zeros(6), np.zeros(6)
        self.state: int = ArmFSMState.INVALID
        self.goal: np.ndarray | None = None
        self.goal_speed = 1.0
        self.calls: list[tuple] = []
        self.cmds: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.wait = True
        self.lowstate = LowlevelState(self)
        model = SimpleNamespace(
            getJointQMin=lambda: kin.JOINT_LOWER_RAD.copy(),
            getJointQMax=lambda: kin.JOINT_UPPER_RAD.copy(),
        )
        self._ctrlComp = SimpleNamespace(dt=0.002, armModel=model)
        self._run = False
        self._thread: threading.Thread | None = None
        FakeArmInterface.instances.append(self)

    # the controller
    def _loop(self) -> None:
        while self._run:
            with self.lock:
                if (
                    self.state in (ArmFSMState.MOVEJ, ArmFSMState.MOVEL, BACKTOSTART_CPP)
                    and not self.stuck
                ):
                    step = self.goal - self.q_meas
                    lim = self.goal_speed * 0.002
                    self.q_meas = self.q_meas + np.clip(step, -lim, lim)
                    if np.max(np.abs(self.goal - self.q_meas)) < 1e-9:
                        self.state = ArmFSMState.JOINTCTRL
                        self.q = self.q_meas.copy()
                elif self.state == ArmFSMState.JOINTCTRL and not self.stuck:
                    self.q_meas = np.asarray(self.q, dtype=np.float64).copy()
            time.sleep(0.002)

    # the API surface of the binding
    def loopOn(self) -> None:
        self.calls.append(("loopOn",))
        if self.controller_running:
            self.state = ArmFSMState.JOINTCTRL
        self._run = True
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def loopOff(self) -> None:
        self.calls.append(("loopOff",))
        self._run = False
        if self._thread is not None:
            self._thread.join()

    def getCurrentState(self) -> int:
        return self.state

    def setWait(self, flag: bool) -> None:
        self.wait = flag

    def setFsm(self, fsm: ArmFSMState) -> bool:
        self.calls.append(("setFsm", fsm.name))
        self.state = fsm
        return True

    def startTrack(self, fsm: ArmFSMState) -> None:
        self.calls.append(("startTrack", fsm.name))
        with self.lock:
            self.state = fsm
            self.q = self.q_meas.copy()

    def setArmCmd(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> None:
        with self.lock:
            self.q, self.qd = np.asarray(q, dtype=np.float64).copy(), np.asarray(qd).copy()
            self.cmds.append((time.monotonic(), self.q.copy(), self.qd.copy()))

    def _move(self, name: str, state: ArmFSMState, posture: np.ndarray, speed: float) -> bool:
        self.calls.append((name, np.asarray(posture, dtype=np.float64).copy(), speed))
        q = kin.inverse_kinematics(postureToHomo(posture), self.q_meas)
        if q is None:
            return False
        with self.lock:
            self.goal, self.goal_speed, self.state = q, speed if name == "MoveJ" else 3.0, state
        return True

    def MoveJ(
        self, posture, *args
    ) -> bool:  # MoveJ(posture, maxSpeed) | MoveJ(posture, gripperPos, maxSpeed)
        return self._move("MoveJ", ArmFSMState.MOVEJ, posture, args[-1])

    def MoveL(self, posture, *args) -> bool:
        return self._move("MoveL", ArmFSMState.MOVEL, posture, args[-1])

    def backToStart(self) -> None:
        self.calls.append(("backToStart",))
        with self.lock:
            self.goal, self.goal_speed, self.state = np.zeros(6), 3.0, BACKTOSTART_CPP


def postureToHomo(posture) -> np.ndarray:
    p = np.asarray(posture, dtype=np.float64)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", p[:3]).as_matrix()  # robotics::rpyToRotMat
    T[:3, 3] = p[3:]
    return T


def homoToPosture(T) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    return np.concatenate([Rotation.from_matrix(T[:3, :3]).as_euler("xyz"), T[:3, 3]])


@pytest.fixture
def binding(monkeypatch: pytest.MonkeyPatch) -> types.ModuleType:
    mod = types.ModuleType("unitree_arm_interface")
    mod.ArmFSMState = ArmFSMState
    mod.ArmInterface = FakeArmInterface
    mod.LowlevelState = LowlevelState
    mod.postureToHomo = postureToHomo
    mod.homoToPosture = homoToPosture
    monkeypatch.setitem(sys.modules, "unitree_arm_interface", mod)
    monkeypatch.setattr(FakeArmInterface, "controller_running", True)
    monkeypatch.setattr(FakeArmInterface, "stuck", False)
    FakeArmInterface.instances.clear()
    return mod


def _section(**kw) -> SimpleNamespace:
    base = {
        "max_joint_speed_rad_s": 3.0,
        "move_timeout_s": 5.0,
        "connect_timeout_s": 0.5,
        "pose_motion": "movej",
        "max_linear_speed_mps": 0.25,
        "home_on_close": True,
        "sdk_lib_dir": None,
        "has_gripper": False,
    }
    base.update(kw)
    return SimpleNamespace(**base)


Q_WORK = np.array([0.3, 1.0, -1.2, 0.3, 0.2, 0.1])


@pytest.fixture
def arm(binding):
    a = z1.open_arm(_section(), None)
    yield a
    a.close()


def test_missing_binding_is_one_clear_line(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "unitree_arm_interface", None)
    with pytest.raises(HardwareError) as exc:
        z1.open_arm(_section(), None)
    assert str(exc.value) == (
        "the Unitree Z1 Python binding `unitree_arm_interface` is not importable: build it from the "
        "z1_sdk (see docs/hardware.md)"
    )


def test_controller_not_answering_fails_fast(binding, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(FakeArmInterface, "controller_running", False)
    t0 = time.monotonic()
    with pytest.raises(HardwareError, match="no answer from z1_ctrl"):
        z1.open_arm(_section(connect_timeout_s=0.2), None)
    assert time.monotonic() - t0 < 2.0
    assert FakeArmInterface.instances[-1].calls[-1] == ("loopOff",)


def test_posture_convention_and_round_trip(rng: np.random.Generator) -> None:
    for _ in range(20):
        rpy = rng.uniform(-1.2, 1.2, 3)
        xyz = rng.uniform(-0.5, 0.5, 3)
        T = z1.T_from_posture(np.concatenate([rpy, xyz]))
        r, p, y = rpy
        Rz = Rotation.from_rotvec([0, 0, y]).as_matrix()
        Ry = Rotation.from_rotvec([0, p, 0]).as_matrix()
        Rx = Rotation.from_rotvec([r, 0, 0]).as_matrix()
        assert np.allclose(T[:3, :3], Rz @ Ry @ Rx)
        assert np.allclose(z1.posture_from_T(T), np.concatenate([rpy, xyz]))


def test_arm_protocol_state_read_back_and_kinematics(arm: z1.Z1Arm) -> None:
    assert isinstance(arm, Arm)
    assert np.allclose(arm.joint_positions(), kin.HOME_Q)
    assert np.allclose(arm.joint_lower_rad, kin.JOINT_LOWER_RAD)
    T = arm.forward_kinematics(Q_WORK)
    q = arm.inverse_kinematics(T, Q_WORK + 0.05)
    assert q is not None
    assert np.allclose(arm.forward_kinematics(q), T, atol=1e-4)
    far = np.eye(4)
    far[:3, 3] = [2.0, 0, 0]
    assert arm.inverse_kinematics(far) is None


def test_move_pose_movej_with_speed_limit_and_blocking(arm: z1.Z1Arm) -> None:
    fake = FakeArmInterface.instances[-1]
    T = kin.forward_kinematics(Q_WORK)
    arm.move_pose(T, timeout_s=5.0)
    _name, posture, speed = next(c for c in fake.calls if c[0] == "MoveJ")
    assert speed == 3.0  # max_joint_speed_rad_s
    assert np.allclose(posture, z1.posture_from_T(T))
    assert not fake.wait  # the SDK call does not block; we supervise with a timeout
    dp, dr = kin.pose_error(arm.forward_kinematics(), T)
    assert dp < 0.005 and dr < 0.02
    assert fake.getCurrentState() == ArmFSMState.JOINTCTRL


def test_move_pose_movel(binding) -> None:
    a = z1.open_arm(_section(pose_motion="movel"), None)
    try:
        fake = FakeArmInterface.instances[-1]
        a.move_pose(kin.forward_kinematics(Q_WORK))
        (call,) = [c for c in fake.calls if c[0] in ("MoveJ", "MoveL")]
        assert call[0] == "MoveL"
        assert call[2] == 0.25
    finally:
        a.close()


def test_unreachable_pose_is_refused_before_moving(arm: z1.Z1Arm) -> None:
    fake = FakeArmInterface.instances[-1]
    T = np.eye(4)
    T[:3, 3] = [1.5, 0.0, 0.3]
    with pytest.raises(HardwareError, match="unreachable"):
        arm.move_pose(T)
    assert not [c for c in fake.calls if c[0] == "MoveJ"]


def test_move_joints_is_speed_limited_and_reaches_target(arm: z1.Z1Arm) -> None:
    fake = FakeArmInterface.instances[-1]
    target = np.array([0.4, 0.5, -0.6, 0.2, 0.1, -0.3])
    arm.move_joints(target, timeout_s=5.0)
    assert ("startTrack", "JOINTCTRL") in fake.calls
    assert np.max(np.abs(arm.joint_positions() - target)) < 0.01
    t = np.array([c[0] for c in fake.cmds])
    q = np.array([c[1] for c in fake.cmds])
    qd = np.array([c[2] for c in fake.cmds])
    assert np.max(np.abs(qd)) <= 3.0 + 1e-9
    # the commanded ramp cannot be faster than the limit: it takes at least max|dq| / 3 rad/s
    assert t[-1] - t[0] >= 0.95 * float(np.max(np.abs(target - kin.HOME_Q))) / 3.0
    assert np.all(np.abs(np.diff(q, axis=0)) <= np.abs(target - kin.HOME_Q) + 1e-12)
    assert np.allclose(qd[-1], 0.0)
    with pytest.raises(HardwareError, match="outside the joint limits"):
        arm.move_joints(np.array([0.0, -0.5, 0.0, 0.0, 0.0, 0.0]))


def test_stuck_arm_times_out_and_holds(arm: z1.Z1Arm) -> None:
    fake = FakeArmInterface.instances[-1]
    fake.stuck = True
    with pytest.raises(HardwareError, match="did not finish in time"):
        arm.move_pose(kin.forward_kinematics(Q_WORK), timeout_s=0.3)
    assert fake.calls[-1] == ("startTrack", "JOINTCTRL")  # holding where it is
    fake.stuck = False


def test_close_goes_back_to_start_then_stops_the_loop(binding) -> None:
    a = z1.open_arm(_section(), None)
    fake = FakeArmInterface.instances[-1]
    a.move_joints(np.array([0.3, 0.4, -0.5, 0.0, 0.0, 0.0]))
    a.close()
    a.close()
    names = [c[0] for c in fake.calls]
    assert names[-2:] == ["backToStart", "loopOff"]
    assert np.max(np.abs(fake.q_meas)) < 0.03
    with pytest.raises(HardwareError, match="closed"):
        a.move_joints(np.zeros(6))
