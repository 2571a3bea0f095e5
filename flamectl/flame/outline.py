"""Outline projection: the tube's convex pieces projected into cameras as polygons, and the
silhouettes rendered from them.

Each piece of the tube (:class:`.tube.Tube`) is convex: a pixel is in the silhouette iff its ray
meets the tube, iff the pixel's *undistorted* position lies in the perspective projection of some
piece, which is the convex hull of the projected outlines of its two balls (or of the cut disk).
A ball's image is outlined by the rays that graze it (:func:`_ball_outlines`, shared by the
single-tube path :func:`tube_polygons` and the batched one :func:`tube_runs_batch`). The hulls are
scan-converted exactly (:func:`.raster.scan_events`) into runs of a :class:`.viewset.ViewSet`'s
flat index; objectives score the runs directly against prefix sums of the observations, so the
search never materialises an image.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from flamectl.flame import tube_jit
from flamectl.flame.raster import CLIP, NEAR_M, Mask, scan_events, view_raster
from flamectl.flame.viewset import ViewSet
from flamectl.geometry.camera import PinholeCamera

Array = NDArray[np.float64]

_OUTLINE_PTS = 12
# polygon of the same area as its circle
_AREA_SCALE = float(np.sqrt(2 * np.pi / (_OUTLINE_PTS * np.sin(2 * np.pi / _OUTLINE_PTS))))
_MIN_RAY_Z = 1e-3  # outline rays nearly parallel to the image plane are clamped (far off-image)

_PHI = np.linspace(0.0, 2 * np.pi, _OUTLINE_PTS, endpoint=False)
_COS = np.cos(_PHI)
_SIN = np.sin(_PHI)
# outline ray k = [1, s·cos φ_k, s·sin φ_k] @ [cos θ·a; sin θ·e1; sin θ·e2] (s: equal-area 12-gon)
_PHI_MAT = np.column_stack([np.ones(_OUTLINE_PTS), _AREA_SCALE * _COS, _AREA_SCALE * _SIN])


def _cut_radius(r0: float, r1: float, seg_len: float) -> tuple[float, bool]:
    """Radius of the tube's cross-section at the cut plane, and whether the cut meets the cone.

    With sin φ = (r0 − r1) / l, the lateral cone touches ball 0 at axial offset r0 sin φ; if that
    is behind the plane (widening flame) the cut is a disk of radius r0 / cos φ, else the cut goes
    through ball 0's equator (radius r0) and ball 0's front hemisphere bulges out.
    """
    if seg_len <= abs(r0 - r1):
        return r0, False
    sin_phi = (r0 - r1) / seg_len
    if sin_phi <= 0:
        return r0 / float(np.sqrt(1 - sin_phi * sin_phi)), True
    return r0, False


def _outline_basis(a: Array, st: Array) -> Array:
    """Per ball, the rows ``cos θ · a``, ``sin θ · e1``, ``sin θ · e2`` (shape ``a.shape + (3,)``)
    that map the unit circle's ``(1, cos φ, sin φ)`` to the rays grazing the ball: ``a`` is the
    centre's unit direction, ``sin θ = r / d``, ``e1 = a × x̂ / |…|`` (e1x = 0), ``e2 = a × e1``."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    M = np.empty(a.shape + (3,))
    np.multiply(a, np.sqrt(1.0 - st * st)[..., None], out=M[..., 0, :])
    ne = st / np.sqrt(ay * ay + az * az + 1e-300)
    e1y = az * ne
    e1z = ay * -ne
    M[..., 1, 0] = 0.0
    M[..., 1, 1] = e1y
    M[..., 1, 2] = e1z
    M[..., 2, 0] = ay * e1z - az * e1y
    M[..., 2, 1] = ax * -e1z
    M[..., 2, 2] = ax * e1y
    return M


def _ball_outlines(
    C: Array, r: Array, KT: Array
) -> tuple[Array, Array, NDArray[np.bool_], Array, Array]:
    """The projected outlines of balls: the one outline projection, for one tube or a batch.

    ``C`` (..., N, 3): ball centres in each camera's frame; ``r``: radii broadcastable to
    ``C[..., 0]``; ``KT``: the raster intrinsics transposed, broadcastable to (..., N, 3, 3).
    Returns the centres' unit directions ``a``, ``sin θ = r / d`` (``st``, 0 where ``inside``: the
    camera is in the ball and sees nothing but flame), the outline bases ``M``
    (:func:`_outline_basis`) and the outlines (..., N, m, 2) in raster coordinates. A ball's image
    is outlined by the rays that graze it: ``cos θ · a + sin θ · (cos φ e1 + sin φ e2)``."""
    inv = 1.0 / np.sqrt((C * C).sum(axis=-1))
    st = r * inv  # sin θ
    inside = st >= 1.0 - 1e-9
    st[inside] = 0.0
    a = C * inv[..., None]
    M = _outline_basis(a, st)
    Q = _PHI_MAT @ (M @ KT)  # (..., N, m, 3): homogeneous raster coordinates
    out = Q[..., :2] / np.maximum(Q[..., 2:], _MIN_RAY_Z)
    return a, st, inside, M, out


def tube_polygons(
    center: Array, radius: Array, views: ViewSet
) -> tuple[list[NDArray[Any]], list[int]]:
    """The tube's convex pieces projected into every view: hull polygons (k, 1, 2) in raster
    coordinates (float32, clockwise as seen in the image) and each one's view index.

    A pixel's ray meets a convex piece iff its undistorted position is in the perspective image of
    the piece, the convex hull of the images of its balls' outlines (and of the cut disk's rim).
    A ball's image is outlined by the rays that graze it: ``cos θ · a + sin θ · (cos φ e1 + sin φ
    e2)`` with ``a`` its centre's direction, ``sin θ = r / d`` (a 12-gon of the outline's area).
    """
    nv = len(views.rasters)
    n = center.shape[0]
    r = np.asarray(radius, dtype=np.float64)
    C = center @ views.RsT
    C += views.ts[:, None, :]  # (V, N, 3)
    a, st, inside, M, out64 = _ball_outlines(C, r, views.KT[:, None])
    any_inside = bool(inside.any())
    out = out64.astype(np.float32)  # (V, N, m, 2)
    # hull polygons are float32 (what cv2.convexHull returns for float32 points)
    polys: list[NDArray[Any]] = []
    pview: list[int] = []
    hull = cv2.convexHull
    if n == 1:
        for v in range(nv):
            polys.append(hull(out[v, 0]))
            pview.append(v)
    else:
        pairs = np.concatenate((out[:, 1:-1], out[:, 2:]), axis=2)  # segments 1 … n−2
        # the first segment: cut flat by the plane through center[0] perpendicular to it
        a0 = center[1] - center[0]
        seg0 = math.sqrt(float(a0 @ a0))
        if seg0 > 1e-12:
            rc, cone = _cut_radius(float(r[0]), float(r[1]), seg0)
            a0 = a0 / seg0
            ax0, ay0, az0 = float(a0[0]), float(a0[1]), float(a0[2])
            if abs(ax0) < 0.9:  # u1 = a0 × x̂
                u1x, u1y, u1z = 0.0, az0, -ay0
            else:  # u1 = a0 × ŷ
                u1x, u1y, u1z = -az0, 0.0, ax0
            nu = 1.0 / math.sqrt(u1x * u1x + u1y * u1y + u1z * u1z)
            u1 = np.array([u1x * nu, u1y * nu, u1z * nu])
            u2 = np.array(
                [ay0 * u1[2] - az0 * u1[1], az0 * u1[0] - ax0 * u1[2], ax0 * u1[1] - ay0 * u1[0]]
            )
            rim_H = center[0] + (rc * _AREA_SCALE) * (_COS[:, None] * u1 + _SIN[:, None] * u2)
            rim = rim_H @ views.RKT + views.tKT[:, None, :]  # (V, m, 3)
            rim_px = rim[..., :2] / np.maximum(rim[..., 2:], NEAR_M)
            np.maximum(rim_px, -CLIP, out=rim_px)
            np.minimum(rim_px, CLIP, out=rim_px)
            rim_px = rim_px.astype(np.float32)
            if not cone:
                # ball 0's outline points in front of the cut: (P − C0) ∝ cos θ·ring − sin θ·a
                a0c = views.Rs @ a0  # (V, 3)
                s0 = st[:, 0]
                ring = (
                    (_PHI_MAT[:, 1:] / _AREA_SCALE)
                    @ M[:, 0, 1:]
                    / np.where(s0 > 0, s0, 1.0)[:, None, None]
                )  # (V, m, 3) unit ring
                ct0 = np.sqrt(1.0 - s0 * s0)
                front = (ring @ a0c[..., None])[..., 0] * ct0[:, None] >= (
                    s0 * np.einsum("vk,vk->v", a[:, 0], a0c)
                )[:, None]
            for v in range(nv):
                pts = [rim_px[v], out[v, 1]]
                if not cone and front[v].any():
                    pts.append(out[v, 0][front[v]])
                polys.append(hull(np.concatenate(pts)))
                pview.append(v)
                polys.extend([hull(p) for p in pairs[v]])
                pview.extend([v] * (n - 2))
        else:
            for v in range(nv):
                for i in range(n - 2):
                    polys.append(hull(pairs[v, i]))
                pview.extend([v] * (n - 2))
    if any_inside:
        for vi in np.nonzero(inside.any(axis=1))[0]:
            v = int(vi)
            hgt, wd = views.rasters[v].size
            rect = [[-1, -1], [wd + 1, -1], [wd + 1, hgt + 1], [-1, hgt + 1]]
            polys.append(np.array(rect, np.float32).reshape(4, 1, 2))
            pview.append(int(v))
    return polys, pview


def tube_runs(
    center: Array, radius: Array, views: ViewSet
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The tube's silhouette in every view as coverage events (pos, sign) of the ViewSet's flat
    index (:func:`scan_events`; the silhouette is where the coverage is positive). This is the
    search's hot loop."""
    polys, pview = tube_polygons(center, radius, views)
    return polys_to_runs(polys, pview, views)


def polys_to_runs(
    polys: Sequence[Array], pview: Sequence[int], views: ViewSet
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Coverage events (:func:`scan_events`) in the ViewSet's flat index of clockwise convex
    polygons (raster coordinates), each in view ``pview[i]``."""
    if not polys:
        z = np.zeros(0, dtype=np.int64)
        return z, z
    counts = np.array([p.shape[0] for p in polys], dtype=np.int64)
    pv = np.asarray(pview, dtype=np.int64)
    return scan_events(
        np.concatenate(polys),
        counts,
        views.block_rows,
        views.block_cols,
        views.flat_base[pv],
        views.stride,
    )


def render_views(center: Array, radius: Array, views: ViewSet, read: bool = True) -> list[Mask]:
    """Silhouettes (real-image masks) of one tube in several views at once (compiled when
    :mod:`.tube_jit` is available; N >= 2 balls)."""
    c = np.asarray(center, dtype=np.float64)
    if tube_jit.available() and c.ndim == 2 and c.shape[0] >= 2:
        flat = tube_jit.raster(c, np.asarray(radius, dtype=np.float64).reshape(-1), views)
        return views.read(flat) if read else []
    pos, sign = tube_runs(center, radius, views)
    return views.masks(pos, sign) if read else []


def render_silhouette(
    center: Array,
    radius: Array,
    camera: PinholeCamera,
    T_cam_nozzle: Array,
    scale: int = 2,
) -> Mask:
    """Silhouette (height, width) bool of the tube (``center`` (N, 3) in {H}, ``radius`` (N,)).

    A pixel is set iff its back-projected ray meets the tube (the paper's re-projected silhouette),
    judged at the pixel centre's undistorted position rounded to the raster (1/``scale`` px).
    """
    vs = ViewSet([view_raster(camera, scale)], [T_cam_nozzle])
    return render_views(
        np.asarray(center, dtype=np.float64), np.asarray(radius, dtype=np.float64), vs
    )[0]


# --- batched scoring: many candidate tubes per numpy pass ---------------------------------------
#
# The search scores candidates in batches. Each piece's convex hull is approximated from inside by
# its support points in ``_HULL_DIRS`` fixed directions (the point set's extreme point along each
# direction, in angular order: a convex polygon whose vertices are hull vertices, clockwise in the
# image since y points down); scan conversion and the union sums are exact w.r.t. that polygon.

_HULL_DIRS = 32
_HULL_THETA = np.linspace(0.0, 2 * np.pi, _HULL_DIRS, endpoint=False)
_HULL_DT = np.column_stack([np.cos(_HULL_THETA), np.sin(_HULL_THETA)])  # (J, 2)


def _support_polygons(pts: Array) -> Array:
    """Support-point polygons (..., J, 2) of point sets (..., m, 2)."""
    dots = _HULL_DT @ np.swapaxes(pts, -1, -2)  # (..., J, m)
    idx = dots.argmax(axis=-1)  # (..., J)
    m = pts.shape[-2]
    flat = pts.reshape(-1, 2)
    idx += (np.arange(flat.shape[0] // m, dtype=np.intp) * m).reshape(idx.shape[:-1] + (1,))
    out: Array = flat[idx]
    return out


def tube_runs_batch(
    centers: Array, radii: Array, views: ViewSet
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
    """Coverage events of ``K`` tubes (``centers`` (K, N, 3), ``radii`` (K, N), N >= 2) in every
    view; candidate k's events are offset by ``k · views.size``. ``ok`` (K,) is False for the
    candidates this path does not handle (a camera inside a ball, a degenerate first segment):
    their events are empty and they must be scored by :func:`tube_runs`."""
    n = centers.shape[1]
    nv = len(views.rasters)
    r = np.asarray(radii, dtype=np.float64)
    C = np.einsum("knj,vij->kvni", centers, views.Rs)
    C += views.ts[None, :, None, :]  # (K, V, N, 3)
    a, st, inside, M, out = _ball_outlines(C, r[:, None, :], views.KT[None, :, None])
    a0 = centers[:, 1] - centers[:, 0]  # (K, 3)
    seg0 = np.sqrt((a0 * a0).sum(axis=-1))
    ok = ~inside.any(axis=(1, 2)) & (seg0 > 1e-12)
    # the first segment: cut disk rim, ball 1's outline, ball 0's outline in front of the cut
    r0, r1 = r[:, 0], r[:, 1]
    seg0s = np.where(seg0 > 1e-12, seg0, 1.0)
    sin_phi = (r0 - r1) / seg0s
    cone = (seg0 > np.abs(r0 - r1)) & (sin_phi <= 0)
    rc = np.where(cone, r0 / np.sqrt(np.maximum(1 - sin_phi * sin_phi, 1e-300)), r0)
    a0 = a0 / seg0s[:, None]
    ax0, ay0, az0 = a0[:, 0], a0[:, 1], a0[:, 2]
    use_x = np.abs(ax0) < 0.9
    zero = np.zeros_like(ax0)
    u1 = np.where(
        use_x[:, None],
        np.column_stack([zero, az0, -ay0]),
        np.column_stack([-az0, zero, ax0]),
    )
    u1 /= np.sqrt((u1 * u1).sum(axis=-1))[:, None]
    u2 = np.column_stack(
        [
            ay0 * u1[:, 2] - az0 * u1[:, 1],
            az0 * u1[:, 0] - ax0 * u1[:, 2],
            ax0 * u1[:, 1] - ay0 * u1[:, 0],
        ]
    )
    rim_H = centers[:, 0, None, :] + (rc * _AREA_SCALE)[:, None, None] * (
        _COS[None, :, None] * u1[:, None, :] + _SIN[None, :, None] * u2[:, None, :]
    )  # (K, m, 3)
    rim = np.einsum("kmj,vji->kvmi", rim_H, views.RKT) + views.tKT[None, :, None, :]
    rim_px = rim[..., :2] / np.maximum(rim[..., 2:], NEAR_M)
    np.clip(rim_px, -CLIP, CLIP, out=rim_px)
    a0c = np.einsum("vij,kj->kvi", views.Rs, a0)  # (K, V, 3)
    s0 = st[:, :, 0]
    ring = (
        (_PHI_MAT[:, 1:] / _AREA_SCALE)
        @ M[:, :, 0, 1:]
        / np.where(s0 > 0, s0, 1.0)[..., None, None]
    )  # (K, V, m, 3)
    ct0 = np.sqrt(1.0 - s0 * s0)
    front = (ring @ a0c[..., None])[..., 0] * ct0[..., None] >= (
        s0 * np.einsum("kvi,kvi->kv", a[:, :, 0], a0c)
    )[..., None]
    front &= ~cone[:, None, None]
    ball0 = np.where(front[..., None], out[:, :, 0], out[:, :, 1, :1])
    first = np.concatenate((rim_px, out[:, :, 1], ball0), axis=2)  # (K, V, 3m, 2)
    polys0 = _support_polygons(first)[:, :, None]  # (K, V, 1, J, 2)
    if n > 2:
        pairs = np.concatenate((out[:, :, 1:-1], out[:, :, 2:]), axis=3)  # (K, V, n-2, 2m, 2)
        polys = np.concatenate((polys0, _support_polygons(pairs)), axis=2)
    else:
        polys = polys0
    polys = polys[ok]  # (K', V, S, J, 2)
    S = polys.shape[2]
    kk = np.flatnonzero(ok)
    base = (kk[:, None, None] * views.size + views.flat_base[None, :nv, None]) + np.zeros(
        (1, 1, S), dtype=np.int64
    )
    P = base.size
    pos, sign = scan_events(
        polys.reshape(-1, 2),
        np.full(P, _HULL_DIRS, dtype=np.int64),
        views.block_rows,
        views.block_cols,
        base.reshape(-1),
        views.stride,
    )
    return pos, sign, ok


_RING_PHI = np.linspace(0, 2 * np.pi, 32, endpoint=False)
_RING_COS = np.cos(_RING_PHI)
_RING_SIN = np.sin(_RING_PHI)


def render_cylinder(
    radius_m: float,
    z0_m: float,
    z1_m: float,
    camera: PinholeCamera,
    T_cam_nozzle: Array,
    scale: int = 1,
) -> Mask:
    """Silhouette of the solid cylinder ``x²+y² ≤ r², z0 ≤ z ≤ z1`` in {H}, clipped at the near plane."""
    ras = view_raster(camera, scale)
    ring = np.zeros((_RING_COS.size, 3))  # the same values as a ring built from linspace anew
    np.multiply(radius_m, _RING_COS, out=ring[:, 0])
    np.multiply(radius_m, _RING_SIN, out=ring[:, 1])
    a = ring.copy()
    a[:, 2] = z0_m
    b = ring
    b[:, 2] = z1_m
    R = T_cam_nozzle[:3, :3]
    t = T_cam_nozzle[:3, 3]
    A = a @ R.T + t
    B = b @ R.T + t
    near = 0.005
    za, zb = A[:, 2], B[:, 2]
    keep_a = za >= near
    keep_b = zb >= near
    cross = keep_a != keep_b
    s = np.where(cross, (near - za) / np.where(cross, zb - za, 1.0), 0.0)
    Xc = A + s[:, None] * (B - A)
    pts = np.concatenate([A[keep_a], B[keep_b], Xc[cross]])
    if pts.shape[0] < 3:
        return np.zeros(camera.shape, dtype=bool)
    hull = cv2.convexHull(ras.to_raster(pts).astype(np.float32))
    return ras.render([hull.reshape(-1, 2)])
