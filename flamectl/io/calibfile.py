"""Camera blocks and calibration files (``calib/*.yaml``).

A camera block is the capture spec's (``model``, ``width``, ``height``, ``K``, ``dist``). A calibration
file is a camera block (may be absent for a pure extrinsics file) plus ``rms_px``, optional
``extrinsics`` (named 4×4 transforms such as ``T_ee_cam`` or ``T_cam_nozzle``, metres) and
``provenance`` (date, inputs, method, residuals).
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from flamectl.errors import CalibrationError, GeometryError
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import check_transform
from flamectl.io.atomic import atomic_write_text, to_jsonable
from flamectl.io.yamlfile import read_yaml_mapping, short_repr

SUPPORTED_MODELS = ("pinhole",)


def _finite_number(x: Any) -> bool:
    """A finite int/float (not a bool; huge ints that overflow a float are not finite)."""
    if not isinstance(x, int | float) or isinstance(x, bool):
        return False
    try:
        return bool(np.isfinite(float(x)))
    except OverflowError:
        return False


def parse_camera_block(block: Any, where: str, name: str = "camera") -> PinholeCamera:
    """Validate a camera block (a mapping) and build the camera.

    ``where`` names the place for error messages, e.g. ``"session.yaml: cameras.cam0"``.
    Raises :class:`CalibrationError` naming the field.
    """
    if not isinstance(block, dict):
        msg = f"{where}: expected a mapping with model, width, height, K, dist"
        raise CalibrationError(msg)
    for key in ("width", "height", "K"):
        if key not in block:
            msg = f"{where}.{key}: missing"
            raise CalibrationError(msg)
    model = block.get("model", "pinhole")
    if model not in SUPPORTED_MODELS:
        msg = f"{where}.model: expected one of {SUPPORTED_MODELS}, got {short_repr(model)}"
        raise CalibrationError(msg)
    try:
        K = np.asarray(block["K"], dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as err:
        msg = f"{where}.K: expected a 3x3 matrix of numbers"
        raise CalibrationError(msg) from err
    try:
        dist = np.asarray(block.get("dist", []) or [], dtype=np.float64).reshape(-1)
    except (TypeError, ValueError, OverflowError) as err:
        msg = f"{where}.dist: expected a list of numbers"
        raise CalibrationError(msg) from err
    w, h = block["width"], block["height"]
    if (
        not isinstance(w, int)
        or not isinstance(h, int)
        or isinstance(w, bool)
        or isinstance(h, bool)
    ):
        msg = f"{where}.width/height: expected integers, got {short_repr(w)} and {short_repr(h)}"
        raise CalibrationError(msg)
    try:
        return PinholeCamera(K, dist, w, h, name)
    except GeometryError as err:
        msg = f"{where}: {err}"
        raise CalibrationError(msg) from err


def camera_block(camera: PinholeCamera) -> dict[str, Any]:
    """The capture spec's camera block of a camera (plain Python, YAML-ready)."""
    return {
        "model": "pinhole",
        "width": camera.width,
        "height": camera.height,
        "K": [[float(v) for v in row] for row in camera.K],
        "dist": [float(v) for v in camera.dist],
    }


@dataclass(frozen=True)
class CalibrationFile:
    """A calibration file's content."""

    camera: PinholeCamera | None
    rms_px: float | None = None
    extrinsics: dict[str, np.ndarray] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    def transform(self, name: str, path: Path | str = "calibration") -> np.ndarray:
        """A named extrinsic transform, or a CalibrationError naming the file and key."""
        if name not in self.extrinsics:
            msg = f"{path}: extrinsics.{name}: missing (has {sorted(self.extrinsics) or 'none'})"
            raise CalibrationError(msg)
        return self.extrinsics[name]


def load_calibration(path: Path, name: str | None = None) -> CalibrationFile:
    """Read and validate a calibration file. Every problem is one :class:`CalibrationError` line."""
    path = Path(path)
    data = read_yaml_mapping(path, CalibrationError, "calibration file not found")
    camera = None
    if "K" in data or "width" in data:
        camera = parse_camera_block(data, str(path), name or path.stem)
    rms = data.get("rms_px")
    if rms is not None and not (_finite_number(rms) and rms >= 0):
        msg = f"{path}: rms_px: expected a finite number >= 0, got {short_repr(rms)}"
        raise CalibrationError(msg)
    extr_raw = data.get("extrinsics") or {}
    if not isinstance(extr_raw, dict):
        msg = f"{path}: extrinsics: expected a mapping of name -> 4x4 matrix"
        raise CalibrationError(msg)
    extrinsics: dict[str, np.ndarray] = {}
    for key, val in extr_raw.items():
        try:
            extrinsics[str(key)] = check_transform(
                np.asarray(val, dtype=np.float64), f"{path}: extrinsics.{key}"
            )
        except (TypeError, ValueError, OverflowError) as err:
            msg = f"{path}: extrinsics.{key}: expected a rigid 4x4 matrix ({err})"
            raise CalibrationError(msg) from err
    prov = data.get("provenance") or {}
    if not isinstance(prov, dict):
        msg = f"{path}: provenance: expected a mapping, got {type(prov).__name__}"
        raise CalibrationError(msg)
    return CalibrationFile(camera, float(rms) if rms is not None else None, extrinsics, dict(prov))


def save_calibration(path: Path, calib: CalibrationFile) -> None:
    """Write a calibration file atomically (camera block, rms_px, extrinsics, provenance)."""
    data: dict[str, Any] = {}
    if calib.camera is not None:
        data.update(camera_block(calib.camera))
    if calib.rms_px is not None:
        data["rms_px"] = float(calib.rms_px)
    if calib.extrinsics:
        data["extrinsics"] = {k: np.asarray(v).tolist() for k, v in calib.extrinsics.items()}
    prov = {"date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")}
    prov.update(calib.provenance)
    data["provenance"] = to_jsonable(prov)
    atomic_write_text(Path(path), yaml.safe_dump(data, sort_keys=False, default_flow_style=None))
