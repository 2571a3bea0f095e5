"""Scoring a fitted flame tube against the simulator's true flame in 3-D, and the tube occupancy of
the capture spec (``../shared/spec/capture-format.md``).

The simulator's own implementation, on purpose: it must not share code (or mistakes) with the
estimator's tube (:mod:`flamectl.flame`) that it scores.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.geometry.transforms import transform_points

Array = NDArray[np.float64]


class TrueVolume(Protocol):
    """A true flame for :func:`compare_fit`: :class:`~.flame.FlameTruth` or :class:`TubeTruth`."""

    @property
    def center(self) -> Array:
        """Centre polyline (N, 3), m, in the true nozzle frame {H}."""

    def inside(self, points_in_nozzle: ArrayLike) -> NDArray[np.bool_]: ...

    def bounds(self, margin_m: float = 0.03) -> tuple[Array, Array]: ...


def _round_cone_sdf(P: Array, a: Array, b: Array, ra: float, rb: float) -> Array:
    """Signed distance of points (P, 3) to the convex hull of balls (a, ra) and (b, rb)."""
    ba = b - a
    l2 = float(ba @ ba)
    rr = ra - rb
    a2 = l2 - rr * rr
    pa = P - a
    y = pa @ ba
    z = y - l2
    x2 = np.sum((pa * l2 - y[:, None] * ba) ** 2, axis=1)
    y2 = y * y * l2
    z2 = z * z * l2
    k = np.sign(rr) * rr * rr * x2
    il2 = 1.0 / l2
    d_side = (np.sqrt(np.maximum(x2 * a2 * il2, 0.0)) + y * rr) * il2 - ra
    d_b = np.sqrt(x2 + z2) * il2 - rb
    d_a = np.sqrt(x2 + y2) * il2 - ra
    return np.where(np.sign(z) * a2 * z2 > k, d_b, np.where(np.sign(y) * a2 * y2 < k, d_a, d_side))


def tube_inside(points: ArrayLike, center: ArrayLike, radius: ArrayLike) -> NDArray[np.bool_]:
    """Occupancy of the capture spec's tube: the union of round cones (convex hulls of consecutive
    balls) along the polyline, the first one cut flat by the plane through ``center[0]``
    perpendicular to the first segment. Points (P, 3), centre (N, 3), radii (N,), one frame."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    C = np.asarray(center, dtype=np.float64).reshape(-1, 3)
    R = np.asarray(radius, dtype=np.float64).reshape(-1)
    if C.shape[0] == 1:
        return np.asarray(np.linalg.norm(P - C[0], axis=1) <= R[0])
    inside = np.zeros(P.shape[0], dtype=bool)
    for i in range(C.shape[0] - 1):
        a, b = C[i], C[i + 1]
        if float(np.linalg.norm(b - a)) < 1e-12:
            continue
        r = max(float(R[i]), float(R[i + 1]))
        lo, hi = np.minimum(a, b) - r, np.maximum(a, b) + r
        idx = np.flatnonzero(np.all((lo <= P) & (hi >= P), axis=1) & ~inside)
        if idx.size == 0:
            continue
        Q = P[idx]
        ins = _round_cone_sdf(Q, a, b, float(R[i]), float(R[i + 1])) <= 0.0
        if i == 0:
            ins &= (Q - a) @ (b - a) >= 0.0
        inside[idx[ins]] = True
    return inside


@dataclass(frozen=True, eq=False)
class TubeTruth:
    """A true flame given as a tube (``center`` (N, 3), ``radius`` (N,), {H}) — e.g. the
    ``sim_truth`` record ``flamectl capture`` stores with each simulated frame. Same interface as
    :class:`~.flame.FlameTruth` for :func:`compare_fit` (its occupancy is the tube's, not the isotherm's)."""

    center: Array
    radius: Array

    @classmethod
    def from_record(cls, rec: dict[str, Any]) -> TubeTruth:
        return cls(
            np.asarray(rec["center"], dtype=np.float64), np.asarray(rec["radius"], dtype=np.float64)
        )

    def inside(self, points_in_nozzle: ArrayLike) -> NDArray[np.bool_]:
        return tube_inside(points_in_nozzle, self.center, self.radius)

    def bounds(self, margin_m: float = 0.03) -> tuple[Array, Array]:
        r = float(np.max(self.radius)) if self.radius.size else 0.0
        return self.center.min(axis=0) - r - margin_m, self.center.max(axis=0) + r + margin_m


def compare_fit(
    truth: TrueVolume,
    center: ArrayLike,
    radius: ArrayLike,
    *,
    T_truth_fit: ArrayLike | None = None,
    voxel_m: float = 0.005,
) -> dict[str, float]:
    """3-D agreement of a fitted tube with the true flame.

    ``center`` (N, 3) and ``radius`` (N,) as in ``fits.jsonl`` (the fit's nozzle frame);
    ``T_truth_fit`` maps them into the true nozzle frame (default identity: the believed {H} is the
    physical nozzle). Returns ``iou3d`` (voxel IoU of the fitted tube with the true threshold
    isotherm), ``center_rms_m`` (RMS distance of the true centre line's points to the fitted centre
    polyline), ``tip_error_m`` (distance between the tips), ``midpoint_error_m`` (distance between
    the points halfway along each centre line) and ``length_error_m`` (fitted minus true length).
    """
    C = np.asarray(center, dtype=np.float64).reshape(-1, 3)
    R = np.asarray(radius, dtype=np.float64).reshape(-1)
    if T_truth_fit is not None:
        C = transform_points(np.asarray(T_truth_fit, dtype=np.float64), C)
    lo_t, hi_t = truth.bounds()
    rmax = float(np.max(R)) if R.size else 0.0
    lo = np.minimum(lo_t, C.min(axis=0) - rmax - 0.01)
    hi = np.maximum(hi_t, C.max(axis=0) + rmax + 0.01)
    axes = [np.arange(lo[i], hi[i] + voxel_m, voxel_m) for i in range(3)]
    n = np.prod([len(a) for a in axes])
    if n > 3_000_000:  # keep it bounded: coarsen
        f = (n / 3_000_000) ** (1 / 3)
        axes = [np.arange(lo[i], hi[i] + voxel_m * f, voxel_m * f) for i in range(3)]
    X = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    # cheap pre-filter: only points near either centre line can be inside either volume
    fit_in = tube_inside(X, C, R)
    true_in = truth.inside(X)
    inter = np.count_nonzero(true_in & fit_in)
    union = np.count_nonzero(true_in | fit_in)
    dists = _dist_to_polyline(truth.center, C)
    mid_t = _point_at_fraction(truth.center, 0.5)
    mid_f = _point_at_fraction(C, 0.5)
    return {
        "iou3d": float(inter / union) if union else 0.0,
        "center_rms_m": float(np.sqrt(np.mean(dists**2))),
        "tip_error_m": float(np.linalg.norm(C[-1] - truth.center[-1])),
        "midpoint_error_m": float(np.linalg.norm(mid_t - mid_f)),
        "length_error_m": float(polyline_length(C) - polyline_length(truth.center)),
    }


def polyline_length(C: Array) -> float:
    """Length (m) of the polyline through the points ``C`` (N, 3)."""
    return float(np.sum(np.linalg.norm(np.diff(C, axis=0), axis=1)))


def _point_at_fraction(C: Array, f: float) -> Array:
    seg = np.linalg.norm(np.diff(C, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = f * cum[-1]
    return np.array([np.interp(s, cum, C[:, i]) for i in range(3)])


def _dist_to_polyline(P: Array, C: Array) -> Array:
    best = np.full(P.shape[0], np.inf)
    for a, b in itertools.pairwise(C):
        ab = b - a
        L2 = float(ab @ ab)
        t = np.clip(((P - a) @ ab) / L2, 0.0, 1.0) if L2 > 0 else np.zeros(P.shape[0])
        d = np.linalg.norm(P - (a + t[:, None] * ab), axis=1)
        best = np.minimum(best, d)
    return best
