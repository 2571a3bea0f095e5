"""Lines and rays in 3-D: closest points, distances (vectorised)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def closest_points_lines(
    p1: ArrayLike, d1: ArrayLike, p2: ArrayLike, d2: ArrayLike
) -> tuple[Array, Array, Array, Array]:
    """Closest points between pairs of infinite lines ``p1 + s d1`` and ``p2 + t d2``.

    All arguments broadcast against each other, shape (..., 3). Parallel lines get s = 0.

    Returns
    -------
    X1, X2 : ndarray, shape (..., 3)
        The closest point on each line.
    s, t : ndarray, shape (...)
        Their line parameters (in units of |d|).
    """
    p1 = np.asarray(p1, dtype=np.float64)
    d1 = np.asarray(d1, dtype=np.float64)
    p2 = np.asarray(p2, dtype=np.float64)
    d2 = np.asarray(d2, dtype=np.float64)
    w0 = p1 - p2
    a = np.sum(d1 * d1, axis=-1)
    b = np.sum(d1 * d2, axis=-1)
    c = np.sum(d2 * d2, axis=-1)
    d = np.sum(d1 * w0, axis=-1)
    e = np.sum(d2 * w0, axis=-1)
    denom = a * c - b * b
    parallel = denom <= 1e-12 * np.maximum(a * c, 1e-300)
    safe = np.where(parallel, 1.0, denom)
    s = np.where(parallel, 0.0, (b * e - c * d) / safe)
    t = np.where(parallel, e / np.where(c > 0, c, 1.0), (a * e - b * d) / safe)
    X1 = p1 + s[..., None] * d1
    X2 = p2 + t[..., None] * d2
    return X1, X2, s, t


def point_line_distance(points: ArrayLike, p: ArrayLike, d: ArrayLike) -> Array:
    """Distance (same unit as the input) from points (..., 3) to the line ``p + t d``."""
    P = np.asarray(points, dtype=np.float64)
    dd = np.asarray(d, dtype=np.float64)
    dd = dd / np.linalg.norm(dd, axis=-1, keepdims=True)
    v = P - np.asarray(p, dtype=np.float64)
    return np.asarray(
        np.linalg.norm(v - np.sum(v * dd, axis=-1, keepdims=True) * dd, axis=-1), dtype=np.float64
    )


def ray_angle_rad(d1: ArrayLike, d2: ArrayLike) -> Array:
    """Acute angle (radians) between line directions, as the paper's θ = acos(|v₁ᵀv₂| / |v₁||v₂|)."""
    a = np.asarray(d1, dtype=np.float64)
    b = np.asarray(d2, dtype=np.float64)
    cos = np.abs(np.sum(a * b, axis=-1)) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.asarray(np.arccos(np.clip(cos, 0.0, 1.0)), dtype=np.float64)


def polyline_length(points: ArrayLike) -> float:
    """Length (m) of the polyline through ``points`` (N, D), N ≥ 1 (0 for a single point)."""
    p = np.asarray(points, dtype=np.float64)
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
