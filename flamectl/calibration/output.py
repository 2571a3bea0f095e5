"""Writing extrinsics into calibration files without losing what they already hold."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from flamectl.geometry.camera import PinholeCamera
from flamectl.io.calibfile import CalibrationFile, load_calibration, save_calibration

MAX_HISTORY = 10


def update_calibration(
    path: Path,
    camera: PinholeCamera | None,
    extrinsics: dict[str, np.ndarray],
    provenance: dict[str, Any],
    rms_px: float | None = None,
) -> None:
    """Write ``extrinsics`` into ``path``: an existing file keeps its other transforms, its rms and
    (if ``camera`` is None) its camera block; its provenance moves under ``previous`` (newest first)."""
    path = Path(path)
    old = load_calibration(path) if path.is_file() else None
    extr: dict[str, np.ndarray] = dict(old.extrinsics) if old else {}
    extr.update({k: np.asarray(v, dtype=np.float64) for k, v in extrinsics.items()})
    prov = dict(provenance)
    if old and old.provenance:
        prev_old = old.provenance.get("previous") or []
        head = {k: v for k, v in old.provenance.items() if k != "previous"}
        prov["previous"] = [head, *list(prev_old)][:MAX_HISTORY]
    cam = camera if camera is not None else (old.camera if old else None)
    rms = rms_px if rms_px is not None else (old.rms_px if old else None)
    save_calibration(path, CalibrationFile(cam, rms, extr, prov))
