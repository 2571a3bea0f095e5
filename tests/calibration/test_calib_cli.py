"""`flamectl calibrate ...` end to end through the CLI (typer's runner, and one real process)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from calib_scenes import THERMAL, random_view
from typer.testing import CliRunner

from flamectl.calibration.boards import parse_board_spec
from flamectl.calibration.dataset import append_pose, create_dataset
from flamectl.cli.main import app
from flamectl.errors import CalibrationError
from flamectl.geometry.board_render import render_heated
from flamectl.geometry.transforms import (
    invert,
    matrix_from_rotvec,
    rotation_angle_deg,
    translation_error_m,
)
from flamectl.io.calibfile import CalibrationFile, load_calibration, save_calibration
from flamectl.io.thermal import write_thermal_png

REPO = Path(__file__).resolve().parents[2]
runner = CliRunner()


def test_intrinsics_cli_real_images(chessboard: Path, tmp_path: Path) -> None:
    out = tmp_path / "left.yaml"
    images = [str(p) for p in sorted(chessboard.glob("left*.jpg"))]
    r = runner.invoke(
        app,
        ["calibrate", "intrinsics", *images, "--board", "chessboard:9x6:1.0", "--out", str(out)],
    )
    assert r.exit_code == 0, r.output
    assert "14 of 14 used" in r.output and "RMS reprojection error: 0.124 px" in r.output
    cal = load_calibration(out)
    assert cal.camera is not None and abs(cal.camera.fx - 516.2) / 516.2 < 0.003


def test_bad_board_spec_is_one_line_exit_2(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "flamectl",
            "calibrate",
            "intrinsics",
            "x.png",
            "--board",
            "chessboard:9x6",
            "--out",
            str(tmp_path / "o.yaml"),
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=60,
    )
    assert proc.returncode == CalibrationError.exit_code  # 7 (2 is usage)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: board 'chessboard:9x6'")


def test_cli_errors_are_flamectl_errors(tmp_path: Path) -> None:
    r = runner.invoke(
        app,
        [
            "calibrate",
            "intrinsics",
            str(tmp_path / "none.png"),
            "--board",
            "circles:4x11:0.02",
            "--out",
            str(tmp_path / "o.yaml"),
        ],
    )
    assert isinstance(r.exception, CalibrationError) and "image not found" in str(r.exception)
    r = runner.invoke(app, ["calibrate", "hand-eye", str(tmp_path)])
    assert isinstance(r.exception, CalibrationError) and "not a hand-eye dataset" in str(
        r.exception
    )


def test_nozzle_cli_merges_into_intrinsics_file(tmp_path: Path) -> None:
    board = parse_board_spec(str(REPO / "calib" / "boards" / "nozzle.yaml"))
    assert board.T_board_nozzle is not None
    intr = tmp_path / "cam1.yaml"
    T_ee_cam = matrix_from_rotvec([0.1, 0.2, 0.3], [0.03, 0, 0.06])
    save_calibration(
        intr, CalibrationFile(THERMAL, 0.1, {"T_ee_cam": T_ee_cam}, {"method": "test"})
    )
    T_cam_board = random_view(
        np.random.default_rng(0), board, THERMAL, (0.15, 0.18), cone_deg=25, margin_px=8
    )
    rng = np.random.default_rng(1)
    images = []
    for i in range(4):
        p = tmp_path / f"n{i}.png"
        write_thermal_png(p, render_heated(board, THERMAL, T_cam_board, rng=rng))
        images.append(str(p))
    r = runner.invoke(
        app,
        [
            "calibrate",
            "nozzle",
            *images,
            "--camera",
            "cam1",
            "--board",
            str(REPO / "calib/boards/nozzle.yaml"),
            "--intrinsics",
            str(intr),
        ],
    )
    assert r.exit_code == 0, r.output
    assert "spread over images" in r.output
    cal = load_calibration(intr)
    truth = T_cam_board @ board.T_board_nozzle
    assert translation_error_m(cal.transform("T_cam_nozzle"), truth) < 0.002
    assert np.allclose(cal.transform("T_ee_cam"), T_ee_cam)  # kept
    assert cal.provenance["previous"][0]["method"] == "test"


def _write_dataset(root: Path, n: int, seed: int) -> tuple[np.ndarray, list]:
    """An eye-in-hand dataset of rendered heated circle-grid images and noisy FK."""
    board = parse_board_spec("circles:4x11:0.02")
    rng = np.random.default_rng(seed)
    X = matrix_from_rotvec([0.1, -1.4, 0.2], [0.03, 0.0, 0.06])  # T_ee_cam
    Y = matrix_from_rotvec([np.pi, 0.1, 0], [0.45, -0.1, -0.1])  # T_arm_board
    create_dataset(
        root,
        camera_name="cam1",
        mode="eye-in-hand",
        board=board,
        intrinsics=THERMAL,
        planned=n,
        seed=seed,
    )
    for i in range(n):
        C = random_view(rng, board, THERMAL, (0.25, 0.4), cone_deg=40, margin_px=7)
        G = (
            Y
            @ invert(C)
            @ invert(X)
            @ matrix_from_rotvec(np.radians(rng.normal(0, 0.1, 3)), rng.normal(0, 0.001, 3))
        )
        append_pose(root, i, render_heated(board, THERMAL, C, rng=rng), G)
    return X, Y


def test_hand_eye_cli_on_rendered_dataset(tmp_path: Path) -> None:
    ds = tmp_path / "ds"
    X, _ = _write_dataset(ds, 15, 0)
    with (ds / "poses.jsonl").open("a") as fh:
        fh.write('{"id": "000099", "index": 99, "ima')  # a crash mid-line
    out = tmp_path / "cam1.yaml"
    r = runner.invoke(
        app, ["calibrate", "hand-eye", str(ds), "--mode", "eye-in-hand", "--out", str(out)]
    )
    assert r.exit_code == 0, r.output
    for name in ("tsai", "park", "horaud", "andreff", "daniilidis", "rwhe-shah", "rwhe-li"):
        assert name in r.output
    assert "best" in r.output
    cal = load_calibration(out)
    T = cal.transform("T_ee_cam")
    assert rotation_angle_deg(T, X) < 0.6 and translation_error_m(T, X) < 0.005
    assert cal.camera is not None and cal.provenance["mode"] == "eye-in-hand"
    assert len(cal.provenance["per_pose"]) == 15


def test_hand_eye_cli_refuses_degenerate_dataset(tmp_path: Path) -> None:
    board = parse_board_spec("circles:4x11:0.02")
    ds = tmp_path / "ds"
    create_dataset(
        ds,
        camera_name="cam1",
        mode="eye-in-hand",
        board=board,
        intrinsics=THERMAL,
        planned=8,
        seed=0,
    )
    X = matrix_from_rotvec([0.1, -1.4, 0.2], [0.03, 0.0, 0.06])
    C0 = random_view(
        np.random.default_rng(0),
        board,
        THERMAL,
        (0.45, 0.5),
        cone_deg=5,
        roll_rad=0.0,
        margin_px=12,
    )
    Y = matrix_from_rotvec([np.pi, 0, 0], [0.45, -0.1, -0.1])
    for i in range(8):
        C = matrix_from_rotvec([0, 0, 0.06 * (i - 4)]) @ C0  # rolling about the optical axis only
        G = Y @ invert(C) @ invert(X)
        append_pose(ds, i, render_heated(board, THERMAL, C, rng=np.random.default_rng(i)), G)
    r = runner.invoke(app, ["calibrate", "hand-eye", str(ds)])
    assert isinstance(r.exception, CalibrationError)
    assert "all rotations are about one axis" in str(r.exception)


@pytest.mark.parametrize("cmd", [["intrinsics"], ["nozzle"], ["collect"], ["hand-eye"]])
def test_help(cmd: list[str]) -> None:
    r = runner.invoke(app, ["calibrate", *cmd, "--help"])
    assert r.exit_code == 0
