"""Depth along the side camera's line of sight: a line search of the fitted tip under a bend prior.

The search variables put the tip on the side camera's pixel ray at depth λ (:mod:`.problem`). The
side camera (cam0, the body camera, which sees the flame side-on) cannot see λ: only the other
camera (cam1, on the end effector, looking along the flame) constrains it, weakly, and most of the
3-D tip error is there (flame-sample, arc: 7.4 of 8.3 cm RMS). The joint compass search of
stage 2 shares a small budget between λ and the knot widths and often stops on a shoulder of the
objective along λ.

:func:`refine_depth` runs after the polish, at the output fidelity: a coarse-to-fine scan of λ
over ``±depth_scan_m`` (the tip's pixel and the knot widths fixed), ``depth_scan_evals``
evaluations in two batches, scored by the objective less a prior on the flame's bend out of the
plane the side camera sees side-on (:func:`penalty`). The physics behind the prior: the jet leaves
the nozzle along +Z of {H}; only a cross-wind bends it sideways, by an angle that grows with the
wind over the jet's speed; a bend of more than ~15° towards or away from the side camera must
be paid for by the other camera's silhouette. With the objective read as a log-likelihood in the
units :mod:`.spread` uses (one standard deviation = 1 % IoU lost per view), the penalty is the
Gaussian prior's negative log-density: MAP, with no constant fitted to data.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from flamectl.flame.params import FitParams
from flamectl.flame.problem import SearchProblem
from flamectl.flame.spread import LOSS_PER_VIEW

Array = NDArray[np.float64]


def out_of_plane_bend(prob: SearchProblem, X: Array) -> Array:
    """The tips' offsets (K,) (m) of the candidates ``X`` (K, D) from the plane through the nozzle
    axis (+Z of {H}) that the side camera sees side-on: the bend towards (+) or away from it."""
    tips = np.array([prob.tip(x) for x in X])
    d = prob.side_origin  # nozzle → side camera
    d[2] = 0.0
    n = float(np.linalg.norm(d))
    if n < 1e-9:  # the side camera looks along the nozzle axis: no side-on plane
        return np.zeros(len(X))
    return np.asarray(tips @ (d / n), dtype=np.float64)


def penalty(prob: SearchProblem, X: Array, prior_bend: float) -> Array:
    """The bend prior (K,) in objective units, ``δ (b / (prior_bend · L))²``: ``b`` the
    out-of-plane bend (:func:`out_of_plane_bend`), ``L`` the nozzle-to-tip distance, ``δ`` the
    objective loss of one standard deviation (:data:`.spread.LOSS_PER_VIEW` per view); zeros if
    ``prior_bend`` ≤ 0 (no prior)."""
    if prior_bend <= 0:
        return np.zeros(len(X))
    b = out_of_plane_bend(prob, X)
    L = np.array([np.linalg.norm(prob.tip(x)) for x in X])
    delta = LOSS_PER_VIEW * len(prob.views)
    out: Array = delta * (b / (prior_bend * np.maximum(L, 1e-3))) ** 2
    return out


def refine_depth(prob: SearchProblem, x: Array, f: float, params: FitParams) -> tuple[Array, float]:
    """The best of ``x`` (objective ``f``) and the candidates of a coarse-to-fine scan of its depth
    λ (``x[2]``, m) over ``x[2] ± params.depth_scan_m``, ``params.depth_scan_evals`` evaluations
    in two batches, by objective − :func:`penalty`; returns that vector and its objective.
    ``(x, f)`` unchanged when the scan is off (0 evaluations) or nothing scores better."""
    if params.depth_scan_evals <= 0:
        return x, f
    n = max(params.depth_scan_evals // 2, 2)
    prior = params.depth_prior_bend
    best_x, best_f = x, f
    best_s = f - float(penalty(prob, x[None], prior)[0])
    lo, hi = x[2] - params.depth_scan_m, x[2] + params.depth_scan_m
    for _ in range(2):
        X = np.repeat(best_x[None], n, axis=0)
        X[:, 2] = np.linspace(lo, hi, n)
        fs = prob.batch(X)
        ss = fs - penalty(prob, X, prior)
        ss[fs <= -1.0] = -np.inf  # infeasible (too long, behind the camera)
        k = int(np.argmax(ss))
        if ss[k] > best_s:
            best_s, best_f, best_x = float(ss[k]), float(fs[k]), X[k].copy()
        step = (hi - lo) / (n - 1)
        lo, hi = best_x[2] - step, best_x[2] + step
    return best_x, best_f
