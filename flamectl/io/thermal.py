"""Radiometric thermal images: single-channel 16-bit PNG, Kelvin = count × scale."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from flamectl.errors import FormatError
from flamectl.io.atomic import atomic_write_bytes

DEFAULT_SCALE_K = 0.01  # Lepton TLinear high-resolution: 0.01 K per count, saturates at 655.35 K


def read_thermal_png(
    path: Path, scale_K: float = DEFAULT_SCALE_K, expect_shape: tuple[int, int] | None = None
) -> NDArray[np.float32]:
    """Read a radiometric PNG as temperatures in Kelvin, shape (height, width), float32.

    Raises
    ------
    FormatError
        Missing or undecodable file, not single-channel 16-bit, or not of ``expect_shape``.
    """
    path = Path(path)
    try:
        if not path.is_file():
            msg = f"{path}: thermal image not found"
            raise FormatError(msg)
        data = np.fromfile(path, dtype=np.uint8)
    except (OSError, ValueError) as err:  # unreadable, or a path with a NUL byte
        msg = f"{path}: thermal image cannot be read ({err})"
        raise FormatError(msg) from err
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None:
        msg = f"{path}: not a readable PNG (corrupt or truncated)"
        raise FormatError(msg)
    if img.ndim != 2 or img.dtype != np.uint16:
        msg = (
            f"{path}: expected a single-channel 16-bit PNG, got {img.dtype} with shape {img.shape}"
        )
        raise FormatError(msg)
    if expect_shape is not None and img.shape != tuple(expect_shape):
        msg = f"{path}: expected size {expect_shape[1]}x{expect_shape[0]}, got {img.shape[1]}x{img.shape[0]}"
        raise FormatError(msg)
    return (img.astype(np.float32) * np.float32(scale_K)).astype(np.float32)


def encode_thermal_png(temp_K: NDArray[np.floating], scale_K: float = DEFAULT_SCALE_K) -> bytes:
    """Kelvin array → 16-bit PNG bytes (counts rounded, clipped to 0..65535: saturation)."""
    counts = np.clip(np.rint(np.asarray(temp_K, dtype=np.float64) / scale_K), 0, 65535)
    ok, buf = cv2.imencode(".png", counts.astype(np.uint16))
    if not ok:
        msg = "could not encode thermal PNG"
        raise FormatError(msg)
    return bytes(buf.tobytes())


def write_thermal_png(
    path: Path, temp_K: NDArray[np.floating], scale_K: float = DEFAULT_SCALE_K
) -> None:
    """Write a radiometric PNG atomically."""
    atomic_write_bytes(Path(path), encode_thermal_png(temp_K, scale_K))
