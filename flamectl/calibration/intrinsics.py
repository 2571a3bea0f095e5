"""Camera intrinsics from board images: OpenCV's ``calibrateCameraExtended``, with per-view errors,
automatic outlier-view rejection and warnings a field technician can act on (coverage, tilt)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from flamectl.calibration.boards import Board, Detection, load_gray
from flamectl.errors import CalibrationError
from flamectl.geometry.camera import PinholeCamera
from flamectl.io.calibfile import CalibrationFile, save_calibration

Array = NDArray[np.float64]

MIN_VIEWS = 3
OUTLIER_FACTOR = 3.0  # a view is an outlier when its RMS exceeds this × the median view RMS ...
OUTLIER_FLOOR_PX = 0.5  # ... and this many pixels
MIN_TILT_DEG = 20.0
MIN_COVERAGE = 0.5
_GRID = (8, 6)  # image cells for the coverage check


@dataclass(frozen=True)
class ViewResult:
    """One input image's outcome.

    ``rms_px`` is the view's reprojection RMS (NaN if the board was not found); ``reason`` says why a
    view was not used; ``tilt_deg`` is the angle between the board normal and the optical axis.
    """

    name: str
    used: bool
    n_points: int = 0
    rms_px: float = float("nan")
    tilt_deg: float = float("nan")
    method: str = ""
    reason: str = ""


@dataclass(frozen=True)
class IntrinsicsResult:
    """A camera calibration: the camera, the overall RMS, every view's outcome and the warnings."""

    camera: PinholeCamera
    rms_px: float
    views: list[ViewResult]
    warnings: list[str] = field(default_factory=list)
    std_fx_fy_cx_cy: tuple[float, float, float, float] = (np.nan,) * 4
    coverage: float = float("nan")
    board: str = ""

    @property
    def used(self) -> list[ViewResult]:
        return [v for v in self.views if v.used]

    @property
    def rejected(self) -> list[ViewResult]:
        return [v for v in self.views if not v.used]


def detect_images(
    paths: Sequence[Path | str], board: Board, subpix_win: int | None = None
) -> tuple[list[tuple[str, Detection | None]], tuple[int, int]]:
    """Detect ``board`` in every image: ``[(name, detection or None)]`` and the image size (w, h).

    Raises :class:`CalibrationError` if no image is given, one is missing or unreadable, or the
    images differ in size.
    """
    if not paths:
        msg = "no images given"
        raise CalibrationError(msg)
    out: list[tuple[str, Detection | None]] = []
    size: tuple[int, int] | None = None
    first = ""
    for p in paths:
        img, _ = load_gray(Path(p))
        wh = (int(img.shape[1]), int(img.shape[0]))
        if size is None:
            size, first = wh, str(p)
        elif wh != size:
            msg = f"{p}: image is {wh[0]}x{wh[1]} but {first} is {size[0]}x{size[1]}; one camera per run"
            raise CalibrationError(msg)
        out.append((str(p), board.detect(img, subpix_win)))
    assert size is not None
    return out, size


def calibrate_intrinsics(
    detections: Sequence[tuple[str, Detection | None]],
    board: Board,
    image_size: tuple[int, int],
    *,
    reject_outliers: bool = True,
    max_view_rms_px: float | None = None,
    fix_k3: bool = False,
    name: str = "camera",
) -> IntrinsicsResult:
    """Calibrate from detections (see :func:`detect_images`).

    Views without a board are reported, not fatal. Outlier views (RMS above ``max_view_rms_px``, or by
    default above both 3× the median and 0.5 px) are dropped one at a time, worst first, and the
    camera recalibrated. Raises :class:`CalibrationError` if fewer than 3 usable views remain.
    """
    views: dict[str, ViewResult] = {}
    found: list[tuple[str, Detection]] = []
    for nm, det in detections:
        if det is None:
            views[nm] = ViewResult(
                nm, False, reason=f"board {board.kind} {board.cols}x{board.rows} not found"
            )
        else:
            found.append((nm, det))
    if not found:
        msg = (
            f"board {board.spec()} not found in any of the {len(detections)} images "
            f"(check the board size: {board.kind} counts are "
            f"{'inner corners' if board.kind == 'chessboard' else 'circles per row x rows' if board.kind == 'circles' else 'squares'})"
        )
        raise CalibrationError(msg)
    if len(found) < MIN_VIEWS:
        msg = f"board found in only {len(found)} of {len(detections)} images; need at least {MIN_VIEWS}"
        raise CalibrationError(msg)

    active = list(found)
    dropped: dict[str, str] = {}
    while True:
        rms, K, dist, rvecs, per_view, std = _calibrate(active, image_size, fix_k3)
        worst = int(np.argmax(per_view))
        med = float(np.median(per_view))
        limit = (
            max_view_rms_px
            if max_view_rms_px is not None
            else max(OUTLIER_FACTOR * med, OUTLIER_FLOOR_PX)
        )
        if not reject_outliers or per_view[worst] <= limit or len(active) <= MIN_VIEWS:
            break
        nm = active[worst][0]
        why = (
            f"outlier: view RMS {per_view[worst]:.2f} px > {limit:.2f} px"
            + ("" if max_view_rms_px is not None else f" (3x median {med:.2f} px)")
            + " - blurred, moved, or a mis-detected board"
        )
        dropped[nm] = why
        active.pop(worst)

    camera = PinholeCamera(K, dist, image_size[0], image_size[1], name)
    by_name = {nm: i for i, (nm, _) in enumerate(active)}
    tilts: list[float] = []
    for nm, det in found:
        if nm in by_name:
            i = by_name[nm]
            R, _ = cv2.Rodrigues(rvecs[i])
            tilt = float(np.degrees(np.arccos(min(1.0, abs(R[2, 2])))))
            tilts.append(tilt)
            views[nm] = ViewResult(nm, True, len(det.pixels), float(per_view[i]), tilt, det.method)
        else:
            views[nm] = ViewResult(
                nm, False, len(det.pixels), method=det.method, reason=dropped[nm]
            )
    ordered = [views[nm] for nm, _ in detections]

    warnings: list[str] = []
    coverage, empty = _coverage([d for nm, d in active], image_size)
    if coverage < MIN_COVERAGE:
        warnings.append(
            f"board points cover only {100 * coverage:.0f}% of the image (empty: {', '.join(empty)}); "
            "distortion is poorly constrained there - add views with the board near those edges"
        )
    if max(tilts) < MIN_TILT_DEG:
        warnings.append(
            f"views lack tilt (largest {max(tilts):.0f} deg); focal length and principal point are "
            f"poorly constrained - add views with the board tilted 30-45 deg"
        )
    if len(active) < 8:
        warnings.append(f"only {len(active)} usable views; 10-20 give a more reliable calibration")
    n_missing = sum(1 for _, d in detections if d is None)
    if n_missing:
        warnings.append(f"board not found in {n_missing} of {len(detections)} images")
    s = np.asarray(std).reshape(-1)
    return IntrinsicsResult(
        camera,
        float(rms),
        ordered,
        warnings,
        (float(s[0]), float(s[1]), float(s[2]), float(s[3])),
        coverage,
        board.spec(),
    )


def _calibrate(
    views: Sequence[tuple[str, Detection]], image_size: tuple[int, int], fix_k3: bool
) -> tuple[float, Array, Array, list[Array], Array, Array]:
    obj = [v.object_points.astype(np.float32) for _, v in views]
    img = [v.pixels.astype(np.float32).reshape(-1, 1, 2) for _, v in views]
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    try:
        rms, K, dist, rvecs, _t, std_int, _std_ext, per_view = cv2.calibrateCameraExtended(
            obj, img, image_size, None, None, flags=flags
        )
    except cv2.error as err:
        msg = f"OpenCV calibrateCamera failed: {str(err).strip().splitlines()[-1]}"
        raise CalibrationError(msg) from err
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        msg = "calibrateCamera returned an invalid camera matrix (degenerate views?)"
        raise CalibrationError(msg)
    return (
        float(rms),
        np.asarray(K, np.float64),
        np.asarray(dist, np.float64).reshape(-1)[:5],
        [np.asarray(r) for r in rvecs],
        np.asarray(per_view, np.float64).reshape(-1),
        np.asarray(std_int, np.float64).reshape(-1)[:4],
    )


def _coverage(dets: Sequence[Detection], image_size: tuple[int, int]) -> tuple[float, list[str]]:
    """Fraction of an 8×6 grid of image cells that contain a board point, and the empty border regions."""
    gx, gy = _GRID
    w, h = image_size
    hit = np.zeros((gy, gx), bool)
    for d in dets:
        p = d.pixels
        ix = np.clip((p[:, 0] / w * gx).astype(int), 0, gx - 1)
        iy = np.clip((p[:, 1] / h * gy).astype(int), 0, gy - 1)
        hit[iy, ix] = True
    regions = {
        "top-left": hit[: gy // 2, : gx // 2],
        "top-right": hit[: gy // 2, gx // 2 :],
        "bottom-left": hit[gy // 2 :, : gx // 2],
        "bottom-right": hit[gy // 2 :, gx // 2 :],
    }
    border = {
        "left edge": hit[:, 0],
        "right edge": hit[:, -1],
        "top edge": hit[0, :],
        "bottom edge": hit[-1, :],
    }
    empty = [k for k, v in regions.items() if not v.any()]
    empty += [k for k, v in border.items() if v.mean() < 0.34]
    return float(hit.mean()), empty or ["-"]


def intrinsics_from_images(
    paths: Sequence[Path | str],
    board: Board,
    *,
    name: str = "camera",
    subpix_win: int | None = None,
    **kw: Any,
) -> IntrinsicsResult:
    """Detect and calibrate in one call (see :func:`detect_images`, :func:`calibrate_intrinsics`)."""
    dets, size = detect_images(paths, board, subpix_win)
    return calibrate_intrinsics(dets, board, size, name=name, **kw)


def save_intrinsics(
    path: Path, result: IntrinsicsResult, extra: dict[str, Any] | None = None
) -> None:
    """Write the result as a calibration file (camera block, rms_px, provenance)."""
    c = result.camera
    prov: dict[str, Any] = {
        "method": "opencv calibrateCameraExtended (k1 k2 p1 p2 k3)",
        "board": result.board,
        "inputs": [v.name for v in result.views],
        "residuals": {
            "rms_px": result.rms_px,
            "per_view_rms_px": {Path(v.name).name: v.rms_px for v in result.used},
            "std_fx_fy_cx_cy_px": list(result.std_fx_fy_cx_cy),
            "coverage": result.coverage,
        },
        "rejected": {Path(v.name).name: v.reason for v in result.rejected},
        "warnings": list(result.warnings),
    }
    prov.update(extra or {})
    save_calibration(Path(path), CalibrationFile(c, result.rms_px, {}, prov))
