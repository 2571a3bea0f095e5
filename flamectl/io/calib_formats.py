"""Camera intrinsics to and from the calibration files of other tools (pure: text in, text out).

- ``ros``: the ``camera_info`` YAML of ROS's ``camera_calibration_parsers`` (what
  ``camera_calibration`` writes and camera drivers load: ``image_width``, ``camera_matrix``,
  ``distortion_model``, ``distortion_coefficients``, ``rectification_matrix``, ``projection_matrix``).
- ``opencv``: OpenCV ``FileStorage`` YAML (``%YAML:1.0``, ``!!opencv-matrix``) written and read by
  ``cv2.FileStorage`` itself, with the key names of OpenCV's ``samples/cpp/calibration.cpp``
  (``image_width``, ``image_height``, ``camera_matrix``, ``distortion_coefficients``).
- ``kalibr``: Kalibr's ``camchain.yaml`` (``cam0: {camera_model: pinhole, intrinsics: [fu, fv,
  pu, pv], distortion_model: radtan, distortion_coeffs: [k1, k2, r1, r2], resolution: [w, h]}``).

Every problem is one :class:`CalibrationError` line naming the file and the field.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import yaml

from flamectl.errors import CalibrationError, GeometryError
from flamectl.geometry.camera import PinholeCamera
from flamectl.io.yamlfile import safe_load as strict_load  # no anchors, aliases, duplicates

FORMATS = ("ros", "opencv", "kalibr")

# camera_info distortion models (sensor_msgs/distortion_models.h) by OpenCV coefficient count
_ROS_MODELS = {5: "plumb_bob", 8: "rational_polynomial"}


def _camera(K: Any, dist: Any, width: Any, height: Any, name: str, where: str) -> PinholeCamera:
    try:
        w, h = int(width), int(height)
        if w != width or h != height:
            raise ValueError
    except (TypeError, ValueError) as err:
        msg = f"{where}: image width/height: expected integers, got {width!r} and {height!r}"
        raise CalibrationError(msg) from err
    try:
        return PinholeCamera(
            np.asarray(K, dtype=np.float64), np.asarray(dist, dtype=np.float64), w, h, name
        )
    except (GeometryError, TypeError, ValueError) as err:
        msg = f"{where}: {err}"
        raise CalibrationError(msg) from err


def _matrix(block: Any, rows: int, cols: int, where: str) -> np.ndarray:
    """A ``{rows, cols, data}`` matrix of a camera_info YAML."""
    if not isinstance(block, dict) or "data" not in block:
        msg = f"{where}: expected a mapping with rows, cols, data"
        raise CalibrationError(msg)
    try:
        data = np.asarray(block["data"], dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as err:
        msg = f"{where}.data: expected a list of numbers"
        raise CalibrationError(msg) from err
    if rows * cols and data.size != rows * cols:
        msg = f"{where}.data: expected {rows * cols} numbers, got {data.size}"
        raise CalibrationError(msg)
    return data.reshape(rows, cols) if rows * cols else data


# --- ROS camera_info ---------------------------------------------------------------------------


def to_ros(camera: PinholeCamera) -> str:
    """camera_info YAML (monocular: R = I, P = [K | 0])."""
    dist = [float(v) for v in camera.dist]
    if len(dist) == 4:
        dist.append(0.0)
    if len(dist) not in _ROS_MODELS and dist:
        msg = (
            f"{camera.name}: {len(dist)} distortion coefficients have no camera_info model (5 or 8)"
        )
        raise CalibrationError(msg)
    P = np.zeros((3, 4))
    P[:, :3] = camera.K
    data = {
        "image_width": camera.width,
        "image_height": camera.height,
        "camera_name": camera.name,
        "camera_matrix": {"rows": 3, "cols": 3, "data": [float(v) for v in camera.K.ravel()]},
        "distortion_model": _ROS_MODELS.get(len(dist), "plumb_bob"),
        "distortion_coefficients": {"rows": 1, "cols": len(dist), "data": dist},
        "rectification_matrix": {"rows": 3, "cols": 3, "data": np.eye(3).ravel().tolist()},
        "projection_matrix": {"rows": 3, "cols": 4, "data": P.ravel().tolist()},
    }
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


def from_ros(data: dict[str, Any], where: str, name: str = "camera") -> PinholeCamera:
    for key in ("image_width", "image_height", "camera_matrix"):
        if key not in data:
            msg = f"{where}: {key}: missing"
            raise CalibrationError(msg)
    model = data.get("distortion_model", "plumb_bob")
    if model not in ("plumb_bob", "rational_polynomial"):
        msg = f"{where}: distortion_model: {model!r} is not supported (plumb_bob, rational_polynomial)"
        raise CalibrationError(msg)
    K = _matrix(data["camera_matrix"], 3, 3, f"{where}: camera_matrix")
    dist_block = data.get("distortion_coefficients") or {"data": []}
    dist = _matrix(dist_block, 0, 0, f"{where}: distortion_coefficients")
    return _camera(
        K,
        dist,
        data["image_width"],
        data["image_height"],
        str(data.get("camera_name") or name),
        where,
    )


# --- OpenCV FileStorage ------------------------------------------------------------------------


def to_opencv(camera: PinholeCamera) -> str:
    fs = cv2.FileStorage(
        "calib.yaml",
        cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | cv2.FILE_STORAGE_FORMAT_YAML,
    )
    fs.write("image_width", camera.width)
    fs.write("image_height", camera.height)
    fs.write("camera_matrix", camera.K)
    fs.write("distortion_coefficients", camera.dist.reshape(-1, 1))
    return str(fs.releaseAndGetString())


def from_opencv(text: str, where: str, name: str = "camera") -> PinholeCamera:
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except cv2.error as err:
        first = str(err).strip().splitlines()[-1] if str(err).strip() else "parse error"
        msg = f"{where}: not a readable OpenCV FileStorage file ({first})"
        raise CalibrationError(msg) from err
    try:

        def node(*keys: str) -> Any:
            for k in keys:
                n = fs.getNode(k)
                if not n.empty():
                    return n
            msg = f"{where}: {keys[0]}: missing"
            raise CalibrationError(msg)

        K = node("camera_matrix", "cameraMatrix", "K").mat()
        dn = fs.getNode("distortion_coefficients")
        for k in ("distCoeffs", "dist_coeffs", "D"):
            if dn.empty():
                dn = fs.getNode(k)
        dist = np.zeros(0) if dn.empty() else dn.mat()
        w = node("image_width").real()
        h = node("image_height").real()
    finally:
        fs.release()
    if K is None:
        msg = f"{where}: camera_matrix: expected a 3x3 !!opencv-matrix"
        raise CalibrationError(msg)
    if dist is None:
        msg = f"{where}: distortion_coefficients: expected an !!opencv-matrix"
        raise CalibrationError(msg)
    return _camera(K, np.asarray(dist).reshape(-1), w, h, name, where)


# --- Kalibr camchain ---------------------------------------------------------------------------


def to_kalibr(camera: PinholeCamera, cam_key: str = "cam0", rostopic: str | None = None) -> str:
    """A one-camera camchain (pinhole-radtan). Kalibr has no skew and no k3: both must be zero."""
    K, dist = camera.K, camera.dist
    if abs(K[0, 1]) > 0:
        msg = f"{camera.name}: K has a skew term, which Kalibr's pinhole model cannot hold"
        raise CalibrationError(msg)
    if dist.size not in (0, 4, 5) or np.any(dist[4:] != 0):
        msg = f"{camera.name}: Kalibr's radtan model holds k1 k2 p1 p2 only; this camera has {dist.size} coefficients with non-zero higher terms"
        raise CalibrationError(msg)
    d4 = [float(v) for v in dist[:4]] if dist.size else [0.0, 0.0, 0.0, 0.0]
    block: dict[str, Any] = {
        "camera_model": "pinhole",
        "intrinsics": [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])],
        "distortion_model": "radtan",
        "distortion_coeffs": d4,
        "resolution": [camera.width, camera.height],
        "rostopic": rostopic or f"/{camera.name}/image_raw",
    }
    return yaml.safe_dump({cam_key: block}, sort_keys=False, default_flow_style=None)


def from_kalibr(
    data: dict[str, Any], where: str, cam_key: str | None = None, name: str | None = None
) -> PinholeCamera:
    cams = [k for k, v in data.items() if isinstance(v, dict) and "intrinsics" in v]
    if cam_key is None:
        if len(cams) != 1 and "cam0" not in cams:
            msg = f"{where}: several cameras ({', '.join(cams)}); name one with --camera"
            raise CalibrationError(msg)
        cam_key = "cam0" if "cam0" in cams else cams[0]
    if cam_key not in cams:
        msg = f"{where}: {cam_key}: no such camera (has {', '.join(cams) or 'none'})"
        raise CalibrationError(msg)
    b = data[cam_key]
    here = f"{where}: {cam_key}"
    if b.get("camera_model", "pinhole") != "pinhole":
        msg = f"{here}.camera_model: {b.get('camera_model')!r} is not supported (pinhole)"
        raise CalibrationError(msg)
    if b.get("distortion_model", "radtan") not in ("radtan", "none"):
        msg = f"{here}.distortion_model: {b.get('distortion_model')!r} is not supported (radtan)"
        raise CalibrationError(msg)
    try:
        fu, fv, pu, pv = (float(v) for v in b["intrinsics"])
        w, h = b["resolution"]
        d = [float(v) for v in b.get("distortion_coeffs") or [0.0, 0.0, 0.0, 0.0]]
    except KeyError as err:
        msg = f"{here}.{err.args[0]}: missing"
        raise CalibrationError(msg) from err
    except (TypeError, ValueError) as err:
        msg = f"{here}: intrinsics must be 4 numbers, resolution [width, height], distortion_coeffs 4 numbers"
        raise CalibrationError(msg) from err
    if len(d) != 4:
        msg = f"{here}.distortion_coeffs: expected 4 numbers (k1 k2 r1 r2), got {len(d)}"
        raise CalibrationError(msg)
    K = np.array([[fu, 0.0, pu], [0.0, fv, pv], [0.0, 0.0, 1.0]])
    # k3 = 0 appended: flamectl's (and OpenCV's) five-coefficient plumb-bob model
    return _camera(K, [*d, 0.0], w, h, name or cam_key, here)


# --- dispatch ----------------------------------------------------------------------------------


def export_text(camera: PinholeCamera, fmt: str) -> str:
    if fmt == "ros":
        return to_ros(camera)
    if fmt == "opencv":
        return to_opencv(camera)
    if fmt == "kalibr":
        return to_kalibr(camera)
    msg = f"--to: expected one of {', '.join(FORMATS)}, got {fmt!r}"
    raise CalibrationError(msg)


def detect_format(text: str) -> str:
    """Which of :data:`FORMATS` a file's text is (OpenCV's by its ``%YAML:1.0`` header)."""
    if text.lstrip().startswith("%YAML:") or "!!opencv-matrix" in text:
        return "opencv"
    try:
        data = strict_load(text)
    except yaml.YAMLError:
        return "unknown"
    if isinstance(data, dict):
        if "camera_matrix" in data and "image_width" in data:
            return "ros"
        if any(isinstance(v, dict) and "intrinsics" in v for v in data.values()):
            return "kalibr"
    return "unknown"


def import_text(
    text: str, where: str, fmt: str | None = None, camera: str | None = None
) -> tuple[str, PinholeCamera]:
    """Parse a calibration file's text; returns (format, camera)."""
    fmt = fmt or detect_format(text)
    if fmt == "opencv":
        return fmt, from_opencv(text, where, camera or "camera")
    if fmt in ("ros", "kalibr"):
        try:
            data = strict_load(text)
        except yaml.YAMLError as err:
            msg = f"{where}: not valid YAML ({str(err).splitlines()[0]})"
            raise CalibrationError(msg) from err
        if not isinstance(data, dict):
            msg = f"{where}: expected a mapping at the top level"
            raise CalibrationError(msg)
        if fmt == "ros":
            return fmt, from_ros(data, where, camera or "camera")
        return fmt, from_kalibr(data, where, camera)
    msg = f"{where}: not a ROS camera_info, OpenCV FileStorage or Kalibr camchain file"
    raise CalibrationError(msg)
