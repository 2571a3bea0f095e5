"""The thermal PNG fast path (flamectl/io/png16.py) against OpenCV's decoder (libpng)."""

from __future__ import annotations

import glob
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from flamectl.flame import frame_jit
from flamectl.io import png16
from flamectl.io.thermal import read_thermal_png

pytestmark = pytest.mark.skipif(not frame_jit.available(), reason="numba not installed")

SAMPLE = Path(__file__).resolve().parents[2].parent / "shared/data/flame-sample/thermal"


def _cv(buf: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(buf, np.uint8), cv2.IMREAD_UNCHANGED)


def _chunk(kind: bytes, body: bytes) -> bytes:
    crc = zlib.crc32(body, zlib.crc32(kind))
    return len(body).to_bytes(4, "big") + kind + body + crc.to_bytes(4, "big")


def _png(img: np.ndarray, filters: list[int], extra: bytes = b"", split: int = 1) -> bytes:
    """A 16-bit grey PNG of ``img`` with the given filter type per row (encoded here)."""
    h, w = img.shape
    raw = img.astype(">u2").view(np.uint8).reshape(h, 2 * w).astype(np.int32)
    rows = []
    for r in range(h):
        cur, prev = raw[r], raw[r - 1] if r else np.zeros(2 * w, np.int32)
        left = np.concatenate([[0, 0], cur[:-2]])
        ul = np.concatenate([[0, 0], prev[:-2]])
        f = filters[r % len(filters)]
        if f == 0:
            pred = np.zeros_like(cur)
        elif f == 1:
            pred = left
        elif f == 2:
            pred = prev
        elif f == 3:
            pred = (left + prev) // 2
        else:
            p = left + prev - ul
            pa, pb, pc = np.abs(p - left), np.abs(p - prev), np.abs(p - ul)
            pred = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, prev, ul))
        rows.append(bytes([f]) + bytes(((cur - pred) & 0xFF).astype(np.uint8)))
    data = zlib.compress(b"".join(rows))
    idat = (
        b"".join(
            _chunk(b"IDAT", data[i : i + len(data) // split + 1])
            for i in range(0, len(data), len(data) // split + 1)
        )
        if split > 1
        else _chunk(b"IDAT", data)
    )
    ihdr = w.to_bytes(4, "big") + h.to_bytes(4, "big") + b"\x10\x00\x00\x00\x00"
    return png16._SIGNATURE + _chunk(b"IHDR", ihdr) + extra + idat + _chunk(b"IEND", b"")


def test_sample_images_equal_opencv() -> None:
    files = sorted(glob.glob(str(SAMPLE / "*.png")))
    if not files:
        pytest.skip("no flame-sample")
    for f in files:
        buf = Path(f).read_bytes()
        fast = png16.decode_gray16(buf)
        assert fast is not None, f
        np.testing.assert_array_equal(fast, _cv(buf))


@pytest.mark.parametrize("filters", [[0], [1], [2], [3], [4], [0, 1, 2, 3, 4], [4, 3, 2, 1]])
def test_every_filter_equals_opencv(filters: list[int]) -> None:
    rng = np.random.default_rng(len(filters) * 10 + filters[0])
    img = rng.integers(0, 65536, (23, 37)).astype(np.uint16)
    img[5:9] = 29315  # flat runs (ties in Paeth)
    buf = _png(img, filters, extra=_chunk(b"tEXt", b"k\x00v"), split=3)
    ref = _cv(buf)
    np.testing.assert_array_equal(ref, img)  # the encoder here is right (libpng agrees)
    fast = png16.decode_gray16(buf)
    assert fast is not None
    np.testing.assert_array_equal(fast, ref)


def test_opencv_encodings_equal() -> None:
    rng = np.random.default_rng(3)
    img = (rng.normal(30000, 3000, (120, 160))).clip(0, 65535).astype(np.uint16)
    for level in (0, 1, 6, 9):
        _ok, enc = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, level])
        buf = enc.tobytes()
        fast = png16.decode_gray16(buf)
        assert fast is not None
        np.testing.assert_array_equal(fast, img)


def test_unusual_files_are_left_to_opencv(tmp_path: Path) -> None:
    img = np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000
    good = _png(img, [1])
    assert png16.decode_gray16(good) is not None
    bad_crc = bytearray(good)
    bad_crc[-20] ^= 0xFF  # inside IDAT (the CRC no longer matches)
    short = good[:-12]  # no IEND
    other_chunk = _png(img, [1], extra=_chunk(b"sBIT", b"\x0c"))
    raw = bytearray(
        zlib.decompress(
            zlib.compress(b"\x07" + b"\x00" * 8 + b"\x01" + b"\x00" * 8 + b"\x01" + b"\x00" * 8)
        )
    )
    bad_filter = (
        png16._SIGNATURE
        + _chunk(b"IHDR", (4).to_bytes(4, "big") + (3).to_bytes(4, "big") + b"\x10\x00\x00\x00\x00")
        + _chunk(b"IDAT", zlib.compress(bytes(raw)))
        + _chunk(b"IEND", b"")
    )
    interlaced = good.replace(b"\x10\x00\x00\x00\x00", b"\x10\x00\x00\x00\x01", 1)
    for buf in (bytes(bad_crc), short, other_chunk, bad_filter, interlaced, b"", b"not a png"):
        assert png16.decode_gray16(buf) is None
    # through read_thermal_png: a corrupt file is still one FormatError line, as before
    p = tmp_path / "x.png"
    p.write_bytes(bytes(bad_crc))
    from flamectl.errors import FormatError

    with pytest.raises(FormatError):
        read_thermal_png(p, 0.01, None)
    p.write_bytes(good)
    np.testing.assert_allclose(read_thermal_png(p, 0.01), img.astype(np.float32) * np.float32(0.01))
