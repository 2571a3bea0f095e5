"""Board specs, board files and detection on rendered images (printed and heated)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from calib_scenes import RGBD, THERMAL, random_view

from flamectl.calibration.boards import load_gray, parse_board_spec, to_gray8
from flamectl.errors import CalibrationError
from flamectl.geometry.board_render import render_gray, render_heated
from flamectl.geometry.transforms import matrix_from_rotvec

REPO = Path(__file__).resolve().parents[2]


def test_inline_specs() -> None:
    b = parse_board_spec("chessboard:9x6:0.025")
    assert (b.kind, b.cols, b.rows, b.size_m, b.n_points) == ("chessboard", 9, 6, 0.025, 54)
    assert b.object_points[10].tolist() == pytest.approx([0.025, 0.025, 0.0])
    c = parse_board_spec("circles:4x11:0.02")
    assert c.n_points == 44 and c.object_points[5].tolist() == pytest.approx([0.06, 0.02, 0.0])
    ch = parse_board_spec("charuco:7x5:0.04:0.03:DICT_5X5_100")
    assert ch.n_points == 24 and ch.dictionary == "DICT_5X5_100"
    assert parse_board_spec("CHESSBOARD:9x6:1.0").kind == "chessboard"


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("chessboard:9x6", "expected KIND"),
        ("chessboard:9by6:0.02", "expected KIND"),
        ("hexagons:9x6:0.02", "expected KIND"),
        ("chessboard:9x6:abc", "numbers"),
        ("chessboard:9x6:-0.02", "positive"),
        ("chessboard:1x6:0.02", "at least"),
        ("charuco:7x5:0.04", "SQUARE:MARKER"),
        ("charuco:7x5:0.04:0.05", "smaller than the square"),
        ("charuco:7x5:0.04:0.03:DICT_NOPE", "ArUco dictionary"),
        ("no-such-board", "not a board spec"),
    ],
)
def test_bad_specs_are_one_line_errors(spec: str, match: str) -> None:
    with pytest.raises(CalibrationError, match=match) as info:
        parse_board_spec(spec)
    assert "\n" not in str(info.value)


def test_repo_board_files_load() -> None:
    boards = sorted((REPO / "calib" / "boards").glob("*.yaml"))
    assert len(boards) >= 3
    for p in boards:
        b = parse_board_spec(str(p))
        assert b.n_points > 0
    noz = parse_board_spec("nozzle", REPO / "calib" / "boards")
    assert noz.T_board_nozzle is not None and noz.orientation_unique


def test_bad_board_file(tmp_path: Path) -> None:
    p = tmp_path / "b.yaml"
    p.write_text("spec: chessboard:5x4:0.01\nT_board_nozzle: [[1, 2], [3, 4]]\n")
    with pytest.raises(CalibrationError, match="T_board_nozzle"):
        parse_board_spec(str(p))
    p.write_text("kind: chessboard\n")
    with pytest.raises(CalibrationError, match="needs spec"):
        parse_board_spec(str(p))


@pytest.mark.parametrize(
    ("spec", "camera", "dist"),
    [
        ("chessboard:9x6:0.025", RGBD, (0.35, 0.6)),
        ("charuco:7x5:0.04:0.03", RGBD, (0.4, 0.7)),
        ("circles:4x11:0.02", THERMAL, (0.3, 0.45)),
        ("chessboard:7x4:0.03", THERMAL, (0.35, 0.5)),
    ],
)
def test_detection_matches_projection(spec: str, camera, dist) -> None:
    rng = np.random.default_rng(0)
    board = parse_board_spec(spec)
    for _ in range(3):
        T = random_view(rng, board, camera, dist, cone_deg=35, margin_px=7)
        if camera is THERMAL:
            img, thermal = to_gray8(
                np.round(render_heated(board, camera, T, rng=rng) / 0.01).astype(np.uint16)
            )
            assert thermal
        else:
            img = render_gray(board, camera, T, rng=rng)
        det = board.detect(img)
        assert det is not None, spec
        truth = camera.project_from(T, det.object_points)
        err = np.linalg.norm(truth - det.pixels, axis=1)
        assert err.max() < 0.5, (spec, err.max())


def test_chessboard_order_is_unique_under_180_deg_rotation() -> None:
    board = parse_board_spec("chessboard:7x4:0.03")
    rng = np.random.default_rng(1)
    T = random_view(rng, board, RGBD, (0.4, 0.5), cone_deg=10, roll_rad=0.1)
    ctr = board.object_points.mean(axis=0)
    flip = np.eye(4)
    flip[:3, 3] = ctr
    flip = flip @ matrix_from_rotvec([0, 0, np.pi]) @ np.linalg.inv(flip)
    for pose in (T, T @ flip):
        det = board.detect(render_gray(board, RGBD, pose, rng=rng))
        assert det is not None
        err = np.linalg.norm(RGBD.project_from(pose, det.object_points) - det.pixels, axis=1)
        assert err.max() < 0.5


def test_load_gray_errors(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="image not found"):
        load_gray(tmp_path / "missing.png")
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    with pytest.raises(CalibrationError, match="not a readable image"):
        load_gray(bad)
    empty = tmp_path / "empty.jpg"
    empty.write_bytes(b"")
    with pytest.raises(CalibrationError, match="not a readable image"):
        load_gray(empty)
    ok = tmp_path / "t.png"
    cv2.imwrite(str(ok), np.full((12, 16), 30000, np.uint16))
    img, thermal = load_gray(ok)
    assert thermal and img.shape == (12, 16) and img.dtype == np.uint8
