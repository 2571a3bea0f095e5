"""Compiled helpers of one frame's fit outside the search: the observation's prefix-count tables
(:meth:`.viewset.ViewSet.table`), the thin-plate covariance (:func:`.width.thin_plate`) and the
triangular solves of its Cholesky factor (:mod:`.width`, without scipy.linalg's per-call checks).

Each replaces a chain of numpy calls (temporaries of the raster's or the N × N matrix's size) by
one pass. Same results: the tables are integer counts (exact in float64), the covariance the same
elementwise formula. Compiled lazily and cached on disk like :mod:`.tube_jit`; when numba is
missing or ``FLAMECTL_NO_JIT=1``, :func:`available` is False and the callers keep their numpy path.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from flamectl.flame.jit import JitModule

Array = NDArray[np.float64]
F = TypeVar("F", bound=Callable[..., Any])

_J = JitModule(globals())
_jit = _J.jit


def available() -> bool:
    """Whether this module's helpers are compiled."""
    return _J.available()


@_jit
def count_table(pix: NDArray[np.int64], mask: NDArray[np.bool_], size: int) -> Array:
    """Prefix sums (size + 1,) of how many true ``mask`` pixels (M,) read each flat raster index
    (``pix`` (M,): the flat index each real pixel reads)."""
    out = np.zeros(size + 1)
    for p in range(pix.size):
        if mask[p]:
            out[pix[p] + 1] += 1.0
    acc = np.int64(0)  # whole counts: an integer running sum is the same table (see count_tables)
    for i in range(1, size + 1):
        acc += np.int64(out[i])
        out[i] = acc
    return out


@_jit
def count_tables(pix: NDArray[np.int64], masks: NDArray[np.bool_], size: int) -> Array:
    """:func:`count_table` of each row of ``masks`` (T, M) into one (T, size + 1) array: one
    allocation and one pass over the pixel index for all of a frame's tables."""
    T = masks.shape[0]
    # whole counts in int32 (exact, and the same table once summed): an integer add of the
    # 0/1 mask value has no branch and no float add's latency (322 → 123 µs on 2 × 19,200 px)
    cnt = np.zeros((T, size + 1), dtype=np.int32)
    for t in range(T):  # table by table: each pass reads one mask row and writes one table row
        c = cnt[t]
        m = masks[t]
        for p in range(pix.size):
            c[pix[p] + 1] += m[p]
    out = np.empty((T, size + 1))
    for t in range(T):
        c = cnt[t]
        row = out[t]
        row[0] = 0.0
        acc = np.int64(0)
        for i in range(1, size + 1):
            acc += c[i]
            row[i] = acc
    return out


@_jit
def label_areas(labels: NDArray[np.int32], n: int) -> NDArray[np.int64]:
    """Pixel count (n,) of each label 0..n-1 of a label image (H, W): ``np.bincount`` of it,
    without its cast of the whole image to intp."""
    out = np.zeros(n, dtype=np.int64)
    h, w = labels.shape
    for r in range(h):
        for c in range(w):
            out[labels[r, c]] += 1
    return out


@_jit
def mask_sums(mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    """(pixel count, Σ u, Σ v) of a mask (H, W) (u the column, v the row): whole numbers, the
    mean pixel of ``np.nonzero``'s indices once divided."""
    out = np.zeros(3, dtype=np.int64)
    h, w = mask.shape
    for r in range(h):
        n_row = 0
        s_row = 0
        for c in range(w):
            if mask[r, c]:
                n_row += 1
                s_row += c
        out[0] += n_row
        out[1] += s_row
        out[2] += n_row * r
    return out


@_jit
def thin_plate_matrix(a: Array, b: Array, R: float, var: float) -> Array:
    """``var · (2d³ − 3Rd² + R³) / R³`` with ``d = min(|a_i − b_j|, R)``, shape (N, M)."""
    out = np.empty((a.size, b.size))
    R3 = R**3
    for i in range(a.size):
        for j in range(b.size):
            d = min(abs(a[i] - b[j]), R)
            d2 = d * d
            out[i, j] = var * (2.0 * (d2 * d) - 3.0 * R * d2 + R3) / R3
    return out


@_jit
def fill_convex(
    vertices: Array, counts: NDArray[np.int64], height: int, width: int
) -> NDArray[np.bool_]:
    """:func:`.raster.fill_polygons` on an empty (height, width) raster: the polygons (clockwise,
    concatenated ``vertices`` (M, 2), ``counts`` (P,)) scan-converted with the same half-open
    pixel-centre rule and the same float operations as :func:`.raster.scan_events`."""
    stride = width + 1
    n = height * stride
    cov = np.zeros(n + 1, dtype=np.int32)  # ±1 per edge row: small; half the memory to clear
    h = float(height)
    w = float(width)
    start = 0
    for p in range(counts.size):
        m = counts[p]
        for i in range(m):
            j = start + i
            k = start + (i + 1) % m
            x0 = vertices[j, 0]
            y0 = vertices[j, 1]
            ya = min(max(math.ceil(y0), 0.0), h)
            yb = min(max(math.ceil(vertices[k, 1]), 0.0), h)
            c = int(yb - ya)
            if c == 0:
                continue
            sgn = -1 if c > 0 else 1
            dy = vertices[k, 1] - y0
            slope = (vertices[k, 0] - x0) / (dy + (1.0 if dy == 0.0 else 0.0))
            icpt = x0 - slope * y0
            r0 = min(ya, yb)
            for r in range(abs(c)):
                row = r0 + r
                x = slope * row
                x += icpt
                x = min(max(math.ceil(x), 0.0), w)
                x += row * stride
                cov[int(x)] += sgn
        start += m
    out = np.zeros((height, width), dtype=np.bool_)
    acc = 0
    q = 0
    for row in range(height):  # row by row: the flat index q = row · stride + col, no division
        for col in range(width):
            acc += cov[q]
            q += 1
            out[row, col] = acc > 0
        acc += cov[q]  # the padding column (col == width): counted, not a pixel
        q += 1
    return out


@_jit
def solve_upper_t(U: Array, B: Array) -> Array:
    """X (N, M) with ``Uᵀ X = B`` for an upper-triangular ``U`` (N, N) (forward substitution;
    only U's upper triangle is read)."""
    n, m = U.shape[0], B.shape[1]
    X = np.empty_like(B)
    acc = np.empty(m)
    # the columns side by side: each column's sum runs in the same order as one column alone
    # (j = 0, 1, …), so X is the same, but the m independent chains pipeline (and vectorise)
    # instead of one add's latency per term
    for i in range(n):
        for c in range(m):
            acc[c] = B[i, c]
        for j in range(i):
            u = U[j, i]
            for c in range(m):
                acc[c] -= u * X[j, c]
        d = U[i, i]
        for c in range(m):
            X[i, c] = acc[c] / d
    return X


@_jit
def solve_upper(U: Array, B: Array) -> Array:
    """X (N, M) with ``U X = B`` for an upper-triangular ``U`` (N, N) (back substitution)."""
    n, m = U.shape[0], B.shape[1]
    X = np.empty_like(B)
    acc = np.empty(m)
    for i in range(n - 1, -1, -1):  # the columns side by side, as in solve_upper_t
        for c in range(m):
            acc[c] = B[i, c]
        for j in range(i + 1, n):
            u = U[i, j]
            for c in range(m):
                acc[c] -= u * X[j, c]
        d = U[i, i]
        for c in range(m):
            X[i, c] = acc[c] / d
    return X


def warm_up() -> None:
    """Compile (or load from the disk cache) every helper now (see :func:`.tube_jit.warm_up`)."""
    if available():
        pix = np.zeros(2, dtype=np.int64)
        pix.flags.writeable = False  # the cached pixel index, as viewset.py passes it
        count_table(pix, np.ones(2, dtype=np.bool_), 3)
        count_tables(pix, np.ones((2, 2), dtype=np.bool_), 3)
        thin_plate_matrix(np.zeros(2), np.ones(3), 1.25, 1.0)
        label_areas(np.zeros((2, 2), dtype=np.int32), 1)
        mask_sums(np.ones((2, 2), dtype=np.bool_))
        tri = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
        fill_convex(tri, np.array([3], dtype=np.int64), 3, 3)
        U = np.eye(2)
        U.flags.writeable = False  # the factor as width.py passes it
        solve_upper_t(U, np.ones((2, 1)))
        solve_upper(U, np.ones((2, 1)))
