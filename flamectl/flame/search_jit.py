"""The search of one frame in compiled code: a :class:`.problem.SearchProblem` as the tuple the
kernels of :mod:`.tube_jit` take (:func:`context`), and the compiled counterparts of
:mod:`.search`'s loops.

Each search stage of :func:`.fit.fit_views` (starts, stage 1, the width alternation, stage 2, the
polish at output fidelity) is then one call into compiled code: candidate vectors → tip on the
side view's pixel ray → the family's centre points → radii through the GP knot operator → the
compiled scorer, with no Python between evaluations. Only families with a compiled points kernel
(``arc``, ``line``, ``clothoid``) and the ``iou`` objective take this path; anything else, or
``FLAMECTL_NO_JIT=1``, runs the same algorithm in Python (:mod:`.search`), which gives the same
candidates up to float rounding of the tip and radii (numpy's BLAS vs. a sequential sum).
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.flame import clothoid, tube_jit
from flamectl.flame.objective import SumIoU

Array = NDArray[np.float64]

FAMILIES = {"arc": 0, "line": 1, "clothoid": 2}  # the families tube_jit._tube_of knows
_NONE = np.zeros(0)  # tube_jit.search's arguments that an operation does not read
_EMPTY_M = np.zeros((0, 0))

# per problem: (u, A, viewset) the tuple was built from, and the tuple
_CONTEXTS: weakref.WeakKeyDictionary[Any, tuple[tuple[Any, Any, Any], tuple[Any, ...]]] = (
    weakref.WeakKeyDictionary()
)


def context(prob: Any) -> tuple[Any, ...] | None:
    """The compiled kernels' problem tuple of ``prob`` (a SearchProblem) at its current
    fidelity, or None if it has no compiled path (another family or objective, no numba)."""
    hit = _CONTEXTS.get(prob)
    key = (prob.u, prob.A, prob.viewset)
    if hit is not None and all(a is b for a, b in zip(hit[0], key, strict=True)):
        return hit[1]
    code = FAMILIES.get(getattr(prob.family, "name", ""))
    obj = prob.objective
    if code is None or type(obj) is not SumIoU or not tube_jit.available():
        return None
    f64, i64 = np.float64, np.int64
    vs = prob.viewset
    p = prob.params
    cx, fx, cy, fy = prob._side_k
    tables = obj._table(vs)
    P = (
        np.array([cx, fx, cy, fy, p.min_radius_m, p.max_radius_m, p.min_length_m, p.max_length_m]),
        np.ascontiguousarray(prob._R_H_side, dtype=f64),
        np.ascontiguousarray(prob._o_side, dtype=f64),
        np.ascontiguousarray(prob.u, dtype=f64),
        np.ascontiguousarray(prob.A, dtype=f64),
        code,
        np.ascontiguousarray(vs.Rs, dtype=f64),
        np.ascontiguousarray(vs.ts, dtype=f64),
        np.ascontiguousarray(vs.f, dtype=f64),
        np.ascontiguousarray(vs.c, dtype=f64),
        np.ascontiguousarray(vs.heights, dtype=i64),
        np.ascontiguousarray(vs.widths, dtype=i64),
        np.ascontiguousarray(vs.flat_base, dtype=i64),
        int(vs.stride),
        np.ascontiguousarray(tables[0], dtype=f64),
        np.ascontiguousarray(tables[1], dtype=f64),
        np.ascontiguousarray(obj._n_obs, dtype=f64),
        tube_jit._COS,
        tube_jit._SIN,
        *_clothoid_tables(code, prob.u),
    )
    _CONTEXTS[prob] = (key, P)
    return P


def _clothoid_tables(code: int, u: Array) -> tuple[Any, ...]:
    """The clothoid's slots of the problem tuple: its tip table (chord angle → Θ, chord/length)
    and the position integrals at the fractions ``u`` on the Θ grid; placeholders for the others."""
    if code != FAMILIES["clothoid"]:
        return tube_jit._NO_CLOTHOID
    (t_theta, t_phi, t_chord), _ = clothoid._tables()
    hs, hc = clothoid.fraction_table(u)
    f64 = np.float64
    return (
        np.ascontiguousarray(t_phi, dtype=f64),
        np.ascontiguousarray(t_theta, dtype=f64),
        np.ascontiguousarray(t_chord, dtype=f64),
        hs,
        hc,
        clothoid.THETA_STEP,
    )


def score(prob: Any, X: Array) -> Array | None:
    """``prob.batch(X)`` compiled (the caller counts the evaluations), or None (no compiled path)."""
    P = context(prob)
    if P is None:
        return None
    X = np.ascontiguousarray(X, dtype=np.float64)
    out: Array = tube_jit.search(tube_jit.SCORE, _NONE, 0.0, _NONE, _NONE, 0, _NONE, X, P)[0]
    return out


def spread(
    prob: Any, x: Array, f: float, probe: Array, delta: float, min_drop: float
) -> Array | None:
    """:func:`.tube_jit.spread` of ``prob`` (the tip's standard deviation (3,) per {H} axis, m), or
    None (no compiled path); the caller counts the 6 evaluations."""
    P = context(prob)
    if P is None:
        return None
    x0 = np.ascontiguousarray(x, dtype=np.float64)
    pr = np.ascontiguousarray(probe, dtype=np.float64)
    lim = np.array([delta, min_drop], dtype=np.float64)
    out: Array = tube_jit.search(tube_jit.SPREAD, x0, float(f), pr, lim, 0, _NONE, _EMPTY_M, P)[0]
    return out


def _args(x0: Array, steps: Array, min_steps: Array) -> tuple[Array, Array, Array]:
    f64 = np.float64
    return (
        np.ascontiguousarray(x0, dtype=f64),
        np.ascontiguousarray(steps, dtype=f64),
        np.ascontiguousarray(min_steps, dtype=f64),
    )


def _search(
    op: int,
    prob: Any,
    off: Array,
    M: Array,
    x0: Array,
    f0: float,
    steps: Array,
    min_steps: Array,
    budget: int,
) -> tuple[Array, float, int] | None:
    """One compiled search (``op`` of :func:`.tube_jit.search`) of ``y ↦ prob.batch(off + M y)``, or None (no compiled
    context for ``prob``); the evaluations are counted on ``prob``."""
    P = context(prob)
    if P is None:
        return None
    x0c, st, mn = _args(x0, steps, min_steps)
    x, f, used = tube_jit.search(op, x0c, float(f0), st, mn, int(budget), off, M, P)
    prob.n_evals += int(used)
    return x, float(f), int(used)


def simplex(
    prob: Any,
    off: Array,
    M: Array,
    x0: Array,
    f0: float,
    steps: Array,
    min_steps: Array,
    budget: int,
) -> tuple[Array, float, int] | None:
    """:func:`.search.batched_simplex_search` of ``y ↦ prob.batch(off + M y)`` compiled, or None."""
    return _search(tube_jit.SIMPLEX, prob, off, M, x0, f0, steps, min_steps, budget)


def compass(
    prob: Any,
    off: Array,
    M: Array,
    x0: Array,
    f0: float,
    steps: Array,
    min_steps: Array,
    budget: int,
) -> tuple[Array, float, int] | None:
    """:func:`.search.batched_compass_search` of ``y ↦ prob.batch(off + M y)`` compiled, or None."""
    return _search(tube_jit.COMPASS, prob, off, M, x0, f0, steps, min_steps, budget)
