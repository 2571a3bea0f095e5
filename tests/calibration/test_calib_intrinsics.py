"""Intrinsics: the real chessboard-stereo images (acceptance), a heated board at 160x120, bad input."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from calib_scenes import THERMAL, random_view

from flamectl.calibration.boards import Detection, parse_board_spec
from flamectl.calibration.intrinsics import (
    calibrate_intrinsics,
    intrinsics_from_images,
    save_intrinsics,
)
from flamectl.errors import CalibrationError
from flamectl.geometry.board_render import render_heated
from flamectl.io.calibfile import load_calibration
from flamectl.io.thermal import write_thermal_png

# README of chessboard-stereo: OpenCV findChessboardCorners + cornerSubPix(11x11) + calibrateCamera
REFERENCE = {"left": (0.124, 516.2, 516.4), "right": (0.128, 517.1, 517.7)}


@pytest.mark.parametrize("side", ["left", "right"])
def test_chessboard_stereo_matches_reference(chessboard: Path, side: str, tmp_path: Path) -> None:
    images = sorted(chessboard.glob(f"{side}*.jpg"))
    assert len(images) == 14
    res = intrinsics_from_images(images, parse_board_spec("chessboard:9x6:1.0"), name=side)
    rms_ref, fx_ref, fy_ref = REFERENCE[side]
    c = res.camera
    print(f"{side}: {len(res.used)} boards, RMS {res.rms_px:.4f}, fx {c.fx:.2f}, fy {c.fy:.2f}")
    assert len(res.used) == 14 and not res.rejected
    assert abs(c.fx - fx_ref) / fx_ref < 0.003
    assert abs(c.fy - fy_ref) / fy_ref < 0.003
    assert abs(res.rms_px - rms_ref) < 0.05
    out = tmp_path / f"{side}.yaml"
    save_intrinsics(out, res)
    cal = load_calibration(out)
    assert cal.camera is not None and np.allclose(cal.camera.K, c.K)
    assert cal.rms_px == pytest.approx(res.rms_px)
    prov = cal.provenance
    assert {"date", "inputs", "method", "residuals"} <= set(prov)
    assert len(prov["residuals"]["per_view_rms_px"]) == 14


def _heated_views(tmp_path: Path, n: int, seed: int = 0) -> list[Path]:
    board = parse_board_spec("circles:4x11:0.02")
    rng = np.random.default_rng(seed)
    paths = []
    for i in range(n):
        # vary distance, so views fill the image corners as well as the middle
        T = random_view(rng, board, THERMAL, (0.22, 0.4), cone_deg=45, aim_m=0.06, margin_px=7)
        p = tmp_path / f"heated_{i:02d}.png"
        write_thermal_png(p, render_heated(board, THERMAL, T, rng=rng))
        paths.append(p)
    return paths


def test_heated_circle_grid_at_160x120(tmp_path: Path) -> None:
    paths = _heated_views(tmp_path, 16)
    res = intrinsics_from_images(paths, parse_board_spec("circles:4x11:0.02"), name="cam1")
    c = res.camera
    print(
        f"thermal: {len(res.used)}/{len(paths)} views, RMS {res.rms_px:.3f}, fx {c.fx:.2f} (true {THERMAL.fx}), fy {c.fy:.2f} (true {THERMAL.fy})"
    )
    assert (c.width, c.height) == (160, 120)
    assert len(res.used) >= 14
    assert res.rms_px < 0.3
    assert abs(c.fx - THERMAL.fx) / THERMAL.fx < 0.01
    assert abs(c.fy - THERMAL.fy) / THERMAL.fy < 0.01
    assert abs(c.cx - THERMAL.cx) < 1.5 and abs(c.cy - THERMAL.cy) < 1.5


def _synthetic_dets(
    n: int, rng: np.random.Generator, tilt: float = 40.0
) -> list[tuple[str, Detection | None]]:
    board = parse_board_spec("circles:4x11:0.02")
    dets: list[tuple[str, Detection | None]] = []
    for i in range(n):
        T = random_view(rng, board, THERMAL, (0.22, 0.4), cone_deg=tilt, aim_m=0.06)
        px = THERMAL.project_from(T, board.object_points) + rng.normal(0, 0.1, (44, 2))
        dets.append((f"v{i}", Detection(px, board.object_points, "synthetic")))
    return dets


def test_outlier_view_rejected_with_reason() -> None:
    rng = np.random.default_rng(2)
    dets = _synthetic_dets(12, rng)
    name, d = dets[5]
    assert d is not None
    bad = d.pixels.copy()
    bad[:8] = bad[:8][::-1]  # eight points mis-assigned
    dets[5] = (name, Detection(bad, d.object_points, "synthetic"))
    dets.append(("empty", None))
    res = calibrate_intrinsics(dets, parse_board_spec("circles:4x11:0.02"), (160, 120))
    rejected = {v.name: v.reason for v in res.rejected}
    assert set(rejected) == {"v5", "empty"}
    assert rejected["v5"].startswith("outlier: view RMS")
    assert "not found" in rejected["empty"]
    assert any("not found in 1 of 13" in w for w in res.warnings)
    assert res.rms_px < 0.2


def test_warnings_for_flat_views_and_poor_coverage() -> None:
    rng = np.random.default_rng(3)
    board = parse_board_spec("circles:4x11:0.02")
    dets: list[tuple[str, Detection | None]] = []
    for i in range(6):
        T = random_view(rng, board, THERMAL, (0.45, 0.5), cone_deg=8, aim_m=0.0, roll_rad=0.2)
        px = THERMAL.project_from(T, board.object_points) + rng.normal(0, 0.1, (44, 2))
        dets.append((f"v{i}", Detection(px, board.object_points, "synthetic")))
    res = calibrate_intrinsics(dets, board, (160, 120))
    text = " ".join(res.warnings)
    assert "lack tilt" in text
    assert "cover only" in text
    assert "only 6 usable views" in text


def test_no_board_anywhere(tmp_path: Path) -> None:
    paths = []
    for i in range(3):
        p = tmp_path / f"blank{i}.png"
        cv2.imwrite(str(p), np.full((120, 160), 128, np.uint8))
        paths.append(p)
    with pytest.raises(CalibrationError, match="not found in any of the 3 images") as info:
        intrinsics_from_images(paths, parse_board_spec("chessboard:9x6:0.025"))
    assert "\n" not in str(info.value)


def test_missing_corrupt_and_mixed_images(tmp_path: Path) -> None:
    board = parse_board_spec("chessboard:9x6:0.025")
    with pytest.raises(CalibrationError, match="image not found"):
        intrinsics_from_images([tmp_path / "nope.png"], board)
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"not a jpeg at all")
    with pytest.raises(CalibrationError, match="not a readable image"):
        intrinsics_from_images([bad], board)
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    cv2.imwrite(str(a), np.zeros((120, 160), np.uint8))
    cv2.imwrite(str(b), np.zeros((100, 160), np.uint8))
    with pytest.raises(CalibrationError, match="one camera per run"):
        intrinsics_from_images([a, b], board)
    with pytest.raises(CalibrationError, match="no images"):
        intrinsics_from_images([], board)


def test_too_few_views() -> None:
    dets = _synthetic_dets(2, np.random.default_rng(0))
    with pytest.raises(CalibrationError, match="need at least 3"):
        calibrate_intrinsics(dets, parse_board_spec("circles:4x11:0.02"), (160, 120))
