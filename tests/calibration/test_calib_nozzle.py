"""Camera-to-nozzle extrinsics from rendered images of the nozzle board (known T_cam_nozzle)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from calib_scenes import RGBD, THERMAL

from flamectl.calibration.boards import parse_board_spec
from flamectl.calibration.nozzle import nozzle_from_images
from flamectl.errors import CalibrationError
from flamectl.geometry.board_render import render_gray, render_heated
from flamectl.geometry.transforms import (
    invert,
    look_at,
    matrix_from_rotvec,
    rotation_angle_deg,
    translation_error_m,
)
from flamectl.io.thermal import write_thermal_png

REPO = Path(__file__).resolve().parents[2]
NOZZLE_BOARD = REPO / "calib" / "boards" / "nozzle.yaml"


def _cam_board(distance: float) -> np.ndarray:
    board = parse_board_spec(str(NOZZLE_BOARD))
    ctr = board.object_points.mean(axis=0)
    eye = ctr + distance * np.array([np.sin(0.35), 0.12, -np.cos(0.35)])
    T_board_cam = look_at(eye, ctr, up=(0, -1, 0)) @ matrix_from_rotvec([0, 0, 0.2])
    return invert(T_board_cam)


@pytest.mark.parametrize(("camera", "distance"), [(THERMAL, 0.16), (RGBD, 0.25)])
def test_nozzle_extrinsics_accuracy(tmp_path: Path, camera, distance: float) -> None:
    board = parse_board_spec(str(NOZZLE_BOARD))
    assert board.T_board_nozzle is not None
    T_cam_board = _cam_board(distance)
    truth = T_cam_board @ board.T_board_nozzle
    rng = np.random.default_rng(0)
    paths = []
    for i in range(6):
        p = tmp_path / f"noz{i}.png"
        if camera is THERMAL:
            write_thermal_png(p, render_heated(board, camera, T_cam_board, noise_K=0.1, rng=rng))
        else:
            import cv2

            cv2.imwrite(str(p), render_gray(board, camera, T_cam_board, noise=3.0, rng=rng))
        paths.append(p)
    # one image taken while the board was knocked on its mount
    bumped = T_cam_board @ matrix_from_rotvec([0.0, 0.08, 0.03], [0.01, 0.0, 0.0])
    p = tmp_path / "bumped.png"
    write_thermal_png(
        p, render_heated(board, camera, bumped, rng=rng)
    ) if camera is THERMAL else __import__("cv2").imwrite(
        str(p), render_gray(board, camera, bumped, rng=rng)
    )
    paths.append(p)
    res = nozzle_from_images(camera, board, paths)
    rot = rotation_angle_deg(res.T_cam_nozzle, truth)
    mm = translation_error_m(res.T_cam_nozzle, truth) * 1e3
    print(
        f"{camera.name}: {mm:.2f} mm, {rot:.3f} deg; spread {res.spread_mm:.2f} mm {res.spread_deg:.3f} deg"
    )
    assert mm < 2.0
    assert rot < 0.3
    assert [v.used for v in res.views] == [True] * 6 + [False]
    assert res.views[-1].reason.startswith("outlier")


def test_board_without_nozzle_transform() -> None:
    with pytest.raises(CalibrationError, match="has no T_board_nozzle"):
        nozzle_from_images(THERMAL, parse_board_spec("chessboard:5x4:0.012"), [Path("x.png")])


def test_symmetric_board_refused(tmp_path: Path) -> None:
    p = tmp_path / "sym.yaml"
    p.write_text(
        "spec: chessboard:6x4:0.012\nT_board_nozzle: [[1,0,0,0],[0,1,0,0],[0,0,1,0.05],[0,0,0,1]]\n"
    )
    with pytest.raises(CalibrationError, match="180-degree symmetric"):
        nozzle_from_images(THERMAL, parse_board_spec(str(p)), [Path("x.png")])


def test_board_not_found_and_wrong_size(tmp_path: Path) -> None:
    board = parse_board_spec(str(NOZZLE_BOARD))
    blank = tmp_path / "blank.png"
    write_thermal_png(blank, np.full((120, 160), 293.0, np.float32))
    with pytest.raises(CalibrationError, match="not found in any of the 1 images"):
        nozzle_from_images(THERMAL, board, [blank])
    with pytest.raises(CalibrationError, match="camera rgbd is 640x480"):
        nozzle_from_images(RGBD, board, [blank])
    with pytest.raises(CalibrationError, match="image not found"):
        nozzle_from_images(THERMAL, board, [tmp_path / "missing.png"])
