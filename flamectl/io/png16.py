"""A fast path for the capture format's thermal PNGs (16-bit greyscale, not interlaced): the
chunks are checked (CRC) and inflated with zlib, and the rows unfiltered in compiled code — about
half of ``cv2.imdecode``'s cost for a 160 × 120 Lepton frame, which flame-fit decodes twice per
frame.

Only the plain case is taken: any other chunk, an interlaced or non-16-bit-grey image, a bad CRC,
too little or too much image data, an unknown filter — anything unusual — returns None and the
caller decodes with OpenCV (libpng), which keeps the last word on what is readable. On the plain
case the result equals libpng's, pixel for pixel (the PNG filters are exact byte arithmetic).
"""

from __future__ import annotations

import zlib

import numpy as np
from numpy.typing import NDArray

from flamectl.flame.frame_jit import JitModule

_J = JitModule(globals())

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# chunks that do not change a 16-bit greyscale image as OpenCV reads it (IMREAD_UNCHANGED)
_HARMLESS = {b"tEXt", b"zTXt", b"iTXt", b"tIME", b"pHYs"}


@_J.jit
def _unfilter(data: NDArray[np.uint8], height: int, stride: int, bpp: int) -> bool:
    """Undo the PNG row filters in place (rows of 1 filter byte + ``stride`` bytes); False on an
    unknown filter type."""
    for r in range(height):
        row = r * (stride + 1)
        kind = data[row]
        cur = row + 1
        prev = cur - (stride + 1)
        if kind == 0:
            continue
        if kind == 1:  # Sub
            for i in range(bpp, stride):
                data[cur + i] = (data[cur + i] + data[cur + i - bpp]) & 0xFF
        elif kind == 2:  # Up
            if r > 0:
                for i in range(stride):
                    data[cur + i] = (data[cur + i] + data[prev + i]) & 0xFF
        elif kind == 3:  # Average
            for i in range(stride):
                a = np.int32(data[cur + i - bpp]) if i >= bpp else np.int32(0)
                b = np.int32(data[prev + i]) if r > 0 else np.int32(0)
                data[cur + i] = (np.int32(data[cur + i]) + (a + b) // 2) & 0xFF
        elif kind == 4:  # Paeth
            for i in range(stride):
                a = np.int32(data[cur + i - bpp]) if i >= bpp else np.int32(0)
                b = np.int32(data[prev + i]) if r > 0 else np.int32(0)
                c = np.int32(data[prev + i - bpp]) if (r > 0 and i >= bpp) else np.int32(0)
                p = a + b - c
                pa = abs(p - a)
                pb = abs(p - b)
                pc = abs(p - c)
                if pa <= pb and pa <= pc:
                    pred = a
                elif pb <= pc:
                    pred = b
                else:
                    pred = c
                data[cur + i] = (np.int32(data[cur + i]) + pred) & 0xFF
        else:
            return False
    return True


def decode_gray16(buf: bytes) -> NDArray[np.uint16] | None:
    """The (height, width) uint16 image of a plain 16-bit greyscale PNG ``buf``, or None (not
    the plain case, or no compiled code: decode it with OpenCV)."""
    if not _J.available() or not buf.startswith(_SIGNATURE):
        return None
    pos = 8
    n = len(buf)
    idat: list[bytes] = []
    width = height = 0
    seen_end = False
    first = True
    while pos + 12 <= n:
        length = int.from_bytes(buf[pos : pos + 4], "big")
        kind = buf[pos + 4 : pos + 8]
        end = pos + 12 + length
        if end > n:
            return None
        body = buf[pos + 8 : pos + 8 + length]
        if zlib.crc32(body, zlib.crc32(kind)) != int.from_bytes(buf[end - 4 : end], "big"):
            return None
        if first:
            if kind != b"IHDR" or length != 13:
                return None
            width = int.from_bytes(body[0:4], "big")
            height = int.from_bytes(body[4:8], "big")
            # bit depth 16, colour type 0 (grey), compression 0, filter 0, no interlace
            if body[8:13] != b"\x10\x00\x00\x00\x00" or width < 1 or height < 1:
                return None
            first = False
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            seen_end = True
            break
        elif kind not in _HARMLESS:
            return None
        pos = end
    if not seen_end or not idat:
        return None
    stride = 2 * width
    expect = height * (stride + 1)
    try:
        d = zlib.decompressobj()
        raw = d.decompress(b"".join(idat), expect + 1)
        if len(raw) != expect or d.unconsumed_tail or not d.eof:
            return None
    except zlib.error:
        return None
    data = np.frombuffer(raw, dtype=np.uint8).copy()
    if not _unfilter(data, height, stride, 2):
        return None
    rows = data.reshape(height, stride + 1)[:, 1:]
    return np.ascontiguousarray(rows).view(">u2").astype(np.uint16)


def warm_up() -> None:
    """Compile (or load from numba's disk cache) the unfilter kernel now."""
    if _J.available():
        _unfilter(np.zeros(5, dtype=np.uint8), 1, 4, 2)
