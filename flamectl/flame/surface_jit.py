"""The width data of :func:`.surface.width_samples` in compiled code: the same two-view pairing
of boundary rays and the same single-view closest points, loop by loop, without the (J, K) and
(M, S) numpy temporaries (the frame's largest Python cost after the search).

Each loop reproduces its numpy counterpart in :mod:`.surface` term by term (same formulas, the
first minimum on ties), so the widths agree to float rounding (sequential dot products vs BLAS).
The boundary rays come from :attr:`.silhouette.ViewObservation.rays` (computed once per view).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.flame.jit import JitModule

Array = NDArray[np.float64]

_J = JitModule(globals())
_jit = _J.jit


@_jit
def two_view_widths(
    o0: Array,
    d0: Array,
    o1: Array,
    d1: Array,
    P: Array,
    S: Array,
    length: float,
    d_m: float,
    cos_theta: float,
) -> tuple[Array, Array]:
    """:func:`.surface.two_view_points` then :meth:`.surface.Polyline.closest` and the inner
    cut of :func:`.surface.width_samples`: (u (K,), w (K,))."""
    J = d0.shape[0]
    K = d1.shape[0]
    w0 = o0 - o1
    ww = w0[0] * w0[0] + w0[1] * w0[1] + w0[2] * w0[2]
    base = o1 - o0
    ee = np.empty(K)
    for k in range(K):
        ee[k] = d1[k, 0] * w0[0] + d1[k, 1] * w0[1] + d1[k, 2] * w0[2]
    d2max = d_m * d_m
    us = np.empty(J)
    ws = np.empty(J)
    n = 0
    nseg = P.shape[0] - 1
    for j in range(J):
        dd = d0[j, 0] * w0[0] + d0[j, 1] * w0[1] + d0[j, 2] * w0[2]
        nx = d0[j, 1] * base[2] - d0[j, 2] * base[1]
        ny = d0[j, 2] * base[0] - d0[j, 0] * base[2]
        nz = d0[j, 0] * base[1] - d0[j, 1] * base[0]
        nn = max(math.sqrt(nx * nx + ny * ny + nz * nz), 1e-300)
        nx /= nn
        ny /= nn
        nz /= nn
        best = np.inf
        kb = -1
        bs0 = 0.0
        bs1 = 0.0
        for k in range(K):
            cb = d0[j, 0] * d1[k, 0] + d0[j, 1] * d1[k, 1] + d0[j, 2] * d1[k, 2]
            denom = 1.0 - cb * cb
            if denom <= 1e-12:
                s0 = 0.0
                s1 = ee[k]
            else:
                inv = 1.0 / denom
                s0 = (cb * ee[k] - dd) * inv
                s1 = (ee[k] - cb * dd) * inv
            gap2 = ww + s0 * s0 + s1 * s1 + 2.0 * (s0 * dd - s1 * ee[k] - s0 * s1 * cb)
            if not (gap2 < d2max and abs(cb) < cos_theta and s0 > 0 and s1 > 0):
                continue
            epi = abs(nx * d1[k, 0] + ny * d1[k, 1] + nz * d1[k, 2])
            if epi < best:
                best = epi
                kb = k
                bs0 = s0
                bs1 = s1
        if kb < 0 or not math.isfinite(best):
            continue
        X = np.empty(3)
        for i in range(3):
            X[i] = ((o0[i] + bs0 * d0[j, i]) + (o1[i] + bs1 * d1[kb, i])) / 2.0
        # closest point of the polyline (first minimum)
        bd = np.inf
        bsv = 0.0
        for s in range(nseg):
            abx = P[s + 1, 0] - P[s, 0]
            aby = P[s + 1, 1] - P[s, 1]
            abz = P[s + 1, 2] - P[s, 2]
            l2 = max(abx * abx + aby * aby + abz * abz, 1e-300)
            t = ((X[0] - P[s, 0]) * abx + (X[1] - P[s, 1]) * aby + (X[2] - P[s, 2]) * abz) / l2
            t = min(max(t, 0.0), 1.0)
            ex = X[0] - (P[s, 0] + t * abx)
            ey = X[1] - (P[s, 1] + t * aby)
            ez = X[2] - (P[s, 2] + t * abz)
            d = math.sqrt(ex * ex + ey * ey + ez * ez)
            if d < bd:
                bd = d
                bsv = S[s] + t * (S[s + 1] - S[s])
        if bsv > 1e-9 and bsv < length * (1 - 1e-9):
            us[n] = bsv / length
            ws[n] = bd
            n += 1
    return us[:n].copy(), ws[:n].copy()


@_jit
def single_view_widths(
    o: Array, dirs: Array, P: Array, S: Array, length: float, gamma: float
) -> tuple[Array, Array]:
    """:func:`.surface.single_view_points` (:meth:`.surface.Polyline.closest_to_rays`): (u, w)."""
    M = dirs.shape[0]
    nseg = P.shape[0] - 1
    ux = np.empty(nseg)
    uy = np.empty(nseg)
    uz = np.empty(nseg)
    seg = np.empty(nseg)
    ee = np.empty(nseg)
    w2 = np.empty(nseg)
    for s in range(nseg):
        abx = P[s + 1, 0] - P[s, 0]
        aby = P[s + 1, 1] - P[s, 1]
        abz = P[s + 1, 2] - P[s, 2]
        L = max(math.sqrt(abx * abx + aby * aby + abz * abz), 1e-300)
        seg[s] = L
        ux[s] = abx / L
        uy[s] = aby / L
        uz[s] = abz / L
        wx = o[0] - P[s, 0]
        wy = o[1] - P[s, 1]
        wz = o[2] - P[s, 2]
        ee[s] = ux[s] * wx + uy[s] * wy + uz[s] * wz
        w2[s] = wx * wx + wy * wy + wz * wz
    us = np.empty(M)
    ws = np.empty(M)
    n = 0
    for m in range(M):
        do = dirs[m, 0] * o[0] + dirs[m, 1] * o[1] + dirs[m, 2] * o[2]
        best = np.inf
        kb = 0
        bt = 0.0
        for s in range(nseg):
            cb = dirs[m, 0] * ux[s] + dirs[m, 1] * uy[s] + dirs[m, 2] * uz[s]
            dd = do - (dirs[m, 0] * P[s, 0] + dirs[m, 1] * P[s, 1] + dirs[m, 2] * P[s, 2])
            denom = 1.0 - cb * cb
            if denom <= 1e-12:
                t = ee[s]
            else:
                t = (ee[s] - cb * dd) * (1.0 / denom)
            t = min(max(t, 0.0), seg[s])
            lam = max(t * cb - dd, 0.0)
            d2 = w2[s] + lam * lam + t * t
            d2 += 2.0 * (lam * dd - t * ee[s] - lam * t * cb)
            if d2 < best:
                best = d2
                kb = s
                bt = t
        sv = S[kb] + bt
        c = abs(dirs[m, 0] * ux[kb] + dirs[m, 1] * uy[kb] + dirs[m, 2] * uz[kb])
        ang = math.acos(min(max(c, 0.0), 1.0))
        if ang > gamma and not (sv <= 1e-9 or sv >= length * (1 - 1e-9)):
            us[n] = sv / length
            ws[n] = math.sqrt(max(best, 0.0))
            n += 1
    return us[:n].copy(), ws[:n].copy()


def width_samples(
    views: Sequence[Any],
    points: Array,
    s: Array,
    length: float,
    d_m: float,
    theta_rad: float,
    gamma_rad: float,
    max_width_m: float,
) -> tuple[Array, Array] | None:
    """:func:`.surface.width_samples` compiled (views: :class:`.silhouette.ViewObservation`,
    the polyline as ``points`` (S, 3), arc lengths ``s`` (S,) and ``length``), or None when the
    compiled helpers are not available."""
    if not _J.available():
        return None
    P = np.ascontiguousarray(points, dtype=np.float64)
    S = np.ascontiguousarray(s, dtype=np.float64)
    L = float(length)
    us: list[Array] = []
    ws: list[Array] = []
    rays = [v.rays for v in views]
    if len(views) >= 2:
        (o0, d0), (o1, d1) = rays[0], rays[1]
        if d0.shape[0] and d1.shape[0]:
            u, w = two_view_widths(o0, d0, o1, d1, P, S, L, float(d_m), math.cos(theta_rad))
            us.append(u)
            ws.append(w)
    for o, dirs in rays:
        if dirs.shape[0]:
            u, w = single_view_widths(o, dirs, P, S, L, float(gamma_rad))
            us.append(u)
            ws.append(w)
    uu = np.concatenate(us) if us else np.zeros(0)
    wv = np.concatenate(ws) if ws else np.zeros(0)
    ok = np.isfinite(wv) & (wv < max_width_m)
    return uu[ok], wv[ok]


def warm_up() -> None:
    """Compile (or load from the disk cache) the kernels now (see :func:`.tube_jit.warm_up`)."""
    if _J.available():
        z = np.zeros(3)
        d = np.array([[0.0, 0.0, 1.0]])
        P = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.1]])
        S = np.array([0.0, 0.1])
        two_view_widths(z, d, z + 0.1, d, P, S, 0.1, 0.01, 0.9)
        single_view_widths(z, d, P, S, 0.1, 0.1)
