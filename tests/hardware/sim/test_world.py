"""The simulated world: determinism, camera model, flame and heat, faults, base, people."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
from simhelpers import burn, light

from flamectl.config import Config
from flamectl.errors import HardwareError
from flamectl.geometry.transforms import compose, invert, transform_points
from flamectl.hardware.interfaces import Pose2D, Robot
from flamectl.hardware.kinematics import chain
from flamectl.hardware.registry import open_robot
from flamectl.hardware.sim import mounts
from flamectl.hardware.sim.scoring import compare_fit, tube_inside
from flamectl.hardware.sim.world import FAULTS, SimWorld


def _frames(config: Config, seed: int) -> list[np.ndarray]:
    r = open_robot(config, seed=seed)
    try:
        r.arm.move_joints(mounts.capture_pose_q())
        light(r)
        burn(r, 0.5)
        return [r.thermal[c].read().temp_K for c in ("cam0", "cam1") for _ in range(2)]
    finally:
        r.close()


def test_deterministic_under_seed(config: Config) -> None:
    a, b, c = _frames(config, 11), _frames(config, 11), _frames(config, 12)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert any(not np.array_equal(x, z) for x, z in zip(a, c, strict=True))


def test_thermal_frames_look_like_a_lepton(robot: Robot) -> None:
    robot.arm.move_joints(mounts.capture_pose_q())
    cold = robot.thermal["cam0"].read()
    assert cold.temp_K.shape == (120, 160) and cold.temp_K.dtype == np.float32
    assert 280 < float(np.median(cold.temp_K)) < 310
    assert float(cold.temp_K.max()) < 373.15  # no flame yet
    light(robot)
    burn(robot, 2.0)
    f0, f1 = robot.thermal["cam0"].read(), robot.thermal["cam1"].read()
    assert f0.t == pytest.approx(f1.t)  # one frame clock: synchronised pairs
    assert f1.seq == f0.seq
    for f in (f0, f1):
        counts = f.temp_K / 0.01
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-3)  # 0.01 K quantisation
        assert float(f.temp_K.max()) <= 655.35
        assert 100 < int(np.sum(f.temp_K > 373.15)) < 12000
    assert float(f1.temp_K.max()) == pytest.approx(655.35)  # saturates along the flame
    # frames come at < 9 Hz
    t0 = robot.thermal["cam0"].read().t
    t1 = robot.thermal["cam0"].read().t
    assert 1 / 9.0 < t1 - t0 < 0.2


def test_known_point_projects_where_the_calibration_says(robot: Robot) -> None:
    """A heated chessboard in front of cam0: its corners are detected where the TRUE camera model
    projects them, and off by about the injected calibration error under the BELIEVED one."""
    from flamectl.calibration.boards import parse_board_spec, to_gray8

    world: SimWorld = robot.sim
    board = parse_board_spec("chessboard:7x6:0.03")
    T_cam_board = np.eye(4)
    T_cam_board[:3, 3] = [-0.09, -0.075, 0.45]
    T_world_board = compose(world.T_world_camera("cam0"), T_cam_board)
    world.place_board(board, T_world_board, "world", hot_K=330.0)
    img = robot.thermal["cam0"].read().temp_K
    gray, _ = to_gray8(img)
    det = board.detect(gray)
    assert det is not None
    true_cam = world.truth.intrinsics()["cam0"]
    px_true = true_cam.project_from(T_cam_board, det.object_points)
    err_true = np.linalg.norm(det.pixels - px_true, axis=1)
    assert float(np.median(err_true)) < 0.35
    # the believed model: intrinsics and mounting from calib/sim/cam0.yaml
    T_body_cam_believed = robot.extrinsics["T_body_cam0"]
    T_cam_board_believed = compose(
        invert(T_body_cam_believed), invert(world.T_world_body()), T_world_board
    )
    px_bel = robot.thermal["cam0"].intrinsics.project_from(T_cam_board_believed, det.object_points)
    err_bel = np.linalg.norm(det.pixels - px_bel, axis=1)
    assert float(np.median(err_bel)) > float(np.median(err_true))
    assert float(np.median(err_bel)) < 6.0  # a small, realistic error
    world.remove_board()


def test_true_flame_and_3d_scoring(robot: Robot) -> None:
    robot.arm.move_joints(mounts.capture_pose_q())
    assert robot.sim.truth.flame() is None
    light(robot)
    burn(robot, 1.0)
    truth = robot.sim.truth.flame()
    assert truth is not None
    assert 0.2 < truth.length_m < 0.6
    np.testing.assert_allclose(truth.center[0], 0.0, atol=0.01)  # starts at the nozzle
    assert truth.center[1, 2] > 0  # along +Z of {H}
    # not a circular arc: the curvature varies along the centre line
    c = truth.center
    t = np.diff(c, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    turn = np.arccos(np.clip(np.sum(t[1:] * t[:-1], axis=1), -1, 1))
    assert np.std(turn) > 0.2 * np.mean(turn)
    # not circular sections
    assert truth.radius_a is not None and truth.radius_b is not None
    mid = len(truth.radius) // 2
    assert truth.radius_a[mid] > 1.1 * truth.radius_b[mid]
    # scoring: the truth against itself is perfect, a straight tube is worse
    me = compare_fit(truth, truth.center, truth.radius, voxel_m=0.006)
    assert me["center_rms_m"] < 1e-9 and me["iou3d"] > 0.7
    line = np.column_stack([np.zeros(20), np.zeros(20), np.linspace(0, truth.length_m, 20)])
    other = compare_fit(truth, line, np.full(20, 0.02), voxel_m=0.006)
    assert other["iou3d"] < me["iou3d"] and other["center_rms_m"] > 0.005


def test_tube_inside_matches_the_spec() -> None:
    P = np.array([[0, 0, 0.05], [0.011, 0, 0.05], [0, 0, -0.001], [0, 0, 0.105], [0, 0, 0.111]])
    np.testing.assert_array_equal(
        tube_inside(P, [[0, 0, 0], [0, 0, 0.1]], [0.01, 0.01]), [1, 0, 0, 1, 0]
    )


def test_heat_deposition_leaves_a_hot_spot_that_cools(robot: Robot) -> None:
    world: SimWorld = robot.sim
    q = chain.ik_nozzle(robot.extrinsics, [0.55, 0.25, -0.32], [0.5, 0.0, -0.87])
    assert q is not None
    robot.arm.move_joints(q)
    assert not world.truth.hot_mask(15.0).any()
    light(robot)
    burn(robot, 3.0)
    robot.torch.close_gas()
    robot.clock.sleep(0.5)
    assert world.truth.flame() is None
    heat, origin, res = world.truth.heat_map()
    assert heat.max() > 40.0
    hot = world.truth.hot_mask(15.0)
    assert hot.sum() > 20
    # the hot spot is where the flame hit: ahead of the nozzle, below it
    rows, cols = np.nonzero(hot)
    spot = np.array([origin[0] + res * cols.mean(), origin[1] + res * rows.mean(), 0.0])
    nozzle = world.T_world_nozzle()[:3, 3]
    assert np.hypot(*(spot - nozzle)[:2]) < 0.35
    # a thermal image after flaming shows it (from the flaming pose, in whichever view sees it)
    seen = 0
    for cam in ("cam1", "cam0"):
        img = robot.thermal[cam].read().temp_K
        T_cam_world = invert(world.T_world_camera(cam))
        px = world.truth.intrinsics()[cam].project_from(T_cam_world, spot[None])[0]
        if not np.all(np.isfinite(px)):
            continue
        u, v = round(float(px[0])), round(float(px[1]))
        if not (2 <= u < 158 and 2 <= v < 118):
            continue
        seen += 1
        assert float(img[v - 2 : v + 3, u - 2 : u + 3].max()) > float(np.median(img)) + 15
    assert seen
    # and it cools slowly
    peak = float(heat.max())
    robot.clock.sleep(30.0)
    later = float(world.truth.heat_map()[0].max())
    assert 0.2 * peak < later < 0.8 * peak


def test_fault_thermal_dropout(robot: Robot) -> None:
    robot.sim.inject("thermal-dropout:cam1")
    robot.thermal["cam0"].read()
    t0 = robot.clock.now()
    with pytest.raises(HardwareError, match="cam1"):
        robot.thermal["cam1"].read(timeout_s=0.5)
    assert robot.clock.now() - t0 == pytest.approx(0.5, abs=0.05)
    robot.sim.clear()
    robot.thermal["cam1"].read()


def test_fault_flame_out_keeps_the_gas_open(robot: Robot) -> None:
    light(robot)
    robot.sim.inject("flame-out")
    burn(robot, 0.3)
    assert not robot.sim.truth.flame_lit
    assert robot.torch.gas_is_open() and robot.sim.truth.gas_open
    assert robot.sim.truth.unburnt_gas_s > 0.2
    robot.torch.set_igniter(True)
    burn(robot, 1.0)
    assert not robot.sim.truth.flame_lit  # will not relight while the fault lasts


def test_fault_relay_disconnect_fails_closed(robot: Robot) -> None:
    light(robot)
    robot.sim.inject("relay-disconnect")
    robot.clock.sleep(0.2)
    assert not robot.sim.truth.gas_open and not robot.sim.truth.flame_lit
    for call in (robot.torch.open_gas, robot.torch.close_gas, robot.torch.gas_is_open):
        with pytest.raises(HardwareError, match="disconnected"):
            call()
    robot.sim.clear("relay-disconnect")
    assert robot.torch.gas_is_open() is False


def test_fault_arm(robot: Robot) -> None:
    robot.arm.move_joints(mounts.capture_pose_q())
    q0 = robot.arm.joint_positions()
    robot.sim.inject("arm-fault")
    robot.clock.sleep(1.0)
    assert np.max(np.abs(robot.arm.joint_positions() - q0)) > 0.05  # sags off its pose
    with pytest.raises(HardwareError, match="arm"):
        robot.arm.move_joints(q0)


def test_fault_estop_and_lease(robot: Robot) -> None:
    assert not robot.base.health().estop_engaged and robot.base.health().lease_ok
    robot.sim.inject("lease-loss")
    assert robot.base.health().lease_ok is False
    with pytest.raises(HardwareError, match="lease"):
        robot.base.walk_to(Pose2D(0.5, 0.0, 0.0))
    robot.sim.clear("lease-loss")
    robot.sim.inject("estop")
    assert robot.base.health().estop_engaged
    with pytest.raises(HardwareError, match="E-stop"):
        robot.base.walk_to(Pose2D(0.5, 0.0, 0.0))


def test_fault_gust_and_person(robot: Robot) -> None:
    w0 = float(np.linalg.norm(robot.sim.truth.wind()))
    robot.sim.inject("gust")
    robot.clock.sleep(1.5)
    assert float(np.linalg.norm(robot.sim.truth.wind())) > w0 + 3.0
    before = int(
        np.sum(
            (robot.thermal["cam0"].read().temp_K > 303.0)
            & (robot.thermal["cam0"].read().temp_K < 314.0)
        )
    )
    robot.sim.inject("person")
    robot.clock.sleep(5.0)
    img = robot.thermal["cam0"].read().temp_K
    warm = int(np.sum((img > 303.0) & (img < 314.0)))
    assert warm > before + 300
    with pytest.raises(ValueError, match="unknown fault"):
        robot.sim.inject("meteor")
    assert "estop" in FAULTS


def test_base_walks_with_limits_and_drifts(robot: Robot, config: Config) -> None:
    t0 = robot.clock.now()
    robot.base.walk_to(Pose2D(2.0, 0.5, 0.4))
    dt = robot.clock.now() - t0
    assert dt >= np.hypot(2.0, 0.5) / config.base.max_speed_mps
    p = robot.base.pose()
    assert abs(p.x - 2.0) < 0.03 and abs(p.y - 0.5) < 0.03 and abs(p.yaw - 0.4) < 0.03
    true = robot.sim.truth.base_pose()
    drift = np.hypot(true.x - p.x, true.y - p.y)
    assert 1e-4 < drift < 0.15  # odometry drifts, a little
    assert not robot.base.health().moving
    # goals in the body frame
    robot.base.walk_to(Pose2D(0.3, 0.0, 0.0, "body"))
    p2 = robot.base.pose()
    assert np.hypot(p2.x - p.x, p2.y - p.y) == pytest.approx(0.3, abs=0.03)


def test_truth_accessors(robot: Robot) -> None:
    weeds = robot.sim.truth.weeds()
    assert len(weeds) == robot.sim.sim.n_weeds
    assert robot.sim.truth.crops()
    w = weeds[0]
    x0, y0, x1, y1 = w.bbox()
    assert x0 < w.x < x1 and y0 < w.y < y1
    np.testing.assert_allclose(robot.sim.truth.T_world_odom(), np.eye(4), atol=1e-12)
    pts = transform_points(robot.sim.truth.T_world_odom(), np.zeros((1, 3)))
    np.testing.assert_allclose(pts, 0.0)
    frame = robot.rgbd.read()
    assert frame.color_bgr.shape == (480, 640, 3) and frame.depth_m.shape == (480, 640)
    assert np.mean(frame.depth_m > 0) > 0.5


def test_the_simulator_imports_no_sdk() -> None:
    code = (
        "import sys, flamectl, flamectl.cli.main\n"
        "from flamectl.config import load_config\n"
        "from flamectl.hardware.registry import open_robot\n"
        "r = open_robot(load_config(), seed=1); r.thermal['cam0'].read(); r.close()\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('bosdyn', 'pyrealsense2', 'unitree_arm_interface', 'unitree_legged_sdk', 'unitree_sdk2py')]\n"
        "assert not bad, bad\n"
        "assert not any('unitree' in m.lower() for m in sys.modules), [m for m in sys.modules if 'unitree' in m.lower()]\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_fast_enough(robot: Robot) -> None:
    robot.arm.move_joints(mounts.capture_pose_q())
    light(robot)
    t0 = time.perf_counter()
    for _ in range(20):
        robot.thermal["cam0"].read()
        robot.thermal["cam1"].read()
    assert time.perf_counter() - t0 < 8.0  # ~0.1 s per burning pair on a slow machine
