"""Derivative-free searches of the fit (maximisation): Nelder–Mead and compass search, with the
moves known in advance scored as one batch (the compiled scorer's fast path).

When the objective is a :class:`.problem.SearchProblem`'s ``batch`` (or a :class:`Subspace` of
one) with a compiled path, the whole search runs in compiled code (:mod:`.search_jit`: the same
steps, no Python between evaluations); otherwise the loops below run it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from flamectl.flame import search_jit
from flamectl.flame.problem import SearchProblem

Array = NDArray[np.float64]


class Subspace:
    """A search over ``y`` of the problem's vectors ``x = off + M y`` (``off`` (D,), ``M``
    (D, n)): e.g. the tip with a width profile's level and slope. The sum is accumulated column
    by column (``off + y₀M₀ + y₁M₁ + …``), as the compiled kernels do, so both build the same x."""

    def __init__(self, prob: SearchProblem, off: Array, M: Array) -> None:
        self.prob = prob
        self.off = np.ascontiguousarray(off, dtype=np.float64)
        self.M = np.ascontiguousarray(M, dtype=np.float64)

    def xs(self, Y: Array) -> Array:
        """The problem's vectors (K, D) of ``Y`` (K, n)."""
        Y = np.atleast_2d(Y)
        X = np.repeat(self.off[None], Y.shape[0], axis=0)
        for j in range(Y.shape[1]):
            X += Y[:, j : j + 1] * self.M[:, j]
        return X

    def x(self, y: Array) -> Array:
        out: Array = self.xs(y[None])[0]
        return out

    def __call__(self, y: Array) -> float:
        return float(self.prob.batch(self.xs(y[None]))[0])

    def batch(self, Y: Array) -> Array:
        return self.prob.batch(self.xs(Y))


def _compiled(
    f: Callable[..., object], fb: Callable[..., object], n: int
) -> tuple[SearchProblem, Array, Array] | None:
    """(problem, off, M) if ``fb`` (and ``f``) score a SearchProblem's vectors through its
    ``batch``, directly (the identity map on ``n`` variables) or through a :class:`Subspace`."""
    owner = getattr(fb, "__self__", None)
    func = getattr(fb, "__func__", None)
    if f is not owner and f is not fb:
        return None
    if isinstance(owner, Subspace) and func is Subspace.batch:
        return owner.prob, owner.off, owner.M
    if isinstance(owner, SearchProblem) and func is SearchProblem.batch:
        return owner, np.zeros(n), np.eye(n)
    return None


def batched_simplex_search(
    f: Callable[[Array], float],
    x0: Array,
    f0: float,
    steps: Array,
    min_steps: Array,
    budget: int,
    fb: Callable[[Array], Array],
) -> tuple[Array, float, int]:
    """Maximise ``f`` by Nelder–Mead (scipy's coefficients, adaptive for n > 4) from the simplex
    ``x0 + steps·e_i``, stopping when the simplex is smaller than ``min_steps`` in every
    coordinate or after ``budget`` evaluations; ``f0`` must be ``f(x0)``. The initial simplex and
    shrink steps are scored as one batch by ``fb`` (K, n) → (K,); single moves use ``f``."""
    comp = _compiled(f, fb, x0.size)
    if comp is not None:
        got = search_jit.simplex(*comp, x0, f0, steps, min_steps, budget)
        if got is not None:
            return got
    n = x0.size
    if n > 4:
        chi, psi, sigma = 1 + 2 / n, 0.75 - 1 / (2 * n), 1 - 1 / n
    else:
        chi, psi, sigma = 2.0, 0.5, 0.5
    tol = min_steps / np.maximum(steps, 1e-300)
    xatol = float(np.min(tol))
    sim = np.vstack([np.zeros(n), np.eye(n)])  # scaled coordinates
    used = n  # the first vertex's value is given; scipy counts it too
    fs = np.empty(n + 1)
    fs[0] = -f0
    fs[1:] = -fb(x0 + sim[1:] * steps)

    def g(z: Array) -> float:
        nonlocal used
        used += 1
        return -f(x0 + z * steps)

    while used + 1 < budget:
        order = np.argsort(fs, kind="stable")
        sim, fs = sim[order], fs[order]
        if np.max(np.abs(sim[1:] - sim[0])) <= xatol and np.max(np.abs(fs[0] - fs[1:])) <= 1e-4:
            break
        xbar = sim[:-1].mean(axis=0)
        xr = 2 * xbar - sim[-1]
        fr = g(xr)
        shrink = False
        if fr < fs[0]:
            xe = (1 + chi) * xbar - chi * sim[-1]
            fe = g(xe)
            if fe < fr:
                sim[-1], fs[-1] = xe, fe
            else:
                sim[-1], fs[-1] = xr, fr
        elif fr < fs[-2]:
            sim[-1], fs[-1] = xr, fr
        elif fr < fs[-1]:
            xc = (1 + psi) * xbar - psi * sim[-1]
            fc = g(xc)
            if fc <= fr:
                sim[-1], fs[-1] = xc, fc
            else:
                shrink = True
        else:
            xcc = (1 - psi) * xbar + psi * sim[-1]
            fcc = g(xcc)
            if fcc < fs[-1]:
                sim[-1], fs[-1] = xcc, fcc
            else:
                shrink = True
        if shrink:
            sim[1:] = sim[0] + sigma * (sim[1:] - sim[0])
            fs[1:] = -fb(x0 + sim[1:] * steps)
            used += n
    k = int(np.argmin(fs))
    if -fs[k] > f0:
        return x0 + sim[k] * steps, float(-fs[k]), used
    return x0.copy(), f0, used


def batched_compass_search(
    fb: Callable[[Array], Array],
    x0: Array,
    f0: float,
    steps: Array,
    min_steps: Array,
    budget: int,
) -> tuple[Array, float, int]:
    """Maximise by batched pattern search: each round scores, as one batch, every ±step move on
    the coordinates whose step is still above ``min_steps`` and the pattern move (the last
    round's displacement repeated, which follows valleys diagonal to the axes); the best gain is
    taken, then the sum of all gaining coordinate moves is tried. A round without gain halves the
    steps. Stops when every step is below ``min_steps`` or after ``budget`` evaluations."""
    comp = _compiled(fb, fb, x0.size)
    if comp is not None:
        got = search_jit.compass(*comp, x0, f0, steps, min_steps, budget)
        if got is not None:
            return got
    x, fx = x0.copy(), f0
    st = steps.astype(np.float64).copy()
    used = 0
    n = x.size
    disp = np.zeros(n)
    while used < budget and np.any(st >= min_steps):
        act = np.flatnonzero(st >= min_steps)
        m = act.size
        pattern = bool(disp.any())
        Y = np.repeat(x[None], 2 * m + pattern, axis=0)
        Y[np.arange(m), act] += st[act]
        Y[m + np.arange(m), act] -= st[act]
        if pattern:
            Y[-1] += disp
        fy = fb(Y)
        used += Y.shape[0]
        k = int(np.argmax(fy))
        if fy[k] <= fx + 1e-12:
            st *= 0.5
            disp[:] = 0.0
            continue
        up, dn = fy[:m], fy[m : 2 * m]
        better = np.maximum(up, dn) > fx + 1e-12
        gain = np.zeros(n)
        gain[act[better]] = np.where(up >= dn, st[act], -st[act])[better]
        base = x
        x, fx = Y[k].copy(), float(fy[k])
        if k < 2 * m and np.count_nonzero(better) > 1 and used < budget:
            xg = base + gain
            fg = float(fb(xg[None])[0])
            used += 1
            if fg > fx:
                x, fx = xg, fg
        disp = x - base
    return x, fx, used
