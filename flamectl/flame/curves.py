"""Centre-curve models of the flame, in the nozzle frame {H} (metres).

A curve family turns a parameter vector into a :class:`CenterCurve`. Both built-in families are
parametrised by the curve's midpoint ``X_M`` (the paper's choice), so the search is the same for
both and the models differ only in the curve:

- ``arc`` — the paper's circular arc that leaves the nozzle tangent to +Z, through ``X_M``.
  ``alpha = 4 asin(|X_M[:2]| / |X_M|)``, ``beta = atan2(y, x)``, ``r = (|X_M| / 2) / sin(alpha / 4)``.
  Points are evaluated with sinc forms, so the straight limit (alpha → 0, r → ∞) is exact and
  finite: the arc becomes the segment from the nozzle to ``2 X_M``.
- ``line`` — the straight baseline: the segment from the nozzle to ``2 X_M`` (any direction).
- ``clothoid`` — curvature growing linearly from zero at the nozzle (:mod:`.clothoid`): a jet
  bent progressively by a cross-flow; parametrised by its tip.

New families register in :data:`CURVES`; :data:`MODEL_SETS` names sets of them that a fit
chooses from (``auto``: arc or clothoid, whichever fits the silhouettes better).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.errors import GeometryError
from flamectl.flame.clothoid import ClothoidFamily

Array = NDArray[np.float64]

_MIN_NORM = 1e-6


def _sinc(x: Array | float) -> Array:
    """sin(x)/x, 1 at 0 (Taylor series near 0, so no 0/0)."""
    a = np.asarray(x, dtype=np.float64)
    small = np.abs(a) < 1e-4
    safe = np.where(small, 1.0, a)
    return np.asarray(np.where(small, 1.0 - a * a / 6.0, np.sin(safe) / safe), dtype=np.float64)


class CenterCurve(Protocol):
    """A flame centre curve starting at the nozzle (the origin of {H})."""

    @property
    def length(self) -> float:
        """Arc length (m)."""
        ...

    def points(self, s: ArrayLike) -> Array:
        """Points at arc lengths ``s`` (shape (N,)), shape (N, 3)."""
        ...

    def tangents(self, s: ArrayLike) -> Array:
        """Unit tangents at arc lengths ``s``, shape (N, 3)."""
        ...

    def record_params(self) -> dict[str, Any]:
        """The spec's model-specific keys (``midpoint``, ``alpha``, ``beta``, ``r``; None if n/a)."""
        ...


class CurveFamily(Protocol):
    """Builds curves of one kind from a parameter vector (the search variables)."""

    name: str
    n_params: int

    def from_params(self, p: ArrayLike) -> CenterCurve:
        """The curve of parameter vector ``p`` (shape (n_params,)); clamps to the valid set."""
        ...

    def params_from_midpoint(self, X_M: ArrayLike) -> Array:
        """Parameters of the curve whose midpoint is ``X_M`` (3,) in {H}."""
        ...

    def params_from_tip(self, tip: ArrayLike) -> Array:
        """Parameters of the curve that ends at ``tip`` (3,) in {H}."""
        ...


def _sinc1(x: float) -> float:
    return 1.0 - x * x / 6.0 if abs(x) < 1e-4 else math.sin(x) / x


@dataclass(frozen=True)
class ArcCurve:
    """Circular arc from the nozzle, tangent to +Z, with midpoint ``X_M`` (3,) in {H}.

    ``kappa`` = 1/r is 0 for the straight limit; ``beta`` is 0 then. Derived values are computed
    once, at construction (the search builds thousands of these).
    """

    X_M: Array
    alpha: float = field(init=False)
    kappa: float = field(init=False)
    length: float = field(init=False)
    _e: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        X = self.X_M
        n = math.sqrt(float(X[0] * X[0] + X[1] * X[1] + X[2] * X[2]))
        rho = math.hypot(float(X[0]), float(X[1]))
        q = math.asin(min(max(rho / n, 0.0), 1.0)) if n > 0 else 0.0  # α/4
        object.__setattr__(self, "alpha", 4.0 * q)
        object.__setattr__(self, "kappa", 2.0 * math.sin(q) / n if n > 0 else 0.0)
        object.__setattr__(self, "length", 2.0 * n / _sinc1(q))
        e = np.array([X[0] / rho, X[1] / rho, 0.0]) if rho > 1e-15 else np.array([1.0, 0.0, 0.0])
        object.__setattr__(self, "_e", e)

    @property
    def beta(self) -> float:
        """Rotation of the bending plane about Z (rad)."""
        return float(np.arctan2(self.X_M[1], self.X_M[0]))

    @property
    def radius(self) -> float:
        """Arc radius r (m); inf when straight."""
        k = self.kappa
        return float("inf") if k <= 0 else 1.0 / k

    def _frame(self) -> tuple[Array, Array]:
        return self._e, np.array([0.0, 0.0, 1.0])

    def points(self, s: ArrayLike) -> Array:
        s = np.asarray(s, dtype=np.float64).reshape(-1)
        k = self.kappa
        x = k * s / 2.0
        h = s * np.sin(x) * _sinc(x)  # 2 sin²(κs/2)/κ
        z = s * _sinc(k * s)  # sin(κs)/κ
        out = np.empty((s.size, 3))
        out[:, 0] = h * self._e[0]
        out[:, 1] = h * self._e[1]
        out[:, 2] = z
        return out

    def tangents(self, s: ArrayLike) -> Array:
        s = np.asarray(s, dtype=np.float64).reshape(-1)
        a = self.kappa * s
        e, ez = self._frame()
        return np.asarray(np.sin(a)[:, None] * e + np.cos(a)[:, None] * ez, dtype=np.float64)

    def record_params(self) -> dict[str, Any]:
        r = self.radius
        return {
            "midpoint": [float(v) for v in self.X_M],
            "alpha": self.alpha,
            "beta": self.beta,
            "r": r if np.isfinite(r) else None,
        }


@dataclass(frozen=True)
class LineCurve:
    """Straight segment from the nozzle to ``2 X_M`` (the baseline)."""

    X_M: Array

    @property
    def length(self) -> float:
        return 2.0 * float(np.linalg.norm(self.X_M))

    def _u(self) -> Array:
        return np.asarray(self.X_M / np.linalg.norm(self.X_M), dtype=np.float64)

    def points(self, s: ArrayLike) -> Array:
        s = np.asarray(s, dtype=np.float64).reshape(-1)
        return np.asarray(s[:, None] * self._u(), dtype=np.float64)

    def tangents(self, s: ArrayLike) -> Array:
        s = np.asarray(s, dtype=np.float64).reshape(-1)
        return np.asarray(np.tile(self._u(), (s.size, 1)), dtype=np.float64)

    def record_params(self) -> dict[str, Any]:
        return {"midpoint": [float(v) for v in self.X_M], "alpha": None, "beta": None, "r": None}


def _as_point(p: ArrayLike, what: str) -> Array:
    a = np.asarray(p, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not math.isfinite(float(a[0] + a[1] + a[2])):
        msg = f"{what}: expected 3 finite numbers, got {a.tolist()}"
        raise GeometryError(msg)
    return a


class ArcFamily:
    """The paper's circular arc, parametrised by its midpoint ``X_M`` (its z is kept > 0)."""

    name = "arc"
    n_params = 3

    def from_params(self, p: ArrayLike) -> ArcCurve:
        X = _as_point(p, "arc midpoint").copy()
        X[2] = max(X[2], _MIN_NORM)  # the arc bends at most a half turn up to its midpoint
        return ArcCurve(X)

    def params_from_midpoint(self, X_M: ArrayLike) -> Array:
        return self.from_params(X_M).X_M

    def params_from_tip(self, tip: ArrayLike) -> Array:
        T = _as_point(tip, "arc tip")
        tx, ty, tz = float(T[0]), float(T[1]), max(float(T[2]), _MIN_NORM)
        n = math.sqrt(tx * tx + ty * ty + tz * tz)
        rho = math.hypot(tx, ty)
        half_alpha = math.asin(min(rho / n, 1.0))  # the chord to the tip makes α/2 with +Z
        k = 2.0 * math.sin(half_alpha) / n
        half = 0.5 * n / _sinc1(half_alpha)
        x = k * half / 2.0
        h = half * math.sin(x) * _sinc1(x)
        z = half * _sinc1(k * half)
        ex, ey = (tx / rho, ty / rho) if rho > 1e-15 else (1.0, 0.0)
        return np.array([h * ex, h * ey, z])

    def points_from_tip(self, tip: ArrayLike, u: Array) -> tuple[Array, float]:
        """Points (M, 3) at arc-length fractions ``u`` (M,) of the arc that ends at ``tip``, and
        its length (the search's fast path: no curve object)."""
        t = np.asarray(tip, dtype=np.float64)
        tx, ty, tz = float(t[0]), float(t[1]), max(float(t[2]), _MIN_NORM)
        rho = math.hypot(tx, ty)
        n = math.sqrt(rho * rho + tz * tz)
        ha = math.asin(min(rho / n, 1.0))  # α/2
        length = n / _sinc1(ha)
        out = np.empty((u.size, 3))
        if ha > 1e-9:
            R = 0.5 * length / ha  # the arc's radius
            sh = np.sin(ha * u)
            h = (2.0 * R) * sh * sh
            out[:, 0] = h * (tx / rho)
            out[:, 1] = h * (ty / rho)
            out[:, 2] = R * np.sin((2.0 * ha) * u)
        else:
            out[:, :2] = 0.0
            out[:, 2] = length * u
        return out, length

    def points_from_tips(self, tips: Array, u: Array) -> tuple[Array, Array]:
        """:meth:`points_from_tip` of tips (K, 3): points (K, M, 3) and lengths (K,)."""
        t = np.asarray(tips, dtype=np.float64)
        tx, ty = t[:, 0], t[:, 1]
        tz = np.maximum(t[:, 2], _MIN_NORM)
        rho = np.hypot(tx, ty)
        n = np.sqrt(rho * rho + tz * tz)
        ha = np.arcsin(np.minimum(rho / n, 1.0))
        bent = ha > 1e-9
        if bent.all():  # the usual case: the same arithmetic without the straight-limit selects
            length = n * ha / np.sin(ha)
            R = 0.5 * length / ha
            sh = np.sin(ha[:, None] * u)
            h = (2.0 * R)[:, None] * sh * sh
            out = np.empty((t.shape[0], u.size, 3))
            out[..., 0] = h * (tx / rho)[:, None]
            out[..., 1] = h * (ty / rho)[:, None]
            out[..., 2] = R[:, None] * np.sin((2.0 * ha)[:, None] * u)
            return out, length
        has = np.where(bent, ha, 1.0)
        length = np.where(bent, n * has / np.sin(has), n)
        R = 0.5 * length / has
        sh = np.sin(has[:, None] * u)
        h = (2.0 * R)[:, None] * sh * sh
        rs = np.where(bent, rho, 1.0)
        out = np.empty((t.shape[0], u.size, 3))
        out[..., 0] = np.where(bent[:, None], h * (tx / rs)[:, None], 0.0)
        out[..., 1] = np.where(bent[:, None], h * (ty / rs)[:, None], 0.0)
        out[..., 2] = np.where(
            bent[:, None], R[:, None] * np.sin((2.0 * has)[:, None] * u), length[:, None] * u
        )
        return out, length


class LineFamily:
    """The straight-line baseline, parametrised by its midpoint ``X_M``."""

    name = "line"
    n_params = 3

    def from_params(self, p: ArrayLike) -> LineCurve:
        X = _as_point(p, "line midpoint").copy()
        n = float(np.linalg.norm(X))
        if n < _MIN_NORM:
            X = np.array([0.0, 0.0, _MIN_NORM])
        return LineCurve(X)

    def params_from_midpoint(self, X_M: ArrayLike) -> Array:
        return self.from_params(X_M).X_M

    def params_from_tip(self, tip: ArrayLike) -> Array:
        return self.from_params(_as_point(tip, "line tip") / 2.0).X_M

    def points_from_tip(self, tip: ArrayLike, u: Array) -> tuple[Array, float]:
        """Points (M, 3) at fractions ``u`` of the segment from the nozzle to ``tip``, and its length."""
        T = self.params_from_tip(tip) * 2.0
        return u[:, None] * T, float(np.sqrt(T @ T))

    def points_from_tips(self, tips: Array, u: Array) -> tuple[Array, Array]:
        """:meth:`points_from_tip` of tips (K, 3): points (K, M, 3) and lengths (K,)."""
        T = np.asarray(tips, dtype=np.float64)
        n = np.sqrt((T * T).sum(axis=1))
        T = np.where((n < 2 * _MIN_NORM)[:, None], [0.0, 0.0, 2 * _MIN_NORM], T)
        return u[None, :, None] * T[:, None, :], np.sqrt((T * T).sum(axis=1))


CURVES: dict[str, CurveFamily] = {
    "arc": ArcFamily(),
    "line": LineFamily(),
    "clothoid": ClothoidFamily(),
}


MODEL_SETS: dict[str, tuple[str, ...]] = {"auto": ("arc", "clothoid")}
"""Model names that select among curve families per fit, by the fit's objective
(:func:`flamectl.flame.fit.fit_views`): ``auto`` fits a circular arc (uniform bending) and a
clothoid (bending that grows along the flame: a jet whose momentum decays while buoyancy and the
wind it picks up bend it ever more) and keeps the one that explains the silhouettes better."""


def model_set(model: str) -> tuple[str, ...]:
    """The curve families a model name fits: a :data:`MODEL_SETS` name → its families, any other
    name → itself."""
    return MODEL_SETS.get(model, (model,))


def curve_family(name: str) -> CurveFamily:
    """The registered family called ``name``; GeometryError lists the known ones otherwise."""
    try:
        return CURVES[name]
    except KeyError as err:
        msg = f"unknown flame model {name!r} (known: {', '.join(sorted(CURVES))})"
        raise GeometryError(msg) from err
