"""flamectl/io/png16.py: the compiled 16-bit greyscale PNG decoder gives OpenCV's image times the
scale bit for bit, for every row filter, and hands every irregular file back to OpenCV (None)."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from flamectl.errors import FormatError
from flamectl.io import png16
from flamectl.io.thermal import read_thermal_png

pytest.importorskip("numba")
import numba  # noqa: F401  # a flame-fit process has numba loaded: the decoder's condition

SCALE = 0.01
pytestmark = pytest.mark.skipif(
    png16._kernel() is None, reason="no compiled decoder (FLAMECTL_NO_JIT=1 or numba unusable)"
)


def _chunk(kind: bytes, body: bytes, crc: int | None = None) -> bytes:
    c = zlib.crc32(kind + body) if crc is None else crc
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", c)


def _filter_row(ft: int, row: bytes, prev: bytes) -> bytes:
    """One row filtered with PNG filter type ``ft`` (2 bytes per pixel)."""
    out = bytearray()
    for i, x in enumerate(row):
        a = row[i - 2] if i >= 2 else 0
        b = prev[i]
        c = prev[i - 2] if i >= 2 else 0
        if ft == 0:
            pred = 0
        elif ft == 1:
            pred = a
        elif ft == 2:
            pred = b
        elif ft == 3:
            pred = (a + b) >> 1
        else:
            p = a + b - c
            pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
            pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
        out.append((x - pred) & 255)
    return bytes(out)


def _png(
    counts: np.ndarray,
    filters: list[int],
    *,
    interlace: int = 0,
    idat_parts: int = 1,
    bad_crc: bool = False,
) -> bytes:
    """A 16-bit greyscale PNG of ``counts`` with row ``r`` filtered by ``filters[r % len]``."""
    h, w = counts.shape
    rows = counts.astype(">u2").tobytes()
    stride = 2 * w
    raw = bytearray()
    prev = bytes(stride)
    for r in range(h):
        row = rows[r * stride : (r + 1) * stride]
        ft = filters[r % len(filters)]
        raw.append(ft)
        raw += _filter_row(ft, row, prev)
        prev = row
    z = zlib.compress(bytes(raw), 6)
    cut = [len(z) * k // idat_parts for k in range(idat_parts + 1)]
    ihdr = struct.pack(">IIBBBBB", w, h, 16, 0, 0, 0, interlace)
    out = b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr)
    for k in range(idat_parts):
        body = z[cut[k] : cut[k + 1]]
        out += _chunk(b"IDAT", body, 0 if bad_crc and k == 0 else None)
    return out + _chunk(b"IEND", b"")


def _counts(h: int = 13, w: int = 17) -> np.ndarray:
    rng = np.random.default_rng(3)
    smooth = 30000 + 400 * np.add.outer(np.arange(h), np.arange(w))  # filters' usual case
    noise = rng.integers(0, 65536, size=(h, w))  # every byte value, carries in both bytes
    return np.where(rng.random((h, w)) < 0.5, smooth, noise).astype(np.uint16)


def _opencv_kelvin(data: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert img is not None and img.dtype == np.uint16
    return img.astype(np.float32) * np.float32(SCALE)


@pytest.mark.parametrize("filters", [[0], [1], [2], [3], [4], [4, 0, 3, 1, 2]])
def test_every_row_filter_decodes_to_opencvs_kelvin_bit_for_bit(filters: list[int]) -> None:
    counts = _counts()
    data = _png(counts, filters, idat_parts=3)
    got = png16.decode_kelvin(data, *counts.shape, SCALE)
    assert got is not None and got.dtype == np.float32 and got.shape == counts.shape
    want = _opencv_kelvin(data)
    np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
    assert np.array_equal(np.rint(got / np.float32(SCALE)).astype(np.uint16), counts)


def test_opencvs_own_encoding_decodes_the_same() -> None:
    counts = _counts(120, 160)
    ok, buf = cv2.imencode(".png", counts)
    assert ok
    data = buf.tobytes()
    got = png16.decode_kelvin(data, 120, 160, SCALE)
    assert got is not None
    np.testing.assert_array_equal(got.view(np.uint32), _opencv_kelvin(data).view(np.uint32))


@pytest.mark.parametrize(
    "make",
    [
        pytest.param(lambda c: _png(c, [1], interlace=1), id="interlaced"),
        pytest.param(lambda c: _png(c, [1], bad_crc=True), id="bad-chunk-crc"),
        pytest.param(lambda c: _png(c, [1])[:-30], id="truncated"),
        pytest.param(lambda c: _png(c, [5]), id="unknown-filter-type"),
        pytest.param(lambda c: _png(c[:-1], [1]), id="fewer-rows-than-asked"),
        pytest.param(lambda c: b"GIF89a" + _png(c, [1])[6:], id="no-signature"),
    ],
)
def test_an_irregular_file_is_left_to_opencv(make: object) -> None:
    counts = _counts()
    assert png16.decode_kelvin(make(counts), *counts.shape, SCALE) is None  # type: ignore[operator]


def test_read_thermal_png_reports_a_corrupt_stream_as_before(tmp_path: Path) -> None:
    """A file whose deflate stream is broken: the compiled path declines, OpenCV's error stays."""
    counts = _counts()
    data = bytearray(_png(counts, [4]))
    start = data.index(b"IDAT") + 4
    data[start + 10 : start + 40] = bytes(30)  # zeroed deflate bytes, chunk CRC refreshed
    n = struct.unpack(">I", data[start - 8 : start - 4])[0]
    data[start + n : start + n + 4] = struct.pack(
        ">I", zlib.crc32(bytes(data[start - 4 : start + n]))
    )
    p = tmp_path / "bad.png"
    p.write_bytes(bytes(data))
    assert png16.decode_kelvin(bytes(data), *counts.shape, SCALE) is None
    with pytest.raises(FormatError, match="bad.png"):
        read_thermal_png(p, SCALE, counts.shape)


def test_read_thermal_png_takes_the_compiled_path_with_the_same_result(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    counts = _counts(120, 160)
    p = tmp_path / "t.png"
    p.write_bytes(_png(counts, [4, 1]))
    want = _opencv_kelvin(p.read_bytes())

    def no_opencv(*a: object, **k: object) -> None:
        raise AssertionError("decoded by OpenCV")

    monkeypatch.setattr(cv2, "imdecode", no_opencv)
    got = read_thermal_png(p, SCALE, (120, 160))
    np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
