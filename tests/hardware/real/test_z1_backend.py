"""Z1 backend against a fake ``unitree_arm_interface`` that behaves like Unitree's binding.

The fake (``fake_z1_sdk/unitree_arm_interface.py``, see its docstring for the vendor files) is a
module file the backend imports in its worker process through ``arm.sdk_lib_dir``, as it would
the real ``.so``: it numbers ``ArmFSMState`` like the C++ enum, homes to ``startFlat``, and holds
the GIL while its FSM calls spin. Knobs are environment variables, inherited by the worker.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flamectl.errors import HardwareError
from flamectl.geometry.transforms import rotation_angle_deg, translation_error_m
from flamectl.hardware.interfaces import Arm
from flamectl.hardware.kinematics import z1 as kin
from flamectl.hardware.real import z1

pytestmark = pytest.mark.timeout(120)

FAKE_SDK = Path(__file__).resolve().parent / "fake_z1_sdk"
Q_WORK = np.array([0.3, 1.0, -1.2, 0.3, 0.2, 0.1])


def _section(**kw) -> SimpleNamespace:
    base = {
        "max_joint_speed_rad_s": 3.0,
        "max_joint_accel_rad_s2": 8.0,
        "move_timeout_s": 5.0,
        "connect_timeout_s": 0.5,
        "pose_motion": "movej",
        "max_linear_speed_mps": 0.25,
        "home_on_close": True,
        "sdk_lib_dir": FAKE_SDK,
        "has_gripper": False,
    }
    base.update(kw)
    return SimpleNamespace(**base)


@pytest.fixture
def calls(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """The fake's call log (JSON lines), read back as a list of records."""
    log = tmp_path / "z1-calls.jsonl"
    monkeypatch.setenv("FAKE_Z1_LOG", str(log))
    for k in ("FAKE_Z1_CONTROLLER", "FAKE_Z1_DIE", "FAKE_Z1_STUCK", "FAKE_Z1_FK_BIAS_M"):
        monkeypatch.delenv(k, raising=False)

    def read() -> list[dict]:
        if not log.exists():
            return []
        return [json.loads(line) for line in log.read_text().splitlines()]

    return read


@pytest.fixture
def arm(calls):
    a = z1.open_arm(_section(), None)
    yield a
    a.close()


def _names(records: list[dict]) -> list[str]:
    return [r["call"] for r in records]


def _pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    return translation_error_m(T_a, T_b), float(np.radians(rotation_angle_deg(T_a, T_b)))


def test_missing_binding_is_one_clear_line(tmp_path: Path) -> None:
    with pytest.raises(HardwareError) as exc:
        z1.open_arm(_section(sdk_lib_dir=tmp_path), None)
    assert str(exc.value) == (
        "the Unitree Z1 Python binding `unitree_arm_interface` is not importable: build it from the "
        f"z1_sdk (see docs/hardware.md); looked in arm.sdk_lib_dir={tmp_path}"
    )


def test_controller_not_answering_fails_fast(calls, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FAKE_Z1_CONTROLLER", "0")
    t0 = time.monotonic()
    with pytest.raises(HardwareError, match="no answer from z1_ctrl within 0.2 s"):
        z1.open_arm(_section(connect_timeout_s=0.2), None)
    assert time.monotonic() - t0 < 15.0  # worker start-up (an interpreter) + 0.2 s
    assert _names(calls())[-1] == "loopOff"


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


def test_quintic_duration_respects_both_limits(rng: np.random.Generator) -> None:
    tau = np.linspace(0.0, 1.0, 2001)
    for _ in range(20):
        q0, q1 = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6)
        vmax, amax = rng.uniform(0.3, 3.0), rng.uniform(0.5, 10.0)
        T = z1.quintic_duration(q0, q1, vmax, amax)
        d = float(np.max(np.abs(q1 - q0)))
        v = 30 * tau**2 * (1 - tau) ** 2 * d / T
        a = 60 * tau * (1 - tau) * (1 - 2 * tau) * d / T**2
        assert np.max(v) <= vmax * (1 + 1e-9)
        assert np.max(np.abs(a)) <= amax * (1 + 1e-6)
        # and it is the shortest such: one of the two limits is reached
        assert max(np.max(v) / vmax, np.max(np.abs(a)) / amax) > 0.999


def test_arm_protocol_state_read_back_and_kinematics(arm: z1.Z1Arm) -> None:
    assert isinstance(arm, Arm)
    assert np.allclose(arm.joint_positions(), kin.START_FLAT_Q)
    assert arm.fsm_state() == "PASSIVE"  # z1_ctrl's state after start-up
    assert np.allclose(arm.joint_lower_rad, kin.JOINT_LOWER_RAD)
    T = arm.forward_kinematics(Q_WORK)
    q = arm.inverse_kinematics(T, Q_WORK + 0.05)
    assert q is not None
    assert np.allclose(arm.forward_kinematics(q), T, atol=1e-4)
    far = np.eye(4)
    far[:3, 3] = [2.0, 0, 0]
    assert arm.inverse_kinematics(far) is None


def test_kinematics_agree_with_the_controller_model_at_connect(calls) -> None:
    """The fake's armModel is an independent product-of-exponentials FK: flamectl's chain must
    match it (at startFlat, "forward", spread poses) to well under a millimetre."""
    a = z1.open_arm(_section(), None)
    try:
        qs = z1.FK_CHECK_Q
        model = a.link.call("fk", "model_fk", list(qs), timeout_s=2.0)
        dp, dr, _ = z1.kinematics_disagreement(model, qs, np.eye(4))
        assert dp < 1e-9 and dr < 1e-9
    finally:
        a.close()


def test_kinematics_disagreeing_with_the_controller_refuses_to_run(
    calls, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("FAKE_Z1_FK_BIAS_M", "0.01")
    with pytest.raises(HardwareError) as exc:
        z1.open_arm(_section(), None)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith("Z1: flamectl's kinematics disagree with z1_ctrl's armModel by 10.0 mm")
    assert _names(calls())[-1] == "loopOff"
    assert not [c for c in calls() if c["call"] in ("MoveJ", "MoveL", "setArmCmd")]


def test_move_pose_movej_with_speed_limit_and_blocking(arm: z1.Z1Arm, calls) -> None:
    T = kin.forward_kinematics(Q_WORK)
    arm.move_pose(T, timeout_s=5.0)
    rec = calls()
    movej = next(c for c in rec if c["call"] == "MoveJ")
    posture, speed = movej["args"]
    assert speed == 3.0  # max_joint_speed_rad_s
    assert np.allclose(posture, z1.posture_from_T(T))
    waits = [c["args"][0] for c in rec if c["call"] == "setWait"]
    assert waits == [False]  # the SDK call does not wait for the motion; we supervise it
    dp, dr = _pose_error(arm.forward_kinematics(), T)
    assert dp < 0.005 and dr < 0.02
    assert arm.fsm_state() == "JOINTCTRL"


def test_move_pose_movel(calls) -> None:
    a = z1.open_arm(_section(pose_motion="movel"), None)
    try:
        a.move_pose(kin.forward_kinematics(Q_WORK))
        (call,) = [c for c in calls() if c["call"] in ("MoveJ", "MoveL")]
        assert call["call"] == "MoveL"
        assert call["args"][1] == 0.25
    finally:
        a.close()


def test_unreachable_pose_is_refused_before_moving(arm: z1.Z1Arm, calls) -> None:
    T = np.eye(4)
    T[:3, 3] = [1.5, 0.0, 0.3]
    with pytest.raises(HardwareError, match="unreachable"):
        arm.move_pose(T)
    assert "MoveJ" not in _names(calls())


def test_move_joints_is_speed_and_acceleration_limited(arm: z1.Z1Arm, calls) -> None:
    target = np.array([0.4, 0.5, -0.6, 0.2, 0.1, -0.3])
    start = arm.joint_positions()
    arm.move_joints(target, timeout_s=5.0)
    rec = calls()
    assert any(c["call"] == "startTrack" and c["args"] == ["JOINTCTRL"] for c in rec)
    assert np.max(np.abs(arm.joint_positions() - target)) < 0.01
    cmds = [c for c in rec if c["call"] == "setArmCmd"]
    t = np.array([c["t"] for c in cmds])
    q = np.array([c["args"][0] for c in cmds])
    qd = np.array([c["args"][1] for c in cmds])
    assert len(cmds) > 50  # streamed at the SDK's 500 Hz by the worker, not a jump
    assert np.max(np.abs(qd)) <= 3.0 + 1e-9
    assert np.allclose(qd[0], 0.0) and np.allclose(qd[-1], 0.0)
    assert np.allclose(q[-1], target)
    # acceleration of the commanded velocity over ~20 ms windows stays within the limit
    k = 10
    acc = np.abs(qd[k:] - qd[:-k]) / (t[k:] - t[:-k])[:, None]
    assert np.max(acc) <= 8.0 * 1.15
    assert t[-1] - t[0] >= 0.95 * z1.quintic_duration(start, target, 3.0, 8.0)
    with pytest.raises(HardwareError, match="outside the joint limits"):
        arm.move_joints(np.array([0.0, -0.5, 0.0, 0.0, 0.0, 0.0]))


def test_stuck_arm_times_out_and_holds(calls, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FAKE_Z1_STUCK", "1")
    a = z1.open_arm(_section(home_on_close=False), None)
    try:
        with pytest.raises(HardwareError, match="did not finish in time"):
            a.move_pose(kin.forward_kinematics(Q_WORK), timeout_s=0.3)
        rec = calls()
        assert _names(rec)[-2:] == ["startTrack", "setArmCmd"]  # holding where it is
    finally:
        a.close()


def test_close_homes_to_start_flat_then_passive_then_stops_the_loop(calls) -> None:
    a = z1.open_arm(_section(), None)
    a.move_joints(np.array([0.3, 0.4, -0.5, 0.0, 0.0, 0.0]))
    t0 = time.monotonic()
    a.close()
    assert time.monotonic() - t0 < 4.0  # no 15 s wait for a pose the controller never goes to
    a.close()
    rec = calls()
    assert _names(rec)[-3:] == ["backToStart", "setFsm", "loopOff"]
    assert rec[-2]["args"] == ["PASSIVE"]
    state, q = rec[-1]["args"]
    assert state == "PASSIVE"
    assert np.allclose(q, kin.START_FLAT_Q, atol=1e-9)
    assert not a.link.alive
    with pytest.raises(HardwareError, match="closed"):
        a.move_joints(np.zeros(6))


@pytest.mark.parametrize("call", ["MoveJ", "startTrack"])
def test_a_binding_call_that_never_returns_ends_in_a_clear_error(
    calls, monkeypatch: pytest.MonkeyPatch, call: str
) -> None:
    """z1_ctrl dies during the call: the fake spins forever holding its process's GIL. Our
    process keeps running (a ticker thread never stalls), the call ends at its timeout with one
    clear line, the worker is killed, and the arm refuses further commands."""
    monkeypatch.setenv("FAKE_Z1_DIE", call)
    a = z1.open_arm(_section(connect_timeout_s=0.5), None)
    ticks: list[float] = []
    stop = threading.Event()

    def ticker() -> None:
        while not stop.is_set():
            ticks.append(time.monotonic())
            time.sleep(0.01)

    th = threading.Thread(target=ticker, daemon=True)
    th.start()
    t0 = time.monotonic()
    try:
        move = (
            (lambda: a.move_pose(kin.forward_kinematics(Q_WORK)))
            if call == "MoveJ"
            else (lambda: a.move_joints(Q_WORK))
        )
        with pytest.raises(HardwareError) as exc:
            move()
        elapsed = time.monotonic() - t0
    finally:
        stop.set()
        th.join()
    msg = str(exc.value)
    assert msg == (
        f"Z1: {call}{'(JOINTCTRL)' if call == 'startTrack' else ''} did not return within 0.5 s; "
        "the binding's worker was killed (is z1_ctrl running and the arm powered?)"
    )
    assert 0.5 <= elapsed <= 0.5 + 1.0
    gaps = np.diff([t for t in ticks if t >= t0])
    assert len(gaps) > 10 and np.max(gaps) < 0.25  # this process was never frozen
    assert not a.link.alive
    with pytest.raises(HardwareError, match="worker was killed"):
        a.joint_positions()
    a.close()  # closes without hanging or raising: nothing left to command


def test_a_stalled_binding_call_during_a_burn_closes_the_gas(
    calls, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Through the torch controller (pure fakes of tests/safety, their torch): a Z1 call that
    never returns mid-burn becomes a HardwareError within its timeout and the gas is closed."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "safety"))
    from safety_fakes import FakeRobot

    from flamectl.config.schema import SafetyConfig
    from flamectl.io.events import EventLog
    from flamectl.safety.controller import TorchController, TorchState

    monkeypatch.setenv("FAKE_Z1_DIE", "MoveJ")
    z1arm = z1.open_arm(_section(connect_timeout_s=0.5), None)
    robot = FakeRobot()
    events = EventLog(None, robot.clock.now)
    t_call: list[float] = []
    try:
        with TorchController(robot, SafetyConfig(watchdog_timeout_s=2.0), events) as c:
            c.arm(robot.arm.T)

            def on_frames(frames: dict) -> None:
                if c.state == TorchState.BURNING and not t_call:
                    assert robot.ftorch.gas
                    t_call.append(time.monotonic())
                    z1arm.move_pose(kin.forward_kinematics(Q_WORK))  # z1_ctrl dies in here

            with pytest.raises(HardwareError, match="did not return within 0.5 s"):
                c.burn(5.0, on_frames=on_frames)
            elapsed = time.monotonic() - t_call[0]
            assert not robot.ftorch.gas
            assert c.state == TorchState.IDLE
        assert elapsed <= 0.5 + 1.0
        assert "HardwareError: Z1: MoveJ did not return" in events.of("gas_closed")[-1]["reason"]
    finally:
        z1arm.close()


MISSION = """
import sys, time
from types import SimpleNamespace
import numpy as np
from flamectl.hardware.kinematics import z1 as kin
from flamectl.hardware.real import z1
sec = SimpleNamespace(max_joint_speed_rad_s=3.0, move_timeout_s=60.0, connect_timeout_s=60.0,
    pose_motion="movej", max_linear_speed_mps=0.25, home_on_close=True, sdk_lib_dir=sys.argv[1],
    has_gripper=False)
a = z1.open_arm(sec, None)
print(a.link.proc.pid, flush=True)
a.move_pose(kin.forward_kinematics(np.array([0.3, 1.0, -1.2, 0.3, 0.2, 0.1])))  # hangs in the worker
"""


def test_the_worker_dies_with_the_mission_process(calls, monkeypatch: pytest.MonkeyPatch) -> None:
    """SIGKILL of the mission process mid-call: the worker, stuck in the binding, goes too."""
    import os
    import signal
    import subprocess

    monkeypatch.setenv("FAKE_Z1_DIE", "MoveJ")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[3]))
    proc = subprocess.Popen(
        [sys.executable, "-c", MISSION, str(FAKE_SDK)], stdout=subprocess.PIPE, text=True, env=env
    )
    try:
        assert proc.stdout is not None
        worker = int(proc.stdout.readline())
        deadline = time.monotonic() + 30
        while "MoveJ" not in _names(calls()):  # the worker is now stuck in MoveJ
            assert time.monotonic() < deadline
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 5
        while True:
            try:
                os.kill(worker, 0)
            except ProcessLookupError:
                break
            with open(f"/proc/{worker}/stat") as f:
                if f.read().split(")")[-1].split()[0] == "Z":
                    break  # a zombie (already dead), waiting for init to reap it
            assert time.monotonic() < deadline, "the worker outlived the mission process"
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_the_config_schema_carries_the_z1_profile_and_start_pose(calls) -> None:
    """``arm.max_joint_accel_rad_s2`` / ``arm.start_q_rad`` are read by the backend, so the config
    (which forbids unknown keys) must accept them, and a start pose outside the limits is refused."""
    from flamectl.config.devices import ArmConfig

    calib = Path(__file__).resolve().parents[3] / "calib" / "sim" / "arm.yaml"
    start = (0.0, 0.0, -0.005, -0.05, 0.0, 0.0)
    section = ArmConfig.model_validate(
        {
            "backend": "z1",
            "calibration": calib,
            "sdk_lib_dir": FAKE_SDK,
            "max_joint_accel_rad_s2": 8.0,
            "start_q_rad": list(start),
            "connect_timeout_s": 0.5,
        }
    )
    a = z1.open_arm(section, None)
    try:
        assert a.max_joint_accel_rad_s2 == 8.0
        np.testing.assert_array_equal(a.start_q, start)
    finally:
        a.close()
    bad = section.model_copy(update={"start_q_rad": (0.0, 0.0, 0.5, 0.0, 0.0, 0.0)})
    with pytest.raises(HardwareError, match=r"arm.start_q_rad: joint 3"):
        z1.open_arm(bad, None)
