"""The search's hot loop compiled: score many candidate tubes against the views in one call.

:func:`score` does, per candidate, exactly what :func:`.outline.tube_runs` followed by
:meth:`.objective.SumIoU.score_events` does — project every ball's outline (the equal-area 12-gon
of grazing rays) and the first segment's cut disk into each view's ideal-pinhole raster, take the
convex hull of each piece, scan-convert it with the half-open pixel-centre rule, form the union
per raster row and sum the observation's prefix tables over it — but without numpy's per-call
overhead (the search scores ~120 candidates per frame, a few at a time). Hulls here are exact
(Andrew's monotone chain on float64 vertices); the numpy batch path's are support-point
approximations, so the two agree to within a few boundary pixels.

The kernels are compiled by numba on first use and cached on disk (``cache=True``); if numba is
not installed (or ``FLAMECTL_NO_JIT=1``), :func:`available` is False and the search uses the
numpy path in :mod:`.tube`.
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
_KERNELS = _J.kernels  # name → Python function, compiled on first use


# the constants of .tube (duplicated as literals: compiled code reads globals at compile time)
_M = 12  # outline points per ball
_AREA = math.sqrt(2 * math.pi / (_M * math.sin(2 * math.pi / _M)))
_MIN_RAY_Z = 1e-3
_NEAR_M = 1e-3
_CLIP = 1e6
_PHI = np.linspace(0.0, 2 * np.pi, _M, endpoint=False)
_COS = np.cos(_PHI)
_SIN = np.sin(_PHI)


def _read_only(a: Array) -> Array:
    a.setflags(write=False)
    return a


_NO_CLOTHOID = (
    np.zeros(2),
    np.zeros(2),
    np.ones(2),
    _read_only(np.zeros((2, 1))),
    _read_only(np.zeros((2, 1))),
    1.0,
)
"""The clothoid's slots of the problem tuple for the other families (never read); its fraction
tables are read-only, as :func:`.clothoid.fraction_table`'s cached ones: one kernel signature."""


def available() -> bool:
    """Whether the compiled scorer is in use (the first call imports numba and sets it up)."""
    return _J.available()


def warm_up() -> float:
    """Compile (or load from numba's on-disk cache) every kernel now; returns the seconds taken.

    The first call otherwise pays it (~4 s compiling, ~0.3 s from the cache) while holding the
    GIL: a mission calls this before the torch is lit, so no fit stalls the safety heartbeat."""
    import time

    t0 = time.perf_counter()
    if available():
        c = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, 0.1]]])
        r = np.array([[0.01, 0.01]])
        Rs = np.eye(3)[None]
        ts = np.array([[0.0, 0.0, 0.5]])
        f2 = np.array([[100.0, 100.0]])
        one = np.array([10], dtype=np.int64)
        base = np.array([0, 110], dtype=np.int64)
        tab = np.zeros((2, 111))
        sums = tube_sums(
            c,
            r,
            Rs,
            ts,
            f2,
            f2 / 20,
            one,
            one,
            base,
            11,
            tab[0],
            tab[1],
            _COS,
            _SIN,
            np.zeros(110, dtype=np.uint8),
        )
        _sum_iou(sums, np.ones(1))
        # the compiled search, with the argument types flame/search_jit.py passes
        u = np.linspace(0.0, 1.0, 3)
        P = (
            np.array([5.0, 100.0, 5.0, 100.0, 0.002, 0.15, 0.03, 1.5]),
            np.eye(3),
            np.array([0.0, 0.0, -0.5]),
            u,
            np.full((3, 2), 0.5),
            0,
            Rs,
            ts,
            f2,
            f2 / 20,
            one,
            one,
            base,
            11,
            tab[0],
            tab[1],
            np.ones(1),
            _COS,
            _SIN,
            *_NO_CLOTHOID,
        )
        x = np.array([5.0, 5.0, 0.6, -4.0, -4.0])
        search(SCORE, x, 0.0, x, x, 0, x, x[None], P)
        search(SPREAD, x, 1.0, np.ones(3), np.array([0.02, 1e-4]), 0, x, x[None], P)
        for op in (SIMPLEX, COMPASS):
            search(op, x, 0.0, np.ones(5), np.ones(5), 3, np.zeros(5), np.eye(5), P)
        from flamectl.flame import frame_jit, surface_jit  # the frame's other compiled helpers

        frame_jit.warm_up()
        surface_jit.warm_up()
    return time.perf_counter() - t0


@_jit
def _push(hx: Array, hy: Array, m: int, lo: int, x: float, y: float) -> int:
    """Append (x, y) to the chain ``hx[:m], hy[:m]``, first dropping the vertices (down to ``lo``
    kept) that would not make a strict left turn; returns the new length."""
    while m >= lo and (
        (hx[m - 1] - hx[m - 2]) * (y - hy[m - 2]) - (hy[m - 1] - hy[m - 2]) * (x - hx[m - 2]) <= 0.0
    ):
        m -= 1
    hx[m] = x
    hy[m] = y
    return m + 1


@_jit
def _hull(px: Array, py: Array, n: int, hx: Array, hy: Array, idx: NDArray[np.int64]) -> int:
    """Convex hull of the first ``n`` points (Andrew's monotone chain), written to ``hx, hy`` in
    positive-area order (clockwise as seen in an image, y down); returns the vertex count."""
    for i in range(n):  # insertion sort by (x, y)
        idx[i] = i
    for i in range(1, n):
        j = i
        k = idx[i]
        while j > 0 and (
            px[idx[j - 1]] > px[k] or (px[idx[j - 1]] == px[k] and py[idx[j - 1]] > py[k])
        ):
            idx[j] = idx[j - 1]
            j -= 1
        idx[j] = k
    m = 0
    for t in range(n):  # lower chain
        m = _push(hx, hy, m, 2, px[idx[t]], py[idx[t]])
    lo = m + 1
    for t in range(n - 2, -1, -1):  # upper chain
        m = _push(hx, hy, m, lo, px[idx[t]], py[idx[t]])
    return m - 1 if m > 1 else m


@_jit
def _chain(sx: Array, sy: Array, n: int, hx: Array, hy: Array) -> int:
    """:func:`_hull` of ``n`` points already sorted by (x, y): the same chain, vertex for vertex."""
    m = 0
    for t in range(n):  # lower chain
        m = _push(hx, hy, m, 2, sx[t], sy[t])
    lo = m + 1
    for t in range(n - 2, -1, -1):  # upper chain
        m = _push(hx, hy, m, lo, sx[t], sy[t])
    return m - 1 if m > 1 else m


@_jit
def _sort_xy(px: Array, py: Array, sx: Array, sy: Array) -> None:
    """``px, py`` sorted by (x, y) into ``sx, sy`` (insertion sort: 12 points, nearly cyclic)."""
    n = px.size
    for i in range(n):
        x = px[i]
        y = py[i]
        j = i
        while j > 0 and (sx[j - 1] > x or (sx[j - 1] == x and sy[j - 1] > y)):
            sx[j] = sx[j - 1]
            sy[j] = sy[j - 1]
            j -= 1
        sx[j] = x
        sy[j] = y


@_jit
def _merge_xy(ax: Array, ay: Array, bx: Array, by: Array, sx: Array, sy: Array) -> int:
    """The (x, y)-sorted ``a`` and ``b`` merged into ``sx, sy``; returns the count. The merged
    sequence is the one sorting their union gives (equal keys are equal points), so
    :func:`_chain` on it equals :func:`_hull` on the union."""
    na = ax.size
    nb = bx.size
    i = 0
    j = 0
    t = 0
    while i < na and j < nb:
        if bx[j] < ax[i] or (bx[j] == ax[i] and by[j] < ay[i]):
            sx[t] = bx[j]
            sy[t] = by[j]
            j += 1
        else:
            sx[t] = ax[i]
            sy[t] = ay[i]
            i += 1
        t += 1
    while i < na:
        sx[t] = ax[i]
        sy[t] = ay[i]
        i += 1
        t += 1
    while j < nb:
        sx[t] = bx[j]
        sy[t] = by[j]
        j += 1
        t += 1
    return t


@_jit
def _scan(
    hx: Array,
    hy: Array,
    m: int,
    height: int,
    width: int,
    row_lo: NDArray[np.int64],
    row_hi: NDArray[np.int64],
    cnt: NDArray[np.int64],
    span_s: NDArray[np.int64],
    span_e: NDArray[np.int64],
    rng: NDArray[np.int64],
) -> None:
    """Add the runs of a convex polygon (``m`` vertices, positive-area order) to the per-row span
    lists: row y is covered iff y_min <= y < y_max, column x iff x_left <= x < x_right (the rule
    of :func:`.raster.scan_events`). ``rng`` (2,) is widened to the rows touched."""
    if m < 3:
        return
    fh = float(height)
    fw = float(width)
    top = fh
    bot = 0.0
    for i in range(m):
        y = min(max(np.ceil(hy[i]), 0.0), fh)
        top = min(top, y)
        bot = max(bot, y)
    r_top = int(top)
    r_bot = int(bot)
    if r_bot <= r_top:
        return
    for r in range(r_top, r_bot):
        row_lo[r] = width
        row_hi[r] = 0
    for i in range(m):
        j = i + 1 if i + 1 < m else 0
        x0, y0, x1, y1 = hx[i], hy[i], hx[j], hy[j]
        ya = min(max(np.ceil(y0), 0.0), fh)
        yb = min(max(np.ceil(y1), 0.0), fh)
        if ya == yb:
            continue
        slope = (x1 - x0) / (y1 - y0)
        icpt = x0 - slope * y0
        down = yb > ya  # the right boundary (runs end) of a positive-area polygon, y down
        for r in range(int(min(ya, yb)), int(max(ya, yb))):
            x = int(min(max(np.ceil(slope * r + icpt), 0.0), fw))
            if down:
                row_hi[r] = x
            else:
                row_lo[r] = x
    for r in range(r_top, r_bot):
        if row_hi[r] > row_lo[r]:
            c = cnt[r]
            span_s[r, c] = row_lo[r]
            span_e[r, c] = row_hi[r]
            cnt[r] = c + 1
    if r_top < rng[0]:
        rng[0] = r_top
    if r_bot > rng[1]:
        rng[1] = r_bot


@_jit
def _union_sum(
    cnt: NDArray[np.int64],
    span_s: NDArray[np.int64],
    span_e: NDArray[np.int64],
    r0: int,
    r1: int,
    base: int,
    stride: int,
    t_obs: Array,
    t_val: Array,
    fill: NDArray[np.uint8],
) -> tuple[float, float]:
    """Sums of the two prefix tables over the union of the rows' spans (rows r0..r1-1), and the
    union set to 1 in ``fill`` unless it is empty; resets the rows' span counts."""
    do_fill = fill.size > 0
    inter = 0.0
    rend = 0.0
    for r in range(r0, r1):
        c = cnt[r]
        if c == 0:
            continue
        for i in range(1, c):  # insertion sort by start
            s = span_s[r, i]
            e = span_e[r, i]
            j = i
            while j > 0 and span_s[r, j - 1] > s:
                span_s[r, j] = span_s[r, j - 1]
                span_e[r, j] = span_e[r, j - 1]
                j -= 1
            span_s[r, j] = s
            span_e[r, j] = e
        off = base + r * stride
        a = span_s[r, 0]
        b = span_e[r, 0]
        for i in range(1, c + 1):
            if i < c and span_s[r, i] <= b:
                if span_e[r, i] > b:
                    b = span_e[r, i]
                continue
            inter += t_obs[off + b] - t_obs[off + a]
            rend += t_val[off + b] - t_val[off + a]
            if do_fill:
                fill[off + a : off + b] = 1
            if i < c:
                a = span_s[r, i]
                b = span_e[r, i]
        cnt[r] = 0
    return inter, rend


@_jit
def tube_sums(
    centers: Array,
    radii: Array,
    Rs: Array,
    ts: Array,
    f: Array,
    c: Array,
    heights: NDArray[np.int64],
    widths: NDArray[np.int64],
    flat_base: NDArray[np.int64],
    stride: int,
    t_obs: Array,
    t_val: Array,
    cos_phi: Array,
    sin_phi: Array,
    fill: NDArray[np.uint8],
) -> Array:
    """Sums (K, V, 2) of the prefix tables ``t_obs`` and ``t_val`` (in the ViewSet's flat raster
    index) over each candidate tube's silhouette in each view (``centers`` (K, N, 3) in {H}, m;
    ``radii`` (K, N), m; N >= 2). Views: rotations ``Rs`` (V, 3, 3) and translations ``ts`` (V, 3)
    of T_cam_nozzle, raster focal lengths ``f`` (V, 2) and principal points ``c`` (V, 2), raster
    sizes, ``flat_base`` (V + 1,), ``stride``. A candidate with non-finite input gets −1 sums.
    Unless ``fill`` is empty, the silhouettes are also set to 1 in it (the flat raster (size,);
    meant for K = 1)."""
    K = centers.shape[0]
    N = centers.shape[1]
    V = Rs.shape[0]
    out = np.empty((K, V, 2))
    hmax = 0
    for v in range(V):
        hmax = max(hmax, heights[v])
    n_piece = N  # pieces per view (N - 1 segments) + spare
    cnt = np.zeros(hmax, dtype=np.int64)
    span_s = np.empty((hmax, n_piece), dtype=np.int64)
    span_e = np.empty((hmax, n_piece), dtype=np.int64)
    row_lo = np.zeros(hmax, dtype=np.int64)
    row_hi = np.zeros(hmax, dtype=np.int64)
    rng = np.zeros(2, dtype=np.int64)
    ox = np.empty((N, _M))  # ball outlines in raster coordinates
    oy = np.empty((N, _M))
    sox = np.empty((N, _M))  # the same, sorted by (x, y): each ball serves two pieces
    soy = np.empty((N, _M))
    px = np.empty(3 * _M)
    py = np.empty(3 * _M)
    hx = np.empty(6 * _M + 2)  # a monotone chain holds < 2n points even for degenerate input
    hy = np.empty(6 * _M + 2)
    idx = np.empty(3 * _M, dtype=np.int64)
    for k in range(K):
        finite = True
        for i in range(N):
            if not (math.isfinite(radii[k, i]) and radii[k, i] >= 0.0):
                finite = False
            for j in range(3):
                if not math.isfinite(centers[k, i, j]):
                    finite = False
        if not finite:
            out[k] = -1.0
            continue
        # the first segment's axis and cut (shared by the views)
        a0x = centers[k, 1, 0] - centers[k, 0, 0]
        a0y = centers[k, 1, 1] - centers[k, 0, 1]
        a0z = centers[k, 1, 2] - centers[k, 0, 2]
        seg0 = math.sqrt(a0x * a0x + a0y * a0y + a0z * a0z)
        r0 = radii[k, 0]
        r1 = radii[k, 1]
        cone = False
        rc = r0
        if seg0 > 1e-12:
            a0x /= seg0
            a0y /= seg0
            a0z /= seg0
            if seg0 > abs(r0 - r1):
                sphi = (r0 - r1) / seg0
                if sphi <= 0:
                    rc = r0 / math.sqrt(1.0 - sphi * sphi)
                    cone = True
            if abs(a0x) < 0.9:  # u1 = a0 × x̂
                u1x, u1y, u1z = 0.0, a0z, -a0y
            else:  # u1 = a0 × ŷ
                u1x, u1y, u1z = -a0z, 0.0, a0x
            nu = 1.0 / math.sqrt(u1x * u1x + u1y * u1y + u1z * u1z)
            u1x *= nu
            u1y *= nu
            u1z *= nu
            u2x = a0y * u1z - a0z * u1y
            u2y = a0z * u1x - a0x * u1z
            u2z = a0x * u1y - a0y * u1x
        for v in range(V):
            fx, fy, cx, cy = f[v, 0], f[v, 1], c[v, 0], c[v, 1]
            H = heights[v]
            W = widths[v]
            base = flat_base[v]
            inside = False
            bad = False
            s_0 = 0.0
            ct_0 = 1.0
            ax_0 = 0.0
            ay_0 = 0.0
            az_0 = 0.0
            e1y_0 = 0.0
            e1z_0 = 0.0
            e2x_0 = 0.0
            e2y_0 = 0.0
            e2z_0 = 0.0
            for i in range(N):
                X = centers[k, i, 0]
                Y = centers[k, i, 1]
                Z = centers[k, i, 2]
                Cx = Rs[v, 0, 0] * X + Rs[v, 0, 1] * Y + Rs[v, 0, 2] * Z + ts[v, 0]
                Cy = Rs[v, 1, 0] * X + Rs[v, 1, 1] * Y + Rs[v, 1, 2] * Z + ts[v, 1]
                Cz = Rs[v, 2, 0] * X + Rs[v, 2, 1] * Y + Rs[v, 2, 2] * Z + ts[v, 2]
                d = math.sqrt(Cx * Cx + Cy * Cy + Cz * Cz)
                if not (d > 0.0 and math.isfinite(d)):
                    bad = True
                    break
                st = radii[k, i] / d
                if st >= 1.0 - 1e-9:
                    inside = True
                    break
                ax, ay, az = Cx / d, Cy / d, Cz / d
                ct = math.sqrt(1.0 - st * st)
                ne = st / math.sqrt(ay * ay + az * az + 1e-300)
                e1y = az * ne
                e1z = -ay * ne
                e2x = ay * e1z - az * e1y
                e2y = -ax * e1z
                e2z = ax * e1y
                if i == 0:
                    s_0, ct_0, ax_0, ay_0, az_0 = st, ct, ax, ay, az
                    e1y_0, e1z_0, e2x_0, e2y_0, e2z_0 = e1y, e1z, e2x, e2y, e2z
                for q in range(_M):
                    cq = _AREA * cos_phi[q]
                    sq = _AREA * sin_phi[q]
                    rx = ct * ax + sq * e2x
                    ry = ct * ay + cq * e1y + sq * e2y
                    rz = ct * az + cq * e1z + sq * e2z
                    z = max(rz, _MIN_RAY_Z)
                    ox[i, q] = min(max((fx * rx + cx * rz) / z, -_CLIP), _CLIP)
                    oy[i, q] = min(max((fy * ry + cy * rz) / z, -_CLIP), _CLIP)
                if i >= 1:
                    _sort_xy(ox[i], oy[i], sox[i], soy[i])
            if bad:  # a centre at a camera centre, or non-finite poses
                out[k, :, :] = -1.0
                break
            if inside:  # the camera is in the flame: it sees nothing else
                hi = flat_base[v + 1]
                inter = t_obs[hi] - t_obs[base]
                rend = t_val[hi] - t_val[base]
                if fill.size > 0:
                    fill[base:hi] = 1
            else:
                rng[0] = H
                rng[1] = 0
                if seg0 > 1e-12:  # first piece: cut-disk rim, ball 1, ball 0 in front of the cut
                    n = 0
                    c0x, c0y, c0z = centers[k, 0, 0], centers[k, 0, 1], centers[k, 0, 2]
                    rr = rc * _AREA
                    for q in range(_M):
                        X = c0x + rr * (cos_phi[q] * u1x + sin_phi[q] * u2x)
                        Y = c0y + rr * (cos_phi[q] * u1y + sin_phi[q] * u2y)
                        Z = c0z + rr * (cos_phi[q] * u1z + sin_phi[q] * u2z)
                        Cx = Rs[v, 0, 0] * X + Rs[v, 0, 1] * Y + Rs[v, 0, 2] * Z + ts[v, 0]
                        Cy = Rs[v, 1, 0] * X + Rs[v, 1, 1] * Y + Rs[v, 1, 2] * Z + ts[v, 1]
                        Cz = Rs[v, 2, 0] * X + Rs[v, 2, 1] * Y + Rs[v, 2, 2] * Z + ts[v, 2]
                        z = max(Cz, _NEAR_M)
                        px[n] = min(max((fx * Cx + cx * Cz) / z, -_CLIP), _CLIP)
                        py[n] = min(max((fy * Cy + cy * Cz) / z, -_CLIP), _CLIP)
                        n += 1
                    for q in range(_M):
                        px[n] = ox[1, q]
                        py[n] = oy[1, q]
                        n += 1
                    if not cone:
                        b0x = Rs[v, 0, 0] * a0x + Rs[v, 0, 1] * a0y + Rs[v, 0, 2] * a0z
                        b0y = Rs[v, 1, 0] * a0x + Rs[v, 1, 1] * a0y + Rs[v, 1, 2] * a0z
                        b0z = Rs[v, 2, 0] * a0x + Rs[v, 2, 1] * a0y + Rs[v, 2, 2] * a0z
                        sdiv = s_0 if s_0 > 0 else 1.0
                        lim = s_0 * (ax_0 * b0x + ay_0 * b0y + az_0 * b0z)
                        for q in range(_M):
                            gx = (sin_phi[q] * e2x_0) / sdiv
                            gy = (cos_phi[q] * e1y_0 + sin_phi[q] * e2y_0) / sdiv
                            gz = (cos_phi[q] * e1z_0 + sin_phi[q] * e2z_0) / sdiv
                            if (gx * b0x + gy * b0y + gz * b0z) * ct_0 >= lim:
                                px[n] = ox[0, q]
                                py[n] = oy[0, q]
                                n += 1
                    m = _hull(px, py, n, hx, hy, idx)
                    _scan(hx, hy, m, H, W, row_lo, row_hi, cnt, span_s, span_e, rng)
                for i in range(1, N - 1):
                    n2 = _merge_xy(sox[i], soy[i], sox[i + 1], soy[i + 1], px, py)
                    m = _chain(px, py, n2, hx, hy)
                    _scan(hx, hy, m, H, W, row_lo, row_hi, cnt, span_s, span_e, rng)
                inter, rend = _union_sum(
                    cnt, span_s, span_e, rng[0], rng[1], base, stride, t_obs, t_val, fill
                )
            out[k, v, 0] = inter
            out[k, v, 1] = rend
    return out


@_jit
def _sum_iou(sums: Array, n_obs: Array) -> Array:
    """Σ_views IoU from :func:`tube_sums` of (flame, valid) tables; −1 for rejected candidates."""
    K = sums.shape[0]
    out = np.empty(K)
    for k in range(K):
        if sums[k, 0, 1] < 0:
            out[k] = -1.0
            continue
        total = 0.0
        for v in range(sums.shape[1]):
            inter = sums[k, v, 0]
            union = n_obs[v] + sums[k, v, 1] - inter
            if union > 0:
                total += inter / union
        out[k] = total
    return out


# --- the search of one frame, compiled (flame/search_jit.py builds the problem tuple ``P``) ---
#
# ``P`` = (prm, R_H_side, o_H_side, u, A, family, Rs, ts, f, c, heights, widths, flat_base,
# stride, t_obs, t_val, n_obs, cos_phi, sin_phi, t_phi, t_theta, t_chord, hs_tab, hc_tab,
# theta_step); ``prm`` = (cx, fx, cy, fy) of the side camera, then min/max radius and min/max
# length (m). ``family``: 0 arc, 1 line, 2 clothoid (curves.py, clothoid.py); the clothoid's
# tables (its tip table and :func:`.clothoid.fraction_table` at ``u``) are empty for the others.
_MIN_NORM = 1e-6  # curves._MIN_NORM


@_jit
def _tip(x: Array, prm: Array, R: Array, o: Array) -> tuple[float, float, float]:
    """The tip in {H} of search vector ``x``: at distance ``x[2]`` on the side view's ray through
    the ideal pixel ``x[:2]`` (:meth:`.problem.SearchProblem.tip`; ``prm, R, o`` = ``P[0:3]``,
    passed apart: a call that takes the whole problem tuple copies it, every evaluation)."""
    v0 = (x[0] - prm[0]) / prm[1]
    v1 = (x[1] - prm[2]) / prm[3]
    d0 = v0 * R[0, 0] + v1 * R[0, 1] + R[0, 2]
    d1 = v0 * R[1, 0] + v1 * R[1, 1] + R[1, 2]
    d2 = v0 * R[2, 0] + v1 * R[2, 1] + R[2, 2]
    sc = x[2] / math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    return d0 * sc + o[0], d1 * sc + o[1], d2 * sc + o[2]


@_jit
def _interp1(x: float, xp: Array, fp: Array) -> float:
    """``np.interp(x, xp, fp)`` for one ``x`` (``xp`` increasing): the same formula."""
    n = xp.size
    if x <= xp[0]:
        return float(fp[0])
    if x >= xp[n - 1]:
        return float(fp[n - 1])
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    slope = (fp[lo + 1] - fp[lo]) / (xp[lo + 1] - xp[lo])
    return float(slope * (x - xp[lo]) + fp[lo])


@_jit
def _tube_of(x: Array, P: Any, pts: Array, rad: Array) -> bool:
    """The tube of search vector ``x`` (D,) into ``pts`` (N, 3) and ``rad`` (N,), as
    :meth:`.problem.SearchProblem.batch` builds it (tip on the side view's pixel ray, the
    family's points, GP-operator radii); False if infeasible (too short or long, non-finite)."""
    prm, u, A, family = P[0], P[3], P[4], P[5]
    if not x[2] > 0.01:
        return False
    tx, ty, tz = _tip(x, prm, P[1], P[2])
    N = u.size
    if family == 0:  # ArcFamily.points_from_tips
        tz = max(tz, _MIN_NORM)
        rho = math.hypot(tx, ty)
        n = math.sqrt(rho * rho + tz * tz)
        ha = math.asin(min(rho / n, 1.0))
        if ha > 1e-9:
            length = n * ha / math.sin(ha)
            Rr = 0.5 * length / ha
            ex = tx / rho
            ey = ty / rho
            for j in range(N):
                sh = math.sin(ha * u[j])
                h = (2.0 * Rr) * sh * sh
                pts[j, 0] = h * ex
                pts[j, 1] = h * ey
                pts[j, 2] = Rr * math.sin((2.0 * ha) * u[j])
        else:
            length = n
            for j in range(N):
                pts[j, 0] = 0.0
                pts[j, 1] = 0.0
                pts[j, 2] = length * u[j]
    elif family == 2:  # ClothoidFamily.points_from_tips (Θ-interpolated fraction tables)
        t_phi, t_theta, t_chord, hs_tab, hc_tab = P[19], P[20], P[21], P[22], P[23]
        rho = math.hypot(tx, ty)
        n = max(math.hypot(rho, tz), _MIN_NORM)
        phi = math.atan2(rho, tz)
        if phi > t_phi[-1]:
            return False  # more hooked than any clothoid from +Z
        theta = _interp1(phi, t_phi, t_theta)
        length = n / _interp1(phi, t_phi, t_chord)
        g = theta / P[24]  # Θ on the tables' uniform grid
        i = min(max(math.floor(g), 0), hs_tab.shape[0] - 2)
        w = g - i
        if rho > 1e-15:
            ex = tx / rho
            ey = ty / rho
        else:
            ex = 1.0
            ey = 0.0
        for j in range(N):
            hs = hs_tab[i, j] + w * (hs_tab[i + 1, j] - hs_tab[i, j])
            hc = hc_tab[i, j] + w * (hc_tab[i + 1, j] - hc_tab[i, j])
            h = length * hs
            pts[j, 0] = h * ex
            pts[j, 1] = h * ey
            pts[j, 2] = length * hc
    else:  # LineFamily.points_from_tips
        if math.sqrt(tx * tx + ty * ty + tz * tz) < 2 * _MIN_NORM:
            tx, ty, tz = 0.0, 0.0, 2 * _MIN_NORM
        length = math.sqrt(tx * tx + ty * ty + tz * tz)
        for j in range(N):
            pts[j, 0] = u[j] * tx
            pts[j, 1] = u[j] * ty
            pts[j, 2] = u[j] * tz
    if not (length >= prm[6] and length <= prm[7]):
        return False
    for j in range(N):
        for i in range(3):
            if not math.isfinite(pts[j, i]):
                return False
    D = x.size
    nk = D - 3
    w = np.empty(nk)
    m = 0.0
    for i in range(nk):
        if not math.isfinite(x[3 + i]):
            return False
        w[i] = math.exp(x[3 + i])
        m += w[i]
    m /= nk
    for j in range(N):
        acc = 0.0
        for i in range(nk):
            acc += A[j, i] * (w[i] - m)
        r = acc + m
        rad[j] = min(max(r, prm[4]), prm[5]) if math.isfinite(r) else r  # NaN stays (−1)
    return True


@_jit
def score_x(X: Array, P: Any) -> Array:
    """Scores (K,) of the search vectors ``X`` (K, D): what ``SearchProblem.batch`` returns
    (−1 for an infeasible candidate)."""
    K = X.shape[0]
    N = P[3].size
    out = np.full(K, -1.0)
    C = np.empty((K, N, 3))
    Rr = np.empty((K, N))
    sel = np.empty(K, dtype=np.int64)
    g = 0
    for k in range(K):
        if _tube_of(X[k], P, C[g], Rr[g]):
            sel[g] = k
            g += 1
    if g == 0:
        return out
    s = tube_sums(
        C[:g],
        Rr[:g],
        P[6],
        P[7],
        P[8],
        P[9],
        P[10],
        P[11],
        P[12],
        P[13],
        P[14],
        P[15],
        P[17],
        P[18],
        np.zeros(0, dtype=np.uint8),
    )
    sc = _sum_iou(s, P[16])
    for i in range(g):
        out[sel[i]] = sc[i]
    return out


@_jit
def spread(x: Array, f: float, probe: Array, delta: float, min_drop: float, P: Any) -> Array:
    """:func:`.spread.tip_spread` in one call: the 6 probes ±``probe`` of the tip's search
    coordinates scored by :func:`score_x`, each coordinate's σ from the objective's drop, mapped
    into {H} through the tip's central-difference Jacobian; the standard deviation (3,) per axis."""
    D = x.size
    X = np.empty((6, D))
    for r in range(6):
        X[r] = x
    for i in range(3):
        X[2 * i, i] += probe[i]
        X[2 * i + 1, i] -= probe[i]
    fs = score_x(X, P)
    var = np.zeros(3)
    for i in range(3):
        drop = f - 0.5 * (fs[2 * i] + fs[2 * i + 1])
        sigma = probe[i] * math.sqrt(delta / max(drop, min_drop))
        ax, ay, az = _tip(X[2 * i], P[0], P[1], P[2])
        bx, by, bz = _tip(X[2 * i + 1], P[0], P[1], P[2])
        h2 = 2.0 * probe[i]
        jx = (ax - bx) / h2
        jy = (ay - by) / h2
        jz = (az - bz) / h2
        s2 = sigma * sigma
        var[0] += jx * s2 * jx
        var[1] += jy * s2 * jy
        var[2] += jz * s2 * jz
    out = np.empty(3)
    for a in range(3):
        out[a] = math.sqrt(max(var[a], 0.0))
    return out


@_jit
def _score_y(Y: Array, off: Array, M: Array, P: Any) -> Array:
    """:func:`score_x` of ``x = off + M y`` for the rows of ``Y`` (K, n); the sum is accumulated
    in column order, as :class:`.search.Subspace` does, so both give the same x bit for bit."""
    K = Y.shape[0]
    D = off.size
    X = np.empty((K, D))
    for k in range(K):
        for i in range(D):
            acc = off[i]
            for j in range(Y.shape[1]):
                acc += Y[k, j] * M[i, j]
            X[k, i] = acc
    return score_x(X, P)


@_jit
def simplex(
    x0: Array,
    f0: float,
    steps: Array,
    min_steps: Array,
    budget: int,
    off: Array,
    M: Array,
    P: Any,
) -> tuple[Array, float, int]:
    """:func:`.search.batched_simplex_search` over ``y ↦ score_x(off + M y)``, step for step."""
    n = x0.size
    if n > 4:
        chi, psi, sigma = 1 + 2 / n, 0.75 - 1 / (2 * n), 1 - 1 / n
    else:
        chi, psi, sigma = 2.0, 0.5, 0.5
    xatol = np.inf
    for i in range(n):
        xatol = min(xatol, min_steps[i] / max(steps[i], 1e-300))
    sim = np.zeros((n + 1, n))
    for i in range(n):
        sim[i + 1, i] = 1.0
    used = n
    fs = np.empty(n + 1)
    fs[0] = -f0
    Y = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            Y[i, j] = x0[j] + sim[i + 1, j] * steps[j]
    fs[1:] = -_score_y(Y, off, M, P)
    y1 = np.empty((1, n))
    xbar = np.empty(n)
    while used + 1 < budget:
        order = np.argsort(fs, kind="mergesort")  # stable, as search.py's
        sim = sim[order]
        fs = fs[order]
        spread = 0.0
        for i in range(1, n + 1):
            for j in range(n):
                spread = max(spread, abs(sim[i, j] - sim[0, j]))
        fspread = 0.0
        for i in range(1, n + 1):
            fspread = max(fspread, abs(fs[0] - fs[i]))
        if spread <= xatol and fspread <= 1e-4:
            break
        for j in range(n):
            acc = 0.0
            for i in range(n):
                acc += sim[i, j]
            xbar[j] = acc / n
        last = sim[n].copy()
        xr = 2 * xbar - last
        for j in range(n):
            y1[0, j] = x0[j] + xr[j] * steps[j]
        fr = -_score_y(y1, off, M, P)[0]
        used += 1
        shrink = False
        if fr < fs[0]:
            xe = (1 + chi) * xbar - chi * last
            for j in range(n):
                y1[0, j] = x0[j] + xe[j] * steps[j]
            fe = -_score_y(y1, off, M, P)[0]
            used += 1
            if fe < fr:
                sim[n], fs[n] = xe, fe
            else:
                sim[n], fs[n] = xr, fr
        elif fr < fs[n - 1]:
            sim[n], fs[n] = xr, fr
        elif fr < fs[n]:
            xc = (1 + psi) * xbar - psi * last
            for j in range(n):
                y1[0, j] = x0[j] + xc[j] * steps[j]
            fc = -_score_y(y1, off, M, P)[0]
            used += 1
            if fc <= fr:
                sim[n], fs[n] = xc, fc
            else:
                shrink = True
        else:
            xcc = (1 - psi) * xbar + psi * last
            for j in range(n):
                y1[0, j] = x0[j] + xcc[j] * steps[j]
            fcc = -_score_y(y1, off, M, P)[0]
            used += 1
            if fcc < fs[n]:
                sim[n], fs[n] = xcc, fcc
            else:
                shrink = True
        if shrink:
            for i in range(1, n + 1):
                for j in range(n):
                    sim[i, j] = sim[0, j] + sigma * (sim[i, j] - sim[0, j])
                    Y[i - 1, j] = x0[j] + sim[i, j] * steps[j]
            fs[1:] = -_score_y(Y, off, M, P)
            used += n
    k = int(np.argmin(fs))
    if -fs[k] > f0:
        return x0 + sim[k] * steps, float(-fs[k]), used
    return x0.copy(), f0, used


@_jit
def compass(
    x0: Array,
    f0: float,
    steps: Array,
    min_steps: Array,
    budget: int,
    off: Array,
    M: Array,
    P: Any,
) -> tuple[Array, float, int]:
    """:func:`.search.batched_compass_search` over ``y ↦ score_x(off + M y)``, step for step."""
    x = x0.copy()
    fx = f0
    st = steps.copy()
    used = 0
    n = x.size
    disp = np.zeros(n)
    act = np.empty(n, dtype=np.int64)
    gain = np.empty(n)
    y1 = np.empty((1, n))
    while used < budget:
        m = 0
        for i in range(n):
            if st[i] >= min_steps[i]:
                act[m] = i
                m += 1
        if m == 0:
            break
        pattern = False
        for i in range(n):
            if disp[i] != 0.0:
                pattern = True
        rows = 2 * m + (1 if pattern else 0)
        Y = np.empty((rows, n))
        for r in range(rows):
            Y[r] = x
        for i in range(m):
            Y[i, act[i]] += st[act[i]]
            Y[m + i, act[i]] -= st[act[i]]
        if pattern:
            Y[rows - 1] += disp
        fy = _score_y(Y, off, M, P)
        used += rows
        k = int(np.argmax(fy))
        if fy[k] <= fx + 1e-12:
            st *= 0.5
            disp[:] = 0.0
            continue
        gain[:] = 0.0
        n_better = 0
        for i in range(m):
            up = fy[i]
            dn = fy[m + i]
            if max(up, dn) > fx + 1e-12:
                n_better += 1
                gain[act[i]] = st[act[i]] if up >= dn else -st[act[i]]
        base = x
        x = Y[k].copy()
        fx = float(fy[k])
        if k < 2 * m and n_better > 1 and used < budget:
            for j in range(n):
                y1[0, j] = base[j] + gain[j]
            fg = float(_score_y(y1, off, M, P)[0])
            used += 1
            if fg > fx:
                x = y1[0].copy()
                fx = fg
        disp = x - base
    return x, fx, used


SIMPLEX, COMPASS, SCORE, SPREAD = 0, 1, 2, 3
"""The operations of :func:`search`."""


@_jit
def search(
    op: int,
    x0: Array,
    f0: float,
    steps: Array,
    min_steps: Array,
    budget: int,
    off: Array,
    M: Array,
    P: Any,
) -> tuple[Array, float, int]:
    """The one compiled entry of a frame's search: ``op`` :data:`SIMPLEX` or :data:`COMPASS` is
    :func:`simplex` / :func:`compass` of these arguments; :data:`SCORE` is :func:`score_x` of the
    rows of ``M`` (returned as ``(scores, 0.0, rows)``); :data:`SPREAD` is :func:`spread` of the
    vector ``x0`` (value ``f0``, probes ``steps``, ``delta, min_drop = min_steps[:2]``; returned as
    ``(std (3,), 0.0, 6)``).

    Why one entry: numba loads each Python-called kernel from its on-disk cache in every new
    process (~7 ms each plus ~0.1 ms per kB of machine code), and each of the four carried its own
    copy of the scorer (0.27-0.61 MB each); one entry loads it once."""
    if op == 0:
        return simplex(x0, f0, steps, min_steps, budget, off, M, P)
    if op == 1:
        return compass(x0, f0, steps, min_steps, budget, off, M, P)
    if op == 2:
        return score_x(M, P), 0.0, M.shape[0]
    return spread(x0, f0, steps, min_steps[0], min_steps[1], P), 0.0, 6


_NO_FILL = np.zeros(0, dtype=np.uint8)
_ZERO_TABLES: dict[int, Array] = {}


def sums(centers: Array, radii: Array, views: Any, tables: Array) -> Array:
    """:func:`tube_sums` for a :class:`.viewset.ViewSet` and two stacked prefix tables (2, size + 1)
    of :meth:`.viewset.ViewSet.table`: ``out[k, v, t]`` is table t summed over tube k's silhouette
    in view v."""
    return _call(centers, radii, views, tables, _NO_FILL)


def raster(center: Array, radius: Array, views: Any) -> NDArray[np.bool_]:
    """The silhouette of one tube (``center`` (N, 3) in {H}, ``radius`` (N,), m) in every view of
    a :class:`.viewset.ViewSet`, as its flat raster (size,) of bools."""
    fill = np.zeros(int(views.size), dtype=np.uint8)
    zeros = _ZERO_TABLES.get(int(views.size))
    if zeros is None:  # the kernel only reads it: one per raster size, not 2 × size floats a call
        zeros = np.zeros((2, int(views.size) + 1))
        if len(_ZERO_TABLES) >= 8:
            _ZERO_TABLES.clear()
        _ZERO_TABLES[int(views.size)] = zeros
    c = np.asarray(center, dtype=np.float64)[None]
    _call(c, np.asarray(radius, dtype=np.float64)[None], views, zeros, fill)
    return fill.view(np.bool_)


def _call(
    centers: Array, radii: Array, views: Any, tables: Array, fill: NDArray[np.uint8]
) -> Array:
    if not _J.available():
        msg = "tube_jit: numba is not available (check tube_jit.available() first)"
        raise RuntimeError(msg)
    c = np.ascontiguousarray(centers, dtype=np.float64)
    if c.ndim != 3 or c.shape[1] < 2 or c.shape[2] != 3 or len(views.rasters) < 1:
        msg = f"tube_jit: need centers (K, N >= 2, 3) and a view, got {c.shape}"
        raise ValueError(msg)
    packed = views._jit_args
    if packed is None:  # the views' arrays in the kernel's dtypes, once per ViewSet
        f64, i64 = np.float64, np.int64
        packed = (
            np.ascontiguousarray(views.Rs, dtype=f64),
            np.ascontiguousarray(views.ts, dtype=f64),
            np.ascontiguousarray(views.f, dtype=f64),
            np.ascontiguousarray(views.c, dtype=f64),
            np.ascontiguousarray(views.heights, dtype=i64),
            np.ascontiguousarray(views.widths, dtype=i64),
            np.ascontiguousarray(views.flat_base, dtype=i64),
            int(views.stride),
        )
        views._jit_args = packed
    t0, t1 = tables[0], tables[1]
    if t0.dtype != np.float64 or not t0.flags.c_contiguous:
        t0 = np.ascontiguousarray(t0, dtype=np.float64)
    if t1.dtype != np.float64 or not t1.flags.c_contiguous:
        t1 = np.ascontiguousarray(t1, dtype=np.float64)
    Rs, ts, f, cc, heights, widths, flat_base, stride = packed
    r = np.ascontiguousarray(radii, dtype=np.float64)
    return tube_sums(
        c, r, Rs, ts, f, cc, heights, widths, flat_base, stride, t0, t1, _COS, _SIN, fill
    )


def score(centers: Array, radii: Array, views: Any, tables: Array, n_obs: Array) -> Array:
    """Σ_views IoU (K,) of K tubes against the observations (``tables[0]`` flame pixels,
    ``tables[1]`` valid pixels, ``n_obs`` (V,) flame pixel counts); −1 for non-finite input."""
    s = sums(centers, radii, views, tables)
    return _sum_iou(s, np.ascontiguousarray(n_obs, dtype=np.float64))
