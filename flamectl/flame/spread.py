"""The spread of a single frame's fitted tip, from the objective's local curvature.

Along each search coordinate of the tip (its pixel u, v in the side view and its depth λ along that
pixel's ray) the objective is probed at ±h around the optimum (one batch of 6 candidates). The drop
``d = f − (f₊ + f₋)/2`` fits a parabola; the tip's standard deviation along that coordinate is the
displacement that costs :data:`LOSS_PER_VIEW` of IoU in every view, ``σ = h √(δ / d)`` — large
where the views do not constrain the tip (depth along a line of sight, typically). The three
coordinate deviations are mapped into {H} through the Jacobian of the tip.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from flamectl.flame import search_jit
from flamectl.flame.problem import SearchProblem

Array = NDArray[np.float64]

LOSS_PER_VIEW = 0.01  # the definition of one standard deviation: 1 % IoU lost in each view
PROBE = np.array([1.0, 1.0, 0.01])  # ±h: side-view pixels (u, v), metres of depth (λ)
_MIN_DROP = 1e-4  # the objective's resolution: a flatter direction is "undetermined"


def tip_spread(prob: SearchProblem, x: Array, f: float) -> Array:
    """Standard deviation (3,) per {H} axis (m) of the tip of the fitted vector ``x`` whose
    objective is ``f`` (see the module docstring)."""
    delta = LOSS_PER_VIEW * len(prob.views)
    out = search_jit.spread(prob, x, f, PROBE, delta, _MIN_DROP)
    if out is not None:  # the same probes, Jacobian and covariance diagonal in one compiled call
        prob.n_evals += 6
        return out
    X = np.repeat(x[None], 6, axis=0)
    for i in range(3):
        X[2 * i, i] += PROBE[i]
        X[2 * i + 1, i] -= PROBE[i]
    fs = prob.batch(X)
    drop = f - 0.5 * (fs[0::2] + fs[1::2])
    sigma = PROBE * np.sqrt(delta / np.maximum(drop, _MIN_DROP))
    J = np.column_stack(
        [(prob.tip(X[2 * i]) - prob.tip(X[2 * i + 1])) / (2 * PROBE[i]) for i in range(3)]
    )
    cov = (J * sigma**2) @ J.T
    return np.asarray(np.sqrt(np.maximum(np.diag(cov), 0.0)), dtype=np.float64)
