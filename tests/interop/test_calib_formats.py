"""Calibration files of ROS, OpenCV and Kalibr: round trips through the CLI, and a file OpenCV wrote."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from flamectl.cli.main import app
from flamectl.errors import CalibrationError
from flamectl.geometry.camera import PinholeCamera
from flamectl.io.calib_formats import import_text, to_kalibr
from flamectl.io.calibfile import CalibrationFile, load_calibration, save_calibration

# flame-sample's cam1, digits as a calibration leaves them
K = np.array([[148.52974812345, 0.0, 79.646546123], [0.0, 149.617580987, 59.55898901], [0, 0, 1.0]])
DIST = np.array([-0.11984238123, 0.031869301, -0.00064577123, 0.00021766456, 0.0])


def _calib(tmp_path: Path) -> Path:
    path = tmp_path / "cam1.yaml"
    T = np.eye(4)
    T[:3, 3] = [0.01, 0.02, 0.03]
    save_calibration(
        path, CalibrationFile(PinholeCamera(K, DIST, 160, 120, "cam1"), 0.2, {"T_cam_nozzle": T})
    )
    return path


@pytest.mark.parametrize("fmt", ["ros", "opencv", "kalibr"])
def test_round_trip_through_cli(tmp_path: Path, fmt: str) -> None:
    src = _calib(tmp_path)
    exported = tmp_path / f"out-{fmt}.yaml"
    run = CliRunner().invoke(
        app, ["calibrate", "export", str(src), "--to", fmt, "--out", str(exported)]
    )
    assert run.exit_code == 0, run.output
    back = tmp_path / f"back-{fmt}.yaml"
    run = CliRunner().invoke(app, ["calibrate", "import", str(exported), "--out", str(back)])
    assert run.exit_code == 0, run.output
    cam = load_calibration(back).camera
    assert cam is not None and (cam.width, cam.height) == (160, 120)
    np.testing.assert_allclose(cam.K, K, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cam.dist, DIST, rtol=0, atol=1e-9)


def test_import_keeps_existing_extrinsics(tmp_path: Path) -> None:
    src = _calib(tmp_path)
    exported = tmp_path / "ros.yaml"
    CliRunner().invoke(
        app, ["calibrate", "export", str(src), "--to", "ros", "--out", str(exported)]
    )
    run = CliRunner().invoke(app, ["calibrate", "import", str(exported), "--out", str(src)])
    assert run.exit_code == 0, run.output
    assert "T_cam_nozzle" in load_calibration(src).extrinsics


def test_import_file_written_by_opencv(tmp_path: Path) -> None:
    """Written the way OpenCV's samples/cpp/calibration.cpp saves its result, by cv2 itself."""
    path = tmp_path / "out_camera_data.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("calibration_time", "Wed Dec 16 17:00:00 2026")
    fs.write("image_width", 160)
    fs.write("image_height", 120)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", DIST.reshape(5, 1))
    fs.write("avg_reprojection_error", 0.21)
    fs.release()
    assert "!!opencv-matrix" in path.read_text()  # OpenCV 4.x writes %YAML 1.2, 3.x %YAML:1.0
    out = tmp_path / "cam.yaml"
    run = CliRunner().invoke(app, ["calibrate", "import", str(path), "--out", str(out)])
    assert run.exit_code == 0, run.output
    cam = load_calibration(out).camera
    assert cam is not None
    np.testing.assert_allclose(cam.K, K, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cam.dist, DIST, rtol=0, atol=1e-9)


def test_ros_file_as_ros_writes_it() -> None:
    """The camera_info layout of camera_calibration_parsers (parse_yml.cpp)."""
    text = """image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [500.1, 0, 320.5, 0, 501.2, 240.5, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.1, 0.01, 0.001, -0.002, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [500.1, 0, 320.5, 0, 0, 501.2, 240.5, 0, 0, 0, 1, 0]
"""
    fmt, cam = import_text(text, "x.yaml")
    assert fmt == "ros" and cam.name == "narrow_stereo" and cam.width == 640
    np.testing.assert_allclose(cam.dist, [-0.1, 0.01, 0.001, -0.002, 0])


def test_kalibr_refuses_what_radtan_cannot_hold() -> None:
    cam = PinholeCamera(K, [*DIST[:4], 0.01], 160, 120, "c")
    with pytest.raises(CalibrationError, match="radtan"):
        to_kalibr(cam)


@pytest.mark.parametrize(
    ("text", "where"),
    [
        (
            "image_width: 10\nimage_height: 10\ncamera_matrix: {rows: 3, cols: 3, data: [1, 2]}\n",
            "camera_matrix.data",
        ),
        (
            "cam0: {camera_model: omni, intrinsics: [1, 1, 1, 1], resolution: [2, 2]}\n",
            "camera_model",
        ),
        ("%YAML:1.0\n---\nimage_width: 160\n", "camera_matrix"),
        ("just: text\n", "not a ROS camera_info"),
    ],
)
def test_bad_files_are_one_line_errors(tmp_path: Path, text: str, where: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    run = CliRunner().invoke(
        app, ["calibrate", "import", str(path), "--out", str(tmp_path / "o.yaml")]
    )
    assert (
        isinstance(run.exception, CalibrationError)
        and run.exception.exit_code == CalibrationError.exit_code
    )
    assert where in str(run.exception) and "\n" not in str(run.exception)
