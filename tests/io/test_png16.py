"""The fast 16-bit greyscale PNG decoder (flamectl/io/png16.py) against OpenCV's, on PNGs built
here with every row filter of the PNG spec (§9) and on OpenCV's own; anything it does not fully
check is left to OpenCV (None)."""

from __future__ import annotations

import itertools
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from flamectl.errors import FormatError
from flamectl.io import png16
from flamectl.io.thermal import encode_thermal_png, read_thermal_png

pytestmark = pytest.mark.skipif(
    not png16._J.available(), reason="numba not installed (OpenCV decodes every PNG)"
)


def _paeth(a: int, b: int, c: int) -> int:
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    if pa <= pb and pa <= pc:
        return a
    return b if pb <= pc else c


def _filter_row(kind: int, row: bytes, up: bytes) -> bytes:
    """PNG spec §9.2 filters of one scanline (bpp = 2), written from the spec, not from png16."""
    out = bytearray()
    for i, x in enumerate(row):
        a = row[i - 2] if i >= 2 else 0
        b = up[i]
        c = up[i - 2] if i >= 2 else 0
        pred = (0, a, b, (a + b) // 2, _paeth(a, b, c))[kind]
        out.append((x - pred) & 0xFF)
    return bytes([kind]) + bytes(out)


def _chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def _png(img: np.ndarray, kinds: list[int], n_idat: int = 1) -> bytes:
    h, w = img.shape
    rows = img.astype(">u2").tobytes()
    stride = 2 * w
    up = bytes(stride)
    raw = b""
    for r in range(h):
        row = rows[r * stride : (r + 1) * stride]
        raw += _filter_row(kinds[r % len(kinds)], row, up)
        up = row
    z = zlib.compress(raw, 6)
    cut = np.linspace(0, len(z), n_idat + 1).astype(int)
    ihdr = struct.pack(">IIBBBBB", w, h, 16, 0, 0, 0, 0)
    out = b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"tEXt", b"k\x00v")
    for a, b in itertools.pairwise(cut):
        out += _chunk(b"IDAT", z[a:b])
    return out + _chunk(b"IEND", b"")


def _cv2(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)


@pytest.mark.parametrize("kinds", [[0], [1], [2], [3], [4], [0, 1, 2, 3, 4]])
@pytest.mark.parametrize("shape", [(1, 1), (3, 5), (120, 160)])
def test_every_filter_equals_opencv(kinds: list[int], shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(len(kinds) * 7 + shape[1])
    img = rng.integers(0, 65536, size=shape, dtype=np.uint16)
    img[: shape[0] // 2] = rng.integers(29000, 29100, size=img[: shape[0] // 2].shape)
    data = _png(img, kinds, n_idat=3 if shape[0] > 1 else 1)
    got = png16.decode_gray16(data)
    assert got is not None
    assert got.dtype == np.uint16
    np.testing.assert_array_equal(got, _cv2(data))
    np.testing.assert_array_equal(got, img)


def test_opencv_written_frames_decode_the_same(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    temp = 290.0 + 400.0 * rng.random((120, 160))
    temp[40:80, 60:100] = 300.0  # smooth areas: libpng picks other filters there
    data = encode_thermal_png(temp)
    got = png16.decode_gray16(data)
    assert got is not None
    np.testing.assert_array_equal(got, _cv2(data))
    p = tmp_path / "f.png"
    p.write_bytes(data)
    np.testing.assert_array_equal(
        read_thermal_png(p), (_cv2(data).astype(np.float32) * np.float32(0.01))
    )


def test_what_it_does_not_check_is_left_to_opencv(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    img = rng.integers(0, 65536, size=(6, 7), dtype=np.uint16)
    good = _png(img, [4])
    assert png16.decode_gray16(good) is not None
    # a flipped byte in the image data: CRC mismatch (a decoder that skipped the check would
    # return a wrong image here)
    i = good.index(b"IDAT") + 6
    bad = good[:i] + bytes([good[i] ^ 0x01]) + good[i + 1 :]
    assert png16.decode_gray16(bad) is None
    p = tmp_path / "bad.png"
    p.write_bytes(bad)
    with pytest.raises(FormatError):
        read_thermal_png(p)
    # truncated (no IEND), 8-bit, an unknown filter type, trailing rows missing
    assert png16.decode_gray16(good[:-12]) is None
    eight = cv2.imencode(".png", (img >> 8).astype(np.uint8))[1].tobytes()
    assert png16.decode_gray16(eight) is None
    raw = bytearray(zlib.decompress(good[good.index(b"IDAT") + 4 : good.index(b"IEND") - 8]))
    raw[0] = 5
    ihdr = struct.pack(">IIBBBBB", 7, 6, 16, 0, 0, 0, 0)
    weird = (
        b"\x89PNG\r\n\x1a\n"
        + _chunk(b"IHDR", ihdr)
        + _chunk(b"IDAT", zlib.compress(bytes(raw)))
        + _chunk(b"IEND", b"")
    )
    assert png16.decode_gray16(weird) is None
    short = (
        b"\x89PNG\r\n\x1a\n"
        + _chunk(b"IHDR", ihdr)
        + _chunk(b"IDAT", zlib.compress(bytes(raw[:-15])))
        + _chunk(b"IEND", b"")
    )
    assert png16.decode_gray16(short) is None


def test_no_numba_means_opencv(monkeypatch: pytest.MonkeyPatch) -> None:
    data = _png(np.arange(12, dtype=np.uint16).reshape(3, 4), [1])
    monkeypatch.setattr(png16._J, "available", lambda: False)
    assert png16.decode_gray16(data) is None
