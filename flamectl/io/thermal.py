"""Radiometric thermal images: single-channel 16-bit PNG, Kelvin = count × scale."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from flamectl.errors import FormatError
from flamectl.io.atomic import atomic_write_bytes
from flamectl.io.png16 import decode_kelvin

DEFAULT_SCALE_K = 0.01  # Lepton TLinear high-resolution: 0.01 K per count, saturates at 655.35 K


MAX_PIXELS = 4096 * 4096  # a Lepton is 160x120; anything this large is not a thermal frame
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_header(data: bytes, path: Path) -> tuple[int, int, int, int]:
    """(width, height, bit depth, colour type) from a PNG's IHDR chunk, without decoding.

    Raises FormatError if ``data`` (the file's first 33 bytes or more) does not start like a PNG.
    """
    if len(data) < 33 or data[:8] != _PNG_SIGNATURE or data[12:16] != b"IHDR":
        msg = f"{path}: not a PNG file (no PNG signature and IHDR header)"
        raise FormatError(msg)
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    return width, height, data[24], data[25]


def read_thermal_png(
    path: Path, scale_K: float = DEFAULT_SCALE_K, expect_shape: tuple[int, int] | None = None
) -> NDArray[np.float32]:
    """Read a radiometric PNG as temperatures in Kelvin, shape (height, width), float32.

    The header is checked before anything is decoded (a small file can declare a huge image).

    Raises
    ------
    FormatError
        Missing or undecodable file, not single-channel 16-bit, larger than :data:`MAX_PIXELS`,
        or not of ``expect_shape``.
    """
    path = Path(path)
    try:
        if not path.is_file():
            msg = f"{path}: thermal image not found"
            raise FormatError(msg)
        with open(path, "rb") as fh:
            head = fh.read(33)
            width, height, depth, colour = png_header(head, path)
            if depth != 16 or colour != 0:
                msg = (
                    f"{path}: expected a single-channel 16-bit PNG, got bit depth {depth}, "
                    f"colour type {colour}"
                )
                raise FormatError(msg)
            if expect_shape is not None and (height, width) != tuple(expect_shape):
                msg = f"{path}: expected size {expect_shape[1]}x{expect_shape[0]}, got {width}x{height}"
                raise FormatError(msg)
            if width * height > MAX_PIXELS:
                msg = f"{path}: image of {width}x{height} pixels is too large for a thermal frame"
                raise FormatError(msg)
            # compressed data cannot be larger than ~the raw pixels plus chunk overhead
            limit = 2 * width * height + 64 * 1024
            blob = head + fh.read(limit)
    except OSError as err:  # unreadable
        msg = f"{path}: thermal image cannot be read ({err})"
        raise FormatError(msg) from err
    except ValueError as err:  # a path with a NUL byte
        msg = f"{path}: thermal image cannot be read ({err})"
        raise FormatError(msg) from err
    fast = decode_kelvin(blob, height, width, scale_K)  # the same array, in a flame-fit process
    if fast is not None:
        return fast
    data = np.frombuffer(blob, dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None:
        msg = f"{path}: not a readable PNG (corrupt or truncated)"
        raise FormatError(msg)
    if img.ndim != 2 or img.dtype != np.uint16:
        msg = (
            f"{path}: expected a single-channel 16-bit PNG, got {img.dtype} with shape {img.shape}"
        )
        raise FormatError(msg)
    if img.shape != (height, width):
        msg = f"{path}: decoded size {img.shape[1]}x{img.shape[0]} differs from its header"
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
