"""A compiled decoder of the one PNG layout a radiometric thermal image has: 16-bit greyscale,
not interlaced (:func:`decode_kelvin`); anything else is left to OpenCV.

Why: OpenCV's ``imdecode`` spends about as long again as the inflate itself (libpng's set-up,
row callbacks, byte swaps), and the conversion to Kelvin is a second pass; here the chunks are
walked in Python, inflated by :mod:`zlib` and the rows unfiltered straight into Kelvin in one
compiled pass. The result is bit for bit OpenCV's image times the scale in float32 (every step is
integer arithmetic, then one float32 product). Only a process that has numba loaded already (a
flame fit) takes this path: a command that reads a few images does not pay numba's start-up for
it.

Every irregularity (a bad chunk CRC, a truncated stream, the wrong length, an unknown filter
type) returns None, and the caller decodes with OpenCV, whose error it reports as before.
"""

from __future__ import annotations

import os
import sys
import zlib
from typing import Any

import numpy as np
from numpy.typing import NDArray

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_ENABLED = os.environ.get("FLAMECTL_NO_JIT", "") in ("", "0")
_kernels: list[Any] = []  # the compiled kernel once set up; [None] when unusable


def _paeth(x: int, a: int, b: int, c: int) -> int:
    """The Paeth-filtered byte ``x`` restored from its left ``a``, up ``b`` and up-left ``c``
    (the specification's predictor, ties to a, then b), as selects rather than branches."""
    pa = abs(b - c)  # |p - a| with p = a + b - c
    pb = abs(a - c)
    pc = abs(a + b - 2 * c)
    t = b if pb <= pc else c
    tp = pb if pb <= pc else pc
    return (x + (a if pa <= tp else t)) & 255


def _unfilter_kelvin(
    raw: NDArray[np.uint8], height: int, width: int, scale: np.float32, out: NDArray[np.float32]
) -> bool:
    """Undo the PNG row filters of ``raw`` (``height`` rows of a filter byte and 2 ``width``
    big-endian bytes) into ``out`` (height, width) as count × ``scale``; False on an unknown
    filter type. Byte arithmetic is modulo 256, as the PNG specification defines it; a pixel's
    two bytes are two independent chains (the filters look 2 bytes back)."""
    stride = 2 * width
    prev = np.zeros(stride, dtype=np.int64)
    cur = np.zeros(stride, dtype=np.int64)
    for y in range(height):
        src = y * (stride + 1) + 1
        ft = raw[src - 1]
        if ft > 4:
            return False
        a0 = 0  # the bytes of the pixel to the left (0 left of the first), and the one above it
        a1 = 0
        c0 = 0
        c1 = 0
        for j in range(width):
            i = 2 * j
            x0 = int(raw[src + i])
            x1 = int(raw[src + i + 1])
            b0 = int(prev[i])
            b1 = int(prev[i + 1])
            if ft == 1:
                x0 = (x0 + a0) & 255
                x1 = (x1 + a1) & 255
            elif ft == 2:
                x0 = (x0 + b0) & 255
                x1 = (x1 + b1) & 255
            elif ft == 3:
                x0 = (x0 + ((a0 + b0) >> 1)) & 255
                x1 = (x1 + ((a1 + b1) >> 1)) & 255
            elif ft == 4:
                x0 = _paeth(x0, a0, b0, c0)
                x1 = _paeth(x1, a1, b1, c1)
            cur[i] = x0
            cur[i + 1] = x1
            out[y, j] = np.float32(x0 * 256 + x1) * scale
            a0 = x0
            a1 = x1
            c0 = b0
            c1 = b1
        prev, cur = cur, prev
    return True


def _kernel() -> Any:
    """The compiled :func:`_unfilter_kelvin`, or None (no numba in this process, or unusable)."""
    if _kernels:
        return _kernels[0]
    if not _ENABLED or "numba" not in sys.modules:
        return None  # not yet: a later call may find numba loaded
    from flamectl.flame.jit import JitModule  # numba is loaded: the flame package is in use

    mod = JitModule(globals())
    mod.jit(_paeth)
    mod.jit(_unfilter_kelvin)
    _kernels.append(globals()["_unfilter_kelvin"] if mod.available() else None)
    return _kernels[0]


def decode_kelvin(
    data: bytes, height: int, width: int, scale_K: float
) -> NDArray[np.float32] | None:
    """Kelvin (height, width) float32 of the PNG ``data`` whose IHDR says 16-bit greyscale of
    ``width`` x ``height``, or None: no compiled kernel, another layout (interlaced), or anything
    irregular — the caller then decodes with OpenCV."""
    kernel = _kernel()
    if kernel is None or data[:8] != _SIGNATURE:
        return None
    view = memoryview(data)
    pos = 8
    n = len(data)
    parts: list[memoryview] = []
    ended = False
    while pos + 12 <= n:
        length = int.from_bytes(view[pos : pos + 4], "big")
        end = pos + 12 + length
        if end > n:
            return None
        kind = bytes(view[pos + 4 : pos + 8])
        crc = int.from_bytes(view[end - 4 : end], "big")
        if zlib.crc32(view[pos + 4 : end - 4]) != crc:
            return None
        if kind == b"IHDR":
            hdr = view[pos + 8 : end - 4]
            # 16-bit, greyscale, deflate, filter method 0, not interlaced
            if length != 13 or bytes(hdr[8:13]) != b"\x10\x00\x00\x00\x00":
                return None
            if (
                int.from_bytes(hdr[0:4], "big") != width
                or int.from_bytes(hdr[4:8], "big") != height
            ):
                return None
        elif kind == b"IDAT":
            parts.append(view[pos + 8 : end - 4])
        elif kind == b"IEND":
            ended = True
            break
        pos = end
    if not ended or not parts:
        return None
    expect = height * (2 * width + 1)
    try:
        d = zlib.decompressobj()
        raw = d.decompress(b"".join(parts), expect)
        if len(raw) != expect or d.unconsumed_tail or not d.eof:
            return None
    except zlib.error:
        return None
    out = np.empty((height, width), dtype=np.float32)
    ok = kernel(np.frombuffer(raw, dtype=np.uint8), height, width, np.float32(scale_K), out)
    return out if ok else None
