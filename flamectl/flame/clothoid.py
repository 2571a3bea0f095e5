"""The ``clothoid`` centre curve: a jet bent progressively by a cross-flow (curvature growing
linearly along the flame, zero at the nozzle), leaving the nozzle along +Z.

The tangent turns by ``theta(t) = Θ t²`` at arc-length fraction ``t`` (Θ: the tangent's total turn
at the tip), in the plane through +Z and the tip. The circular arc turns uniformly (``Θ t``);
this curve stays straight near the nozzle, where the jet's momentum dominates, and hooks near the
tip, where buoyancy and wind take over. Like the arc it is fixed by its tip, so the fit searches it
the same way; the chord angle of a tip maps to Θ through a monotone table.

Positions are Fresnel integrals: with ``a = sqrt(2Θ/π)``,
``∫₀ᵗ sin(Θτ²) dτ = S(a t)/a``, ``∫₀ᵗ cos(Θτ²) dτ = C(a t)/a`` (``scipy.special.fresnel``), with
their Taylor series near Θ = 0, so the straight limit is exact.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.errors import GeometryError

Array = NDArray[np.float64]

_SMALL = 1e-3  # Θ below which the series are used (their error is far below a micrometre per metre)
_MIN_Z = 1e-6
_N_THETA = 4001
THETA_STEP = 3.0 * math.pi / 2.0 / (_N_THETA - 1)
"""The step (rad) of the tables' uniform Θ grid over [0, 3π/2] (:func:`_table`)."""


def _integrals(theta: Array, t: Array) -> tuple[Array, Array]:
    """(∫₀ᵗ sin(Θτ²) dτ, ∫₀ᵗ cos(Θτ²) dτ) for Θ (K, 1) and t (K, M) or broadcastable."""
    from scipy.special import fresnel  # on first use: scipy.special costs ~0.35 s of start-up

    theta = np.asarray(theta, dtype=np.float64)
    small = theta < _SMALL
    th = np.where(small, 1.0, theta)
    a = np.sqrt(2.0 * th / math.pi)
    S, C = fresnel(a * t)
    t3 = t * t * t
    hs = np.where(small, theta * t3 / 3.0 - theta**3 * t3 * t3 * t / 42.0, S / a)
    hc = np.where(small, t - theta**2 * t3 * t * t / 10.0, C / a)
    return hs, hc


def _table(t_ref: float) -> tuple[Array, Array, Array]:
    """Θ (n,), the chord angle at fraction ``t_ref`` (n,) over the range where it grows with Θ,
    and the chord length over L there."""
    theta = np.linspace(0.0, 3.0 * math.pi / 2.0, _N_THETA)
    hs, hc = _integrals(theta, np.full_like(theta, t_ref))
    phi = np.arctan2(hs, hc)
    grows = np.flatnonzero(np.diff(phi) <= 0.0)
    n = int(grows[0]) + 1 if grows.size else theta.size
    return theta[:n], phi[:n], np.hypot(hs, hc)[:n]


@functools.cache
def _tables() -> tuple[tuple[Array, Array, Array], tuple[Array, Array, Array]]:
    """The tip (t = 1) and midpoint (t = ½) tables, built on first use (they need
    scipy.special, ~0.35 s of start-up that a fit of another family never uses)."""
    return _table(1.0), _table(0.5)


@functools.lru_cache(maxsize=16)
def _fraction_table(u_bytes: bytes) -> tuple[Array, Array]:
    u = np.frombuffer(u_bytes, dtype=np.float64)
    theta = _tables()[0][0]
    hs, hc = _integrals(theta[:, None], u[None, :])
    hs, hc = np.ascontiguousarray(hs), np.ascontiguousarray(hc)
    hs.setflags(write=False)
    hc.setflags(write=False)
    return hs, hc


def fraction_table(u: Array) -> tuple[Array, Array]:
    """The position integrals (``∫₀ᵗ sin``, ``∫₀ᵗ cos``), each (n, M), on the tip table's Θ grid
    (step :data:`THETA_STEP`) at the fractions ``u`` (M,): the search evaluates its fixed
    fractions by linear interpolation in Θ (error below 4e-8 of the length: the integrands'
    second Θ-derivative is at most 1/5), the same in Python and in the compiled kernel
    (:mod:`.tube_jit`). Cached per ``u`` (read-only arrays)."""
    return _fraction_table(np.ascontiguousarray(u, dtype=np.float64).tobytes())


def _interp_theta(theta: Array, hs_tab: Array, hc_tab: Array) -> tuple[Array, Array]:
    """(hs, hc) (K, M) of Θ (K,) by linear interpolation of :func:`fraction_table`'s rows."""
    g = theta / THETA_STEP
    i = np.clip(np.floor(g).astype(np.int64), 0, hs_tab.shape[0] - 2)
    w = (g - i)[:, None]
    hs = hs_tab[i] + w * (hs_tab[i + 1] - hs_tab[i])
    hc = hc_tab[i] + w * (hc_tab[i + 1] - hc_tab[i])
    return hs, hc


def __getattr__(name: str) -> float:
    """``MAX_TIP_ANGLE_RAD``: the chord angle of the most hooked clothoid (from the tables)."""
    if name == "MAX_TIP_ANGLE_RAD":
        return float(_tables()[0][1][-1])
    msg = f"module {__name__!r} has no attribute {name!r}"
    raise AttributeError(msg)


@dataclass(frozen=True)
class ClothoidCurve:
    """A clothoid from the nozzle: tangent +Z at the nozzle, total turn ``theta`` (rad) in the
    plane of +Z and ``e`` (unit (3,), horizontal in {H}), length ``length`` (m)."""

    theta: float
    e: Array
    length: float

    def _fr(self, s: ArrayLike) -> Array:
        s = np.asarray(s, dtype=np.float64).reshape(-1)
        return np.asarray(s / self.length if self.length > 0 else s * 0.0, dtype=np.float64)

    def points(self, s: ArrayLike) -> Array:
        t = self._fr(s)
        hs, hc = _integrals(np.full_like(t, self.theta), t)
        out = np.empty((t.size, 3))
        out[:, :2] = (self.length * hs)[:, None] * self.e[None, :2]
        out[:, 2] = self.length * hc
        return out

    def tangents(self, s: ArrayLike) -> Array:
        a = self.theta * self._fr(s) ** 2
        out = np.empty((a.size, 3))
        out[:, :2] = np.sin(a)[:, None] * self.e[None, :2]
        out[:, 2] = np.cos(a)
        return out

    def record_params(self) -> dict[str, Any]:
        mid = self.points([0.5 * self.length])[0]
        return {
            "midpoint": [float(v) for v in mid],
            "alpha": None,
            "beta": float(math.atan2(self.e[1], self.e[0])),
            "r": None,
        }


class ClothoidFamily:
    """Clothoids parametrised by their tip (3,) in {H} (the search's variables map to a tip)."""

    name = "clothoid"
    n_params = 3

    def from_params(self, p: ArrayLike) -> ClothoidCurve:
        T = np.asarray(p, dtype=np.float64).reshape(-1)
        if T.shape != (3,) or not np.all(np.isfinite(T)):
            msg = f"clothoid tip: expected 3 finite numbers, got {T.tolist()}"
            raise GeometryError(msg)
        rho = math.hypot(float(T[0]), float(T[1]))
        n = math.hypot(rho, float(T[2]))
        if n < _MIN_Z:
            return ClothoidCurve(0.0, np.array([1.0, 0.0, 0.0]), _MIN_Z)
        (t_theta, t_phi, t_chord), _ = _tables()
        phi = min(math.atan2(rho, float(T[2])), float(t_phi[-1]))
        theta = float(np.interp(phi, t_phi, t_theta))
        chord = float(np.interp(phi, t_phi, t_chord))
        e = np.array([T[0] / rho, T[1] / rho, 0.0]) if rho > 1e-15 else np.array([1.0, 0.0, 0.0])
        return ClothoidCurve(theta, e, n / chord)

    def params_from_midpoint(self, X_M: ArrayLike) -> Array:
        X = np.asarray(X_M, dtype=np.float64).reshape(-1)
        if X.shape != (3,) or not np.all(np.isfinite(X)):
            msg = f"clothoid midpoint: expected 3 finite numbers, got {X.tolist()}"
            raise GeometryError(msg)
        rho = math.hypot(float(X[0]), float(X[1]))
        n = math.hypot(rho, float(X[2]))
        _, (m_theta, m_phi, m_chord) = _tables()
        phi = min(math.atan2(rho, float(X[2])), float(m_phi[-1]))
        theta = float(np.interp(phi, m_phi, m_theta))
        length = n / float(np.interp(phi, m_phi, m_chord))
        e = np.array([X[0] / rho, X[1] / rho, 0.0]) if rho > 1e-15 else np.array([1.0, 0.0, 0.0])
        c = ClothoidCurve(theta, e, length)
        return np.asarray(c.points([length])[0], dtype=np.float64)

    def params_from_tip(self, tip: ArrayLike) -> Array:
        return np.asarray(tip, dtype=np.float64).reshape(-1).copy()

    def points_from_tip(self, tip: ArrayLike, u: Array) -> tuple[Array, float]:
        """Points (M, 3) at fractions ``u`` of the clothoid ending at ``tip``, and its length."""
        pts, lengths = self.points_from_tips(np.asarray(tip, dtype=np.float64)[None], u)
        return pts[0], float(lengths[0])

    def points_from_tips(self, tips: Array, u: Array) -> tuple[Array, Array]:
        """Points (K, M, 3) and lengths (K,) of the clothoids ending at ``tips`` (K, 3); a tip
        more hooked than :data:`MAX_TIP_ANGLE_RAD` gives NaN points (no clothoid ends there).
        The search's path: positions interpolated in Θ (:func:`fraction_table`), as the
        compiled kernel does."""
        T = np.asarray(tips, dtype=np.float64)
        rho = np.hypot(T[:, 0], T[:, 1])
        n = np.maximum(np.hypot(rho, T[:, 2]), _MIN_Z)
        phi = np.arctan2(rho, T[:, 2])
        (t_theta, t_phi, t_chord), _ = _tables()
        theta = np.interp(phi, t_phi, t_theta)
        length = n / np.interp(phi, t_phi, t_chord)
        hs, hc = _interp_theta(theta, *fraction_table(u))
        rs = np.where(rho > 1e-15, rho, 1.0)
        ex = np.where(rho > 1e-15, T[:, 0] / rs, 1.0)
        ey = np.where(rho > 1e-15, T[:, 1] / rs, 0.0)
        out = np.empty((T.shape[0], u.size, 3))
        h = length[:, None] * hs
        out[..., 0] = h * ex[:, None]
        out[..., 1] = h * ey[:, None]
        out[..., 2] = length[:, None] * hc
        out[phi > float(t_phi[-1])] = np.nan  # MAX_TIP_ANGLE_RAD
        return out, length
