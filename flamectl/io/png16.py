"""A fast decoder for the one PNG layout thermal frames use: 16-bit greyscale, not interlaced.

OpenCV's decoder (libpng) spends ~0.45 ms on a 160 × 120 Lepton frame, twice per frame pair —
more than a tenth of the fit's budget; most of it is libpng's byte-wise filter reversal. Here the
zlib stream is inflated by the standard library and the five PNG row filters (PNG spec §9,
"Filtering"; Paeth as §9.4) are undone in one compiled pass (:mod:`.png16` kernels, lazily
compiled like :mod:`flamectl.flame.jit`'s).

:func:`decode_gray16` decodes only what it fully checks — signature, IHDR (bit depth 16, colour
type 0, methods 0, no interlace), every chunk's CRC, the inflated length — and returns None for
anything else (another layout, a bad CRC, a truncated file, no numba): the caller then decodes
with OpenCV as before, so every error message and every other PNG stays OpenCV's.
"""

from __future__ import annotations

import zlib

import numpy as np
from numpy.typing import NDArray

from flamectl.flame.jit import JitModule

_J = JitModule(globals())
_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@_J.jit
def unfilter_gray16(raw: NDArray[np.uint8], height: int, width: int) -> NDArray[np.uint16]:
    """The image (height, width) of inflated PNG scanlines ``raw`` (height · (1 + 2·width),),
    each a filter-type byte then big-endian 16-bit samples (2 bytes per pixel: the filters'
    ``bpp``). Returns an empty (0, 0) array on an unknown filter type."""
    stride = 2 * width
    buf = np.zeros((height + 1, stride), dtype=np.int32)  # row 0: the zero row above the image
    for r in range(height):
        base = r * (stride + 1) + 1
        ftype = raw[base - 1]
        cur = buf[r + 1]
        up = buf[r]
        if ftype == 0:
            for i in range(stride):
                cur[i] = raw[base + i]
        elif ftype == 1:  # Sub
            for i in range(stride):
                a = cur[i - 2] if i >= 2 else 0
                cur[i] = (raw[base + i] + a) & 0xFF
        elif ftype == 2:  # Up
            for i in range(stride):
                cur[i] = (raw[base + i] + up[i]) & 0xFF
        elif ftype == 3:  # Average
            for i in range(stride):
                a = cur[i - 2] if i >= 2 else 0
                cur[i] = (raw[base + i] + ((a + up[i]) >> 1)) & 0xFF
        elif ftype == 4:  # Paeth
            for i in range(stride):
                b = up[i]
                if i >= 2:
                    a = cur[i - 2]
                    c = up[i - 2]
                else:
                    a = 0
                    c = 0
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
                cur[i] = (raw[base + i] + pred) & 0xFF
        else:
            return np.empty((0, 0), dtype=np.uint16)
    out = np.empty((height, width), dtype=np.uint16)
    for r in range(height):
        row = buf[r + 1]
        for j in range(width):
            out[r, j] = (row[2 * j] << 8) | row[2 * j + 1]
    return out


def decode_gray16(data: bytes) -> NDArray[np.uint16] | None:
    """The 16-bit greyscale image (height, width) of the PNG file ``data``, or None if it is not
    exactly that layout, fails a check, or the compiled kernel is unavailable (see the module
    docstring: the caller falls back to OpenCV)."""
    if not _J.available() or data[:8] != _SIGNATURE:
        return None
    n = len(data)
    pos = 8
    idat: list[bytes] = []
    width = height = 0
    seen_ihdr = seen_iend = False
    while pos + 12 <= n:
        length = int.from_bytes(data[pos : pos + 4], "big")
        end = pos + 12 + length
        if end > n:
            return None  # truncated
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        crc = int.from_bytes(data[pos + 8 + length : end], "big")
        if zlib.crc32(body, zlib.crc32(kind)) != crc:
            return None
        if not seen_ihdr:
            # IHDR: width, height, bit depth 16, colour type 0, compression 0, filter 0, interlace 0
            if kind != b"IHDR" or length != 13 or body[8:13] != b"\x10\x00\x00\x00\x00":
                return None
            width = int.from_bytes(body[0:4], "big")
            height = int.from_bytes(body[4:8], "big")
            seen_ihdr = True
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            seen_iend = True
            break
        elif kind[0] & 0x20 == 0:  # an unknown critical chunk (PLTE has no place here either)
            return None
        pos = end
    if not (seen_iend and idat and width > 0 and height > 0):
        return None
    expect = height * (1 + 2 * width)
    try:
        d = zlib.decompressobj()
        raw = d.decompress(b"".join(idat), expect + 1)
    except zlib.error:
        return None
    if len(raw) != expect or not d.eof:
        return None
    img: NDArray[np.uint16] = unfilter_gray16(np.frombuffer(raw, dtype=np.uint8), height, width)
    if img.shape != (height, width):
        return None
    return img
