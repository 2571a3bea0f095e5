"""Camera-to-nozzle extrinsics from a board rigidly mounted on the nozzle head.

The board file gives ``T_board_nozzle``; PnP on each image gives ``T_cam_board``, hence
``T_cam_nozzle = T_cam_board @ T_board_nozzle``. The images are combined robustly: views whose
estimate lies far from the median (translation) or the rotation median are dropped, the rest averaged
(translation mean, ``scipy`` rotation mean), and the spread reported in mm and degrees.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.calibration.boards import Board, Detection, load_gray
from flamectl.calibration.pose import board_pose, robust_mean_pose
from flamectl.errors import CalibrationError
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import compose

Array = NDArray[np.float64]


@dataclass(frozen=True)
class NozzleView:
    name: str
    used: bool
    rms_px: float = float("nan")
    dev_mm: float = float("nan")
    dev_deg: float = float("nan")
    reason: str = ""


@dataclass(frozen=True)
class NozzleResult:
    """``T_cam_nozzle`` and its spread over the used images (RMS deviation, mm and degrees)."""

    T_cam_nozzle: Array
    spread_mm: float
    spread_deg: float
    views: list[NozzleView]
    warnings: list[str] = field(default_factory=list)

    @property
    def used(self) -> list[NozzleView]:
        return [v for v in self.views if v.used]


def check_nozzle_board(board: Board) -> None:
    """Raise :class:`CalibrationError` unless ``board`` can give a camera-to-nozzle pose."""
    if board.T_board_nozzle is None:
        msg = (
            f"board {board.name or board.spec()} has no T_board_nozzle; use a nozzle board file "
            "(e.g. calib/boards/nozzle.yaml)"
        )
        raise CalibrationError(msg)
    if not board.orientation_unique:
        msg = (
            f"board {board.spec()} is 180-degree symmetric ({board.cols}x{board.rows} inner corners); "
            "extrinsics need one odd and one even count, a circle grid or a ChArUco board"
        )
        raise CalibrationError(msg)


def calibrate_nozzle(
    camera: PinholeCamera,
    board: Board,
    detections: Sequence[tuple[str, Detection | None]],
) -> NozzleResult:
    """Robust ``T_cam_nozzle`` from detections of the nozzle board."""
    check_nozzle_board(board)
    assert board.T_board_nozzle is not None
    Ts: list[Array] = []
    names: list[str] = []
    rms: list[float] = []
    for nm, det in detections:
        if det is None:
            continue
        T_cam_board, r = board_pose(camera, det, nm)
        Ts.append(compose(T_cam_board, board.T_board_nozzle))
        names.append(nm)
        rms.append(r)
    if not Ts:
        msg = f"nozzle board {board.spec()} not found in any of the {len(detections)} images"
        raise CalibrationError(msg)
    T_mean, inl, dev_mm, dev_deg = robust_mean_pose(Ts)
    by_name = dict(zip(names, range(len(names)), strict=True))
    out: list[NozzleView] = []
    for nm, det in detections:
        if det is None:
            out.append(NozzleView(nm, False, reason="board not found"))
            continue
        k = by_name[nm]
        reason = (
            "" if inl[k] else f"outlier: {dev_mm[k]:.1f} mm / {dev_deg[k]:.2f} deg from the median"
        )
        out.append(
            NozzleView(nm, bool(inl[k]), rms[k], float(dev_mm[k]), float(dev_deg[k]), reason)
        )
    spread_mm = float(np.sqrt(np.mean(dev_mm[inl] ** 2)))
    spread_deg = float(np.sqrt(np.mean(dev_deg[inl] ** 2)))
    warnings: list[str] = []
    if int(inl.sum()) < 3:
        warnings.append(f"only {int(inl.sum())} usable images; take 5-10 for a reliable average")
    if spread_mm > 2.0 or spread_deg > 0.3:
        warnings.append(
            f"large spread ({spread_mm:.1f} mm, {spread_deg:.2f} deg): check that the board is rigid "
            "on the nozzle and the camera intrinsics are right"
        )
    return NozzleResult(T_mean, spread_mm, spread_deg, out, warnings)


def nozzle_from_images(
    camera: PinholeCamera, board: Board, paths: Sequence[Path | str]
) -> NozzleResult:
    """Detect the nozzle board in every image and calibrate (missing/corrupt images raise)."""
    check_nozzle_board(board)
    if not paths:
        msg = "no images given"
        raise CalibrationError(msg)
    dets: list[tuple[str, Detection | None]] = []
    for p in paths:
        img, _ = load_gray(Path(p))
        if (img.shape[1], img.shape[0]) != (camera.width, camera.height):
            msg = (
                f"{p}: image is {img.shape[1]}x{img.shape[0]} but camera {camera.name} is "
                f"{camera.width}x{camera.height}"
            )
            raise CalibrationError(msg)
        dets.append((str(p), board.detect(img)))
    return calibrate_nozzle(camera, board, dets)


def nozzle_provenance(result: NozzleResult, board: Board) -> dict[str, Any]:
    return {
        "method": "solvePnP (IPPE + LM) per image, T_cam_nozzle = T_cam_board @ T_board_nozzle, robust mean",
        "board": board.name or board.spec(),
        "T_board_nozzle": board.T_board_nozzle,
        "inputs": [v.name for v in result.views],
        "residuals": {
            "spread_mm": result.spread_mm,
            "spread_deg": result.spread_deg,
            "per_image": {
                Path(v.name).name: {"rms_px": v.rms_px, "dev_mm": v.dev_mm, "dev_deg": v.dev_deg}
                for v in result.views
            },
        },
        "rejected": {Path(v.name).name: v.reason for v in result.views if not v.used},
        "warnings": list(result.warnings),
    }
