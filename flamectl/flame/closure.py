"""The flame's closed tip: a fitted tube's blunt end replaced by the isotherm's paraboloid closure.

A flame's 3-D set (gas above a temperature) ends where its axis temperature falls to that
threshold. With a Gaussian section of width σ(s) and axis excess ΔT(s), the threshold radius is
``r(s) = σ(s)·sqrt(2·ln(ΔT(s)/ΔT_th))``; near the end, where ``ΔT → ΔT_th``, the logarithm falls
linearly with the path length, so the radius closes as ``sqrt(L − s)``: a paraboloid, not the
spec tube's hemisphere of the last radius. A tube fitted to silhouettes ends in that hemisphere,
as wide as the last knot: over a burn the frames' tips flicker and whip, the 2-D silhouettes stay
wide to the end, and so does the fit (flamectl's simulator, 9 burns against the burn's median flame:
the fused radius exceeds the truth's by +0.4 cm at mid-flame and +1.0 / +1.5 cm over the last two
tenths; 3-D precision 0.03–0.70, volume 1.2–3.2× the truth's).

:func:`close_tip` keeps the fitted volume's reach (the tube is carried on by its last radius
along its last direction, to where the hemisphere ended) and multiplies the radius over the last
``fraction`` of that length by ``sqrt((1 − u)/fraction)`` (u: fraction of the length), so the
section closes at the volume's end; the last centre point is then the flame's tip (within
:data:`flamectl.flame.model.TIP_RADIUS_M`), as with ``cap_tip``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from flamectl.flame.model import TIP_RADIUS_M, FlameModel
from flamectl.flame.tube import Tube

Array = NDArray[np.float64]


def closure_factor(u: Array, fraction: float) -> Array:
    """The closure's radius factor (N,) at length fractions ``u`` (N,): 1 before ``1 − fraction``,
    then ``sqrt((1 − u)/fraction)`` down to 0 at the end."""
    u = np.asarray(u, dtype=np.float64)
    if fraction <= 0:
        return np.ones_like(u)
    return np.asarray(np.sqrt(np.clip((1.0 - u) / fraction, 0.0, 1.0)), dtype=np.float64)


def close_tip(fm: FlameModel, fraction: float, n_samples: int | None = None) -> FlameModel:
    """``fm`` with its tip closed over the last ``fraction`` (0–1) of its reach (module
    docstring), resampled at ``n_samples`` (default: as many as ``fm``'s tube) equal steps;
    ``fraction`` ≤ 0 returns ``fm``. The curve, width function and record keys are kept (a
    search started from the result starts where ``fm``'s did)."""
    if fraction <= 0:
        return fm
    C = fm.tube.center
    r = fm.tube.radius
    n = n_samples or len(C)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(C, axis=0), axis=1))])
    L = float(s[-1])
    end = C[-1] - C[-2]
    end = end / max(float(np.linalg.norm(end)), 1e-12)
    reach = L + float(r[-1])  # where the fitted hemisphere ends
    s_new = np.linspace(0.0, reach, n)
    inside = s_new <= L
    center = np.empty((n, 3))
    for k in range(3):
        center[inside, k] = np.interp(s_new[inside], s, C[:, k])
    center[~inside] = C[-1] + (s_new[~inside] - L)[:, None] * end
    f = closure_factor(s_new / reach, fraction)

    def along(a: Array) -> Array:  # a radius profile at the new samples, closed
        return np.asarray(np.interp(s_new, s, a) * f, dtype=np.float64)  # flat past L

    radius = np.maximum(along(r), TIP_RADIUS_M)
    lo = None if fm.radius_lo is None else np.minimum(along(fm.radius_lo), radius)
    hi = None if fm.radius_hi is None else np.maximum(along(fm.radius_hi), radius)
    return FlameModel(Tube(center, radius), fm.model, fm.curve, fm.width, lo, hi, dict(fm.params))
