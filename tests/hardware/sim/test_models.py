"""The simulator's parts on their own: base and arm models, the rig's frames, the environment's
flame and scene objects, fault injection — without a robot or a trial."""

from __future__ import annotations

import numpy as np
import pytest

from flamectl.config import Config
from flamectl.errors import HardwareError
from flamectl.geometry.transforms import compose
from flamectl.hardware.kinematics import z1
from flamectl.hardware.sim import mounts
from flamectl.hardware.sim.arm import ArmModel
from flamectl.hardware.sim.base import BaseModel
from flamectl.hardware.sim.faults import ActiveFaults
from flamectl.hardware.sim.world import SimWorld


def _base(config: Config, faults: ActiveFaults | None = None) -> BaseModel:
    sc = config.sim.model_copy(update={"start_standing": True})
    return BaseModel.create(sc, 0.5, np.random.default_rng(3), faults or ActiveFaults())


def _run(step: object, seconds: float, h: float = 0.02) -> None:
    for _ in range(round(seconds / h)):
        step(h)  # type: ignore[operator]


def test_base_walks_to_its_goal_within_its_speed_and_its_odometry_drifts(config: Config) -> None:
    b = _base(config)
    b.command_goal(1.5, 0.0, 0.0)
    top = 0.0
    for _ in range(600):
        b.step(0.02)
        top = max(top, float(np.hypot(b.vx, b.vy)))
    assert top <= 0.5 + 1e-9
    assert abs(b.ox - 1.5) < 0.02 and not b.moving()
    # the truth walked a different distance than the odometry says (scale error and noise)
    assert abs(b.x - b.ox) > 1e-4
    T = compose(b.T_world_odom(), b.T_odom_body_measured())
    np.testing.assert_allclose(T, b.T_world_body(), atol=1e-12)


def test_base_estop_stops_and_sits_and_refuses_commands(config: Config) -> None:
    faults = ActiveFaults()
    b = _base(config, faults)
    b.command_goal(2.0, 0.0, 0.0)
    _run(b.step, 1.0)
    assert b.moving()
    faults.names.add("estop")
    b.engage_estop(1.0)
    _run(b.step, 1.0)
    assert not b.moving() and not b.standing and b.goal is None
    assert b.height == pytest.approx(mounts.SIT_HEIGHT_M)
    with pytest.raises(HardwareError, match="E-stop"):
        b.command_goal(0.0, 0.0, 0.0)
    faults.names = {"lease-loss"}
    with pytest.raises(HardwareError, match="lease"):
        b.stand(True)


def test_base_teleport_resets_the_odometry(config: Config) -> None:
    b = _base(config)
    b.teleport(1.0, -2.0, 0.5)
    np.testing.assert_allclose(b.T_world_odom(), np.eye(4), atol=1e-12)
    assert (b.x, b.ox, b.goal) == (1.0, 1.0, None)


def test_arm_moves_at_its_joint_speed_and_sags_after_a_fault() -> None:
    faults = ActiveFaults()
    a = ArmModel.stowed(1.0, faults)
    q = mounts.capture_pose_q()
    a.command(q)
    q0 = a.q.copy()
    _run(a.step, 0.1)
    assert float(np.max(np.abs(a.q - q0))) == pytest.approx(0.1, abs=1e-9)
    _run(a.step, 5.0)
    assert a.at_target(1e-9)
    with pytest.raises(HardwareError, match="limits"):
        a.command(z1.JOINT_UPPER_RAD + 0.5)
    faults.names.add("arm-fault")
    _run(a.step, 1.0)
    assert not np.allclose(a.q, q) and a.at_target()  # the target follows the sagging pose
    with pytest.raises(HardwareError, match="fault"):
        a.command(q)
    a.set_joints(q)
    np.testing.assert_array_equal(a.q, z1.clip_to_limits(q))


def test_rig_frames_follow_the_base_and_the_arm(config: Config) -> None:
    w = SimWorld.from_config(config, seed=5)
    rig = w.rig
    T_ee = rig.T_world_ee()
    np.testing.assert_allclose(
        rig.T_world_camera("cam1"), compose(T_ee, rig.true_extrinsics["T_ee_cam1"])
    )
    w.arm.set_joints(mounts.capture_pose_q())
    assert not np.allclose(rig.T_world_ee(), T_ee)
    np.testing.assert_allclose(rig.T_world_frame("nozzle"), w.truth.T_world_nozzle())
    with pytest.raises(ValueError, match="board parent"):
        rig.T_world_frame("moon")
    with pytest.raises(HardwareError, match="no camera"):
        rig.T_world_camera("cam9")
    # the true mounting differs from the design by the configured calibration error
    assert not np.allclose(rig.true_extrinsics["T_body_cam0"], rig.design_extrinsics["T_body_cam0"])


def test_environment_flame_is_one_state_per_instant(config: Config) -> None:
    w = SimWorld.from_config(config, seed=5)
    env = w.env
    calls: list[int] = []

    def nozzle() -> np.ndarray:
        calls.append(1)
        return w.T_world_nozzle()

    assert env.flame(0.0, nozzle) is None and not calls  # out: the pose is not even needed
    env.t += 0.1
    st = env.flame(1.0, nozzle)
    assert st is not None and env.flame(1.0, nozzle) is st and len(calls) == 1
    env.t += 0.1
    assert env.flame(1.0, nozzle) is not st


def test_fault_injection_effects_and_clearing(config: Config) -> None:
    w = SimWorld.from_config(config, seed=5)
    with pytest.raises(ValueError, match="unknown fault"):
        w.inject("meteor")
    with pytest.raises(ValueError, match="no thermal camera"):
        w.inject("thermal-dropout:cam7")
    w.torch["channels"][0] = True
    w.inject("relay-disconnect")
    assert not w.torch["connected"] and w.faults.has("relay-disconnect")
    w.inject("thermal-dropout:cam1")
    assert w.faults.has("thermal-dropout", "cam1") and not w.faults.has("thermal-dropout", "cam0")
    w.inject("estop")
    assert w.base.estop_since == w.t
    w.inject("person")
    assert len(w.env.persons) == 1 and not w.faults.names & {"person"}
    w.clear("relay-disconnect")
    assert w.torch["connected"] and not any(w.torch["channels"])  # back with every channel off
    w.clear()
    assert not w.faults.names and not w.env.persons and w.base.estop_since is None


def test_boards_are_placed_relative_to_a_frame(config: Config) -> None:
    w = SimWorld.from_config(config, seed=5)
    with pytest.raises(ValueError, match="board parent"):
        w.place_board(object(), np.eye(4), parent="moon")
    a = w.place_board(object(), np.eye(4), parent="nozzle")
    b = w.place_board(object(), np.eye(4))
    assert a != b and set(w.env.boards) == {a, b}
    (placement, T_world_board), _ = w.scene().boards
    assert placement.id == a and placement.parent == "nozzle"
    np.testing.assert_allclose(T_world_board, w.T_world_nozzle())
    w.remove_board(a)
    assert set(w.env.boards) == {b}
    w.remove_board()
    assert not w.env.boards
