"""Flame surface points from boundary rays, and the width data they give (paper, Sec. IV-C).

Two-view: boundary rays of both views are paired, each view-0 ray with the view-1 ray nearest its
epipolar line among those within ``d`` and at more than ``θ``; the midpoint of their closest
points is a surface point. Single-view: the point of a boundary ray closest to the centre curve,
kept if the ray makes more than ``γ`` with the curve tangent there. Each surface point gives a
width (its distance to the curve) at an arc-length fraction.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flamectl.flame import surface_jit
from flamectl.flame.curves import CenterCurve
from flamectl.flame.silhouette import ViewObservation

Array = NDArray[np.float64]

_DENSE = 24


@dataclass(frozen=True)
class Polyline:
    """A dense sampling of a centre curve: points (S, 3), arc lengths (S,), length."""

    points: Array
    s: Array
    length: float

    @classmethod
    def of(cls, curve: CenterCurve, n: int = _DENSE) -> Polyline:
        s = np.linspace(0.0, curve.length, n)
        return cls(curve.points(s), s, float(curve.length))

    def closest(self, X: Array) -> tuple[Array, Array, Array]:
        """Closest curve points to X (N, 3): (points (N, 3), arc length (N,), distance (N,))."""
        a = self.points[:-1]
        ab = self.points[1:] - a
        l2 = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
        t = np.clip(np.einsum("nsk,sk->ns", X[:, None, :] - a[None], ab) / l2, 0.0, 1.0)
        P = a[None] + t[..., None] * ab[None]
        d = np.linalg.norm(X[:, None, :] - P, axis=2)
        k = np.argmin(d, axis=1)
        idx = np.arange(X.shape[0])
        s = self.s[k] + t[idx, k] * (self.s[k + 1] - self.s[k])
        return P[idx, k], s, d[idx, k]

    def closest_to_rays(self, o: Array, dirs: Array) -> tuple[Array, Array, Array, Array]:
        """For rays ``o + λ dirs`` (dirs (N, 3) unit, λ ≥ 0): the ray point and curve point that
        are closest, the arc length there and the segment's unit tangent.

        Returns (X_ray (N, 3), s (N,), dist (N,), tangent (N, 3)).
        """
        a = self.points[:-1]
        ab = self.points[1:] - a
        seg_len = np.maximum(np.linalg.norm(ab, axis=1), 1e-300)
        u = ab / seg_len[:, None]
        o = np.asarray(o, dtype=np.float64).reshape(3)
        # closest points of ray m and segment line k in closed form on (M, S) arrays
        w0 = o - a  # (S, 3)
        cb = dirs @ u.T  # (M, S)
        dd = (dirs @ o)[:, None] - dirs @ a.T  # dirs·(o − a_k)
        ee = np.einsum("sk,sk->s", u, w0)  # u_k·(o − a_k)
        denom = 1.0 - cb * cb
        parallel = denom <= 1e-12
        inv = 1.0 / np.where(parallel, 1.0, denom)
        t = np.where(parallel, ee[None, :], (ee[None, :] - cb * dd) * inv)
        t = np.clip(t, 0.0, seg_len[None])
        # re-project the clamped curve point onto the ray (λ ≥ 0)
        lam = np.maximum(t * cb - dd, 0.0)
        d2 = np.einsum("sk,sk->s", w0, w0)[None, :] + lam * lam + t * t
        d2 += 2.0 * (lam * dd - t * ee[None, :] - lam * t * cb)
        k = np.argmin(d2, axis=1)
        idx = np.arange(dirs.shape[0])
        lk = lam[idx, k]
        X = o + lk[:, None] * dirs
        s = self.s[k] + t[idx, k]
        return X, s, np.sqrt(np.maximum(d2[idx, k], 0.0)), u[k]


def boundary_rays(view: ViewObservation) -> tuple[Array, Array]:
    """Camera centre (3,) and unit boundary-ray directions (M, 3), in {H}."""
    return view.camera.rays_in(view.T_cam_nozzle, view.boundary_px)


def two_view_points(
    v0: ViewObservation, v1: ViewObservation, d_m: float, theta_rad: float
) -> Array:
    """Surface points (K, 3) in {H} from pairs of boundary rays (paper's d and θ)."""
    o0, d0 = boundary_rays(v0)
    o1, d1 = boundary_rays(v1)
    if d0.shape[0] == 0 or d1.shape[0] == 0:
        return np.zeros((0, 3))
    # closest points of every pair of unit rays o0 + s·d0[j], o1 + t·d1[k], in closed form on
    # (J, K) arrays (no (J, K, 3) intermediates)
    w0 = o0 - o1
    cb = d0 @ d1.T  # cos of the angle between the rays
    dd = d0 @ w0
    ee = d1 @ w0
    denom = 1.0 - cb * cb
    parallel = denom <= 1e-12
    inv = 1.0 / np.where(parallel, 1.0, denom)
    s0 = np.where(parallel, 0.0, (cb * ee[None, :] - dd[:, None]) * inv)
    s1 = np.where(parallel, ee[None, :], (ee[None, :] - cb * dd[:, None]) * inv)
    # |X0 − X1|² = |w0 + s0 d0 − s1 d1|²
    gap2 = (
        (w0 @ w0) + s0 * s0 + s1 * s1 + 2.0 * (s0 * dd[:, None] - s1 * ee[None, :] - s0 * s1 * cb)
    )
    cos = np.abs(cb)
    ok = (gap2 < d_m * d_m) & (cos < np.cos(theta_rad)) & (s0 > 0) & (s1 > 0)
    # epipolar distance of view-1 ray k from view-0 ray j: the distance between the two lines
    # measured in view 1's image is monotone in the gap at fixed depth; order pairs by the angle
    # between ray k and the epipolar plane of ray j.
    base = o1 - o0
    nrm = np.cross(d0, base)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    epi = np.abs(nrm @ d1.T)
    epi = np.where(ok, epi, np.inf)
    k = np.argmin(epi, axis=1)
    j = np.nonzero(np.isfinite(epi[np.arange(d0.shape[0]), k]))[0]
    k = k[j]
    X0 = o0 + s0[j, k][:, None] * d0[j]
    X1 = o1 + s1[j, k][:, None] * d1[k]
    return np.asarray((X0 + X1) / 2.0, dtype=np.float64)


def single_view_points(
    view: ViewObservation, poly: Polyline, gamma_rad: float
) -> tuple[Array, Array, Array]:
    """Surface points from one view and the curve: (points (K, 3), arc length (K,), width (K,))."""
    o, dirs = boundary_rays(view)
    if dirs.shape[0] == 0:
        return np.zeros((0, 3)), np.zeros(0), np.zeros(0)
    X, s, dist, tan = poly.closest_to_rays(o, dirs)
    ang = np.arccos(np.clip(np.abs(np.sum(dirs * tan, axis=1)), 0.0, 1.0))
    ends = (s <= 1e-9) | (s >= poly.length * (1 - 1e-9))
    keep = (ang > gamma_rad) & ~ends
    return X[keep], s[keep], dist[keep]


def width_samples(
    views: Sequence[ViewObservation],
    poly: Polyline,
    d_m: float,
    theta_rad: float,
    gamma_rad: float,
    max_width_m: float,
) -> tuple[Array, Array]:
    """Width training data for the width model: (u = l / L (K,), w (K,))."""
    fast = surface_jit.width_samples(
        views, poly.points, poly.s, poly.length, d_m, theta_rad, gamma_rad, max_width_m
    )
    if fast is not None:  # the same loops compiled (flamespeed3)
        return fast
    us: list[Array] = []
    ws: list[Array] = []
    if len(views) >= 2:
        X = two_view_points(views[0], views[1], d_m, theta_rad)
        if X.shape[0]:
            _, s, w = poly.closest(X)
            inner = (s > 1e-9) & (s < poly.length * (1 - 1e-9))
            us.append(s[inner] / poly.length)
            ws.append(w[inner])
    for v in views:
        _, s, w = single_view_points(v, poly, gamma_rad)
        us.append(s / poly.length)
        ws.append(w)
    u = np.concatenate(us) if us else np.zeros(0)
    w = np.concatenate(ws) if ws else np.zeros(0)
    ok = np.isfinite(w) & (w < max_width_m)
    return u[ok], w[ok]
