"""Cross-section width models: w(u) for u = l / L, the arc-length fraction along the centre curve.

The paper fits w(l) by Gaussian-process regression with the thin-plate covariance (Williams &
Fitzgibbon, 2006/2007): ``k(a, b) = σ² (2|a−b|³ − 3R|a−b|² + R³) / R³`` with R ≥ the largest
distance in the domain. On the arc-length *fraction* the kernel's shape does not depend on the
curve's length (it scales as R³), so one R works for any flame. The regression is a direct
Cholesky solve (N is ~100–300), with a constant prior mean (the median width).

A fitted :class:`WidthFunction` gives the predictive mean and variance; :meth:`WidthFunction.knots`
compresses it to a few knot values that the joint refinement moves, and
:meth:`WidthFunction.with_knots` rebuilds a function through moved knots (the GP interpolant of
the knots, keeping the data's predictive variance).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.flame import frame_jit

Array = NDArray[np.float64]

_JITTER = 1e-8

Factor = tuple[Array, bool]
"""A Cholesky factor as scipy's ``cho_factor`` gives it: (U, False) with ``K = Uᵀ U``."""


def cho_factor(K: Array) -> Factor:
    """The upper Cholesky factor of the SPD matrix ``K`` (N, N): ``(U, False)``, the factor
    scipy's ``cho_factor`` computes (the same LAPACK potrf), without scipy's per-call checks;
    the solves are :mod:`.frame_jit`'s. Raises ``numpy.linalg.LinAlgError`` if K is not positive
    definite."""
    U: Array = np.asarray(np.linalg.cholesky(K, upper=True), dtype=np.float64)
    return U, False


def _readonly(U: Array) -> Array:
    """``U`` as a read-only C-contiguous float64 view: the solves read their factor only, and one
    argument type means one compiled signature to load from numba's cache per process (a cached
    GP's factor is read-only, a fresh one writable: that was two)."""
    v = np.ascontiguousarray(U, dtype=np.float64).view()
    v.flags.writeable = False
    return v


def _solve_t(U: Array, B: Array) -> Array:
    """X with ``Uᵀ X = B`` (U upper-triangular (N, N), B (N, M))."""
    if frame_jit.available():
        out: Array = frame_jit.solve_upper_t(
            _readonly(U), np.ascontiguousarray(B, dtype=np.float64)
        )
        return out
    return np.asarray(np.linalg.solve(U.T, B), dtype=np.float64)


def cho_solve(c: Factor, b: ArrayLike) -> Array:
    """x with ``K x = b`` from :func:`cho_factor`'s ``c`` (b (N,) or (N, M))."""
    U, lower = c
    if lower:  # a lower factor L (K = L Lᵀ): Uᵀ = L
        U = U.T
    B = np.asarray(b, dtype=np.float64)
    B2 = B.reshape(B.shape[0], -1)
    y = _solve_t(U, B2)
    if frame_jit.available():
        x: Array = frame_jit.solve_upper(_readonly(U), y)
    else:
        x = np.asarray(np.linalg.solve(U, y), dtype=np.float64)
    return x.reshape(B.shape)


class WidthFunction(Protocol):
    """A width profile along the curve with its uncertainty."""

    def mean(self, u: ArrayLike) -> Array:
        """Predicted radius (m) at arc-length fractions ``u`` (N,), shape (N,)."""
        ...

    def var(self, u: ArrayLike) -> Array:
        """Predictive variance (m²) at ``u``, shape (N,)."""
        ...


class WidthModel(Protocol):
    """Fits a width function to surface-point widths."""

    def fit(self, u: ArrayLike, w: ArrayLike) -> WidthFunction:
        """Fit to widths ``w`` (N,) observed at fractions ``u`` (N,)."""
        ...


def thin_plate(a: ArrayLike, b: ArrayLike, R: float, signal_std: float) -> Array:
    """Thin-plate covariance matrix between 1-D inputs ``a`` (N,) and ``b`` (M,), shape (N, M)."""
    if frame_jit.available():  # one pass instead of six (N, M) temporaries
        out: Array = frame_jit.thin_plate_matrix(
            np.ascontiguousarray(a, dtype=np.float64).reshape(-1),
            np.ascontiguousarray(b, dtype=np.float64).reshape(-1),
            float(R),
            float(signal_std) ** 2,
        )
        return out
    A = np.asarray(a, dtype=np.float64).reshape(-1, 1)
    B = np.asarray(b, dtype=np.float64).reshape(1, -1)
    d = np.minimum(np.abs(A - B), R)
    return np.asarray(signal_std**2 * (2 * d**3 - 3 * R * d**2 + R**3) / R**3, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class GPWidth:
    """A thin-plate GP posterior over w(u), or its interpolant through knots.

    Attributes
    ----------
    u_train, alpha : ndarray (N,)
        Training inputs and ``(K + σ_N² I)⁻¹ (w − m0)``.
    m0 : float
        Prior mean (m).
    R, signal_std : float
        Kernel support and prior standard deviation.
    chol : tuple
        Cholesky factor of the training covariance (for the variance), from :func:`cho_factor`.
    var_source : GPWidth or None
        If set, the variance comes from this (data) posterior instead of this one.
    """

    u_train: Array
    alpha: Array
    m0: float
    R: float
    signal_std: float
    chol: Factor
    var_source: GPWidth | None = None

    def mean(self, u: ArrayLike) -> Array:
        k = thin_plate(u, self.u_train, self.R, self.signal_std)
        return np.asarray(self.m0 + k @ self.alpha, dtype=np.float64)

    def var(self, u: ArrayLike) -> Array:
        if self.var_source is not None:
            return self.var_source.var(u)
        uu = np.asarray(u, dtype=np.float64).reshape(-1)
        k = thin_plate(uu, self.u_train, self.R, self.signal_std)
        c, lower = self.chol
        v = _solve_t(c.T if lower else c, k.T)  # Uᵀ v = kᵀ (L v = kᵀ for a lower factor)
        prior = self.signal_std**2
        return np.asarray(np.maximum(prior - np.sum(v * v, axis=0), 0.0), dtype=np.float64)

    def knots(self, n: int) -> tuple[Array, Array]:
        """``n`` knots at equal fractions of [0, 1] and the mean there: (u (n,), w (n,))."""
        u = np.linspace(0.0, 1.0, n)
        return u, self.mean(u)

    def with_knots(self, u_knots: ArrayLike, w_knots: ArrayLike) -> GPWidth:
        """The GP interpolant through (``u_knots``, ``w_knots``), keeping this one's variance."""
        return interpolant(
            u_knots, w_knots, self.R, self.signal_std, self.m0, self.var_source or self
        )


def interpolant(
    u_knots: ArrayLike,
    w_knots: ArrayLike,
    R: float,
    signal_std: float,
    m0: float | None = None,
    var_source: GPWidth | None = None,
) -> GPWidth:
    """Thin-plate GP interpolant through knots (noise-free but for a jitter)."""
    u = np.asarray(u_knots, dtype=np.float64).reshape(-1)
    w = np.asarray(w_knots, dtype=np.float64).reshape(-1)
    mu = float(np.mean(w)) if m0 is None else float(m0)
    c = _knot_factor(u, float(R), float(signal_std))
    return GPWidth(u, np.asarray(cho_solve(c, w - mu)), mu, R, signal_std, c, var_source)


def knot_operator(u_eval: ArrayLike, u_knots: ArrayLike, R: float, signal_std: float) -> Array:
    """Matrix A with ``mean(u_eval) = m0 + A @ (w_knots − m0)`` for the knot interpolant, (M, n)."""
    ue = np.ascontiguousarray(u_eval, dtype=np.float64).reshape(-1)
    u = np.ascontiguousarray(u_knots, dtype=np.float64).reshape(-1)
    key = (ue.tobytes(), u.tobytes(), float(R), float(signal_std))
    hit = _KNOT_OPERATORS.get(key)
    if hit is None:
        K = thin_plate(u, u, R, signal_std) + (_JITTER * signal_std**2 + 1e-14) * np.eye(u.size)
        k = thin_plate(ue, u, R, signal_std)
        hit = np.asarray(np.linalg.solve(K, k.T).T, dtype=np.float64)
        hit.setflags(write=False)
        _cache_put(_KNOT_OPERATORS, key, hit)
    return hit.copy()


# The knots' kernel matrix and its factor depend only on the knots and the kernel (not on the
# data): every frame of a session uses the same few, so they are factorised once.
_KNOT_OPERATORS: dict[tuple[bytes, bytes, float, float], Array] = {}
_KNOT_FACTORS: dict[tuple[bytes, float, float], tuple[Array, bool]] = {}
_CACHE_SIZE = 32


def _cache_put(cache: dict[Any, Any], key: Any, value: Any) -> None:
    cache[key] = value
    while len(cache) > _CACHE_SIZE:
        cache.pop(next(iter(cache)))


def _knot_factor(u: Array, R: float, signal_std: float) -> Factor:
    """cho_factor of the knots' (jittered) kernel matrix, cached (read-only: shared)."""
    key = (np.ascontiguousarray(u).tobytes(), R, signal_std)
    hit = _KNOT_FACTORS.get(key)
    if hit is None:
        K = thin_plate(u, u, R, signal_std) + (_JITTER * signal_std**2 + 1e-14) * np.eye(u.size)
        c, lower = cho_factor(K)
        c.setflags(write=False)
        hit = (c, lower)
        _cache_put(_KNOT_FACTORS, key, hit)
    return hit


@dataclass(frozen=True)
class ThinPlateGP:
    """The paper's width model: GP regression with the thin-plate covariance.

    Attributes
    ----------
    signal_std : float
        Prior standard deviation of w about its mean (m).
    noise_std : float
        Observation noise σ_N of one surface-point width (m).
    support : float
        Kernel support R on the arc-length fraction (≥ 1 so that the covariance stays positive).
    """

    signal_std: float = 0.015
    noise_std: float = 0.003
    support: float = 1.25

    def fit(self, u: ArrayLike, w: ArrayLike) -> GPWidth:
        uu = np.asarray(u, dtype=np.float64).reshape(-1)
        ww = np.asarray(w, dtype=np.float64).reshape(-1)
        if uu.size == 0:
            msg = "ThinPlateGP.fit: no training widths"
            raise ValueError(msg)
        m0 = float(np.median(ww))
        K = thin_plate(uu, uu, self.support, self.signal_std)
        K.flat[:: K.shape[0] + 1] += self.noise_std**2  # the diagonal, without index arrays
        c = cho_factor(K)
        return GPWidth(uu, np.asarray(cho_solve(c, ww - m0)), m0, self.support, self.signal_std, c)


def constant_width(w: float, support: float = 1.25, signal_std: float = 0.015) -> GPWidth:
    """A constant profile ``w`` (m) as a GPWidth (two knots), with the prior as its variance."""
    return interpolant([0.0, 1.0], [w, w], support, signal_std, m0=w)


WIDTH_MODELS: dict[str, type[ThinPlateGP]] = {"thin-plate-gp": ThinPlateGP}
