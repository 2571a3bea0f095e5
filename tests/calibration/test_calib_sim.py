"""Acceptance in the simulator (known ground truth): heated-board intrinsics at 160x120 through the
CLI, and ``calibrate collect`` + ``calibrate hand-eye`` with the issue's noise levels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from calib_scenes import random_view
from typer.testing import CliRunner

from flamectl.calibration.boards import Detection, parse_board_spec
from flamectl.calibration.collect import collect_dataset
from flamectl.calibration.dataset import HandEyeDataset, dataset_samples
from flamectl.calibration.handeye import HandEyeSample, calibrate_hand_eye
from flamectl.calibration.pose import board_pose
from flamectl.cli.main import app
from flamectl.config import load_config
from flamectl.geometry.transforms import matrix_from_rotvec, rotation_angle_deg, translation_error_m
from flamectl.hardware.registry import open_robot
from flamectl.io.calibfile import load_calibration
from flamectl.io.thermal import write_thermal_png

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "configs" / "default.yaml"


@pytest.fixture(scope="module")
def config():
    return load_config(CONFIG)


def test_sim_heated_board_intrinsics_cli(config, tmp_path: Path) -> None:
    """The sim's body thermal camera renders a heated circle grid; `calibrate intrinsics` at 160x120."""
    board = parse_board_spec("circles:4x11:0.02")
    rng = np.random.default_rng(0)
    with open_robot(config, seed=0) as robot:
        world = robot.sim
        cam = robot.thermal["cam0"]
        true_K = world.truth.intrinsics()["cam0"].K
        T_world_cam0 = world.truth.T_world_camera("cam0")
        paths = []
        for i in range(14):
            T_cam_board = random_view(
                rng, board, cam.intrinsics, (0.22, 0.4), cone_deg=40, aim_m=0.06, margin_px=8
            )
            bid = world.place_board(board, T_world_cam0 @ T_cam_board, parent="world")
            frame = cam.read(2.0)
            world.remove_board(bid)
            p = tmp_path / f"cam0_{i:02d}.png"
            write_thermal_png(p, frame.temp_K)
            paths.append(str(p))
    out = tmp_path / "cam0.yaml"
    r = CliRunner().invoke(
        app,
        [
            "calibrate",
            "intrinsics",
            *paths,
            "--board",
            "circles:4x11:0.02",
            "--out",
            str(out),
            "--name",
            "cam0",
        ],
    )
    assert r.exit_code == 0, r.output
    cal = load_calibration(out)
    assert cal.camera is not None and (cal.camera.width, cal.camera.height) == (160, 120)
    fx_err = abs(cal.camera.fx - true_K[0, 0]) / true_K[0, 0]
    fy_err = abs(cal.camera.fy - true_K[1, 1]) / true_K[1, 1]
    print(
        f"sim cam0 intrinsics: RMS {cal.rms_px:.3f} px, fx err {100 * fx_err:.2f} %, fy err {100 * fy_err:.2f} %"
    )
    assert cal.rms_px is not None and cal.rms_px < 0.3
    assert fx_err < 0.01 and fy_err < 0.01


@pytest.mark.slow
def test_sim_collect_and_hand_eye_rgbd(config, tmp_path: Path) -> None:
    """15 planned poses in the sim, then 0.3 px pixel noise and 1 mm / 0.1 deg FK noise added:
    rotation error < 0.3 deg and translation error < 3 mm against the sim's true mount."""
    out = tmp_path / "ds"
    board = parse_board_spec("chessboard:9x6:0.025")
    with open_robot(config, seed=0) as robot:
        res = collect_dataset(config, "rgbd", board, out, 15, seed=0, robot=robot)
        truth = robot.sim.truth.extrinsics()["T_ee_rgbd"]
    assert res.recorded == 15 and not res.warnings
    ds = HandEyeDataset.open(out)
    assert ds.intrinsics is not None
    samples, skipped = dataset_samples(ds, ds.intrinsics)
    assert not skipped and len(samples) == 15
    rng = np.random.default_rng(1)
    noisy = []
    for s in samples:
        assert s.detection is not None
        px = s.detection.pixels + rng.normal(0, 0.3, s.detection.pixels.shape)
        det = Detection(px, s.detection.object_points, s.detection.method)
        C, _ = board_pose(ds.intrinsics, det)
        G = s.T_arm_ee @ matrix_from_rotvec(
            np.radians(rng.normal(0, 0.1, 3)), rng.normal(0, 0.001, 3)
        )
        noisy.append(HandEyeSample(s.name, G, C, det))
    he = calibrate_hand_eye(noisy, ds.intrinsics, ds.mode)
    assert he.best.X is not None
    rot = rotation_angle_deg(he.best.X, truth)
    mm = translation_error_m(he.best.X, truth) * 1e3
    print(
        f"sim hand-eye rgbd (noisy): {he.best.name} {rot:.3f} deg {mm:.2f} mm; spread {he.diversity.axis_spread_deg}"
    )
    assert rot < 0.3 and mm < 3.0
