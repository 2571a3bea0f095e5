"""The compiled search of one frame (flame/search_jit.py, kernels in tube_jit.py) against the
Python search of search.py on random problems: same scores, same steps, same result."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from flame_synth import THRESHOLD_K, synth_flame

from flamectl.flame import FitParams, search_jit, tube_jit
from flamectl.flame.curves import curve_family
from flamectl.flame.objective import make_objective
from flamectl.flame.problem import SearchProblem
from flamectl.flame.search import Subspace, batched_compass_search, batched_simplex_search
from flamectl.flame.silhouette import observe

pytestmark = pytest.mark.skipif(not tube_jit.available(), reason="numba not installed")

Array = np.ndarray


def _problem(model: str, seed: int) -> SearchProblem:
    rng = np.random.default_rng(seed)
    X_M = np.array([rng.normal(0, 0.03), rng.normal(0, 0.03), rng.uniform(0.1, 0.2)])
    sf = synth_flame(X_M, rng.uniform(0.006, 0.025, size=5))
    params = FitParams()
    views = [
        observe(sf.images[n], sf.cameras[n], sf.T_cam_nozzle[n], THRESHOLD_K, params)
        for n in ("cam0", "cam1")
    ]
    return SearchProblem(curve_family(model), views, make_objective("iou", views), params)


def _python(prob: SearchProblem) -> Callable[[Array], Array]:
    """prob.batch on the numpy path (the compiled search cannot recognise a lambda)."""

    def fb(X: Array) -> Array:
        saved = search_jit._CONTEXTS.pop(prob, None)
        real = search_jit.context
        search_jit.context = lambda p: None  # type: ignore[assignment]
        try:
            with np.errstate(over="ignore", invalid="ignore"):  # the overflow case is tested
                return prob.batch(X)
        finally:
            search_jit.context = real  # type: ignore[assignment]
            if saved is not None:
                search_jit._CONTEXTS[prob] = saved

    return fb


def _starts(prob: SearchProblem, rng: np.random.Generator, k: int) -> Array:
    tips = np.column_stack(
        [rng.normal(0, 0.05, k), rng.normal(0, 0.05, k), rng.uniform(0.05, 0.5, k)]
    )
    xs = [prob.x_from_tip(t, np.log(rng.uniform(0.004, 0.04, 5))) for t in tips]
    return np.stack([x for x in xs if x is not None])


@pytest.mark.parametrize("model", ["arc", "line", "clothoid"])
def test_compiled_scores_equal_python(model: str) -> None:
    prob = _problem(model, 1)
    rng = np.random.default_rng(2)
    X = _starts(prob, rng, 80)
    X[3, 2] = -0.5  # behind the side camera: infeasible
    X[4, 3] = np.nan
    X[5, 4] = 800.0  # exp overflow: a non-finite radius
    got = search_jit.score(prob, X)
    ref = _python(prob)(X)
    assert got is not None
    np.testing.assert_allclose(got, ref, atol=1e-9)
    assert got[3] == got[4] == got[5] == -1.0
    assert np.sum(got > 0) > 40  # most candidates see the flame: the comparison means something


def _both(
    prob: SearchProblem, search: str, x0: Array, f0: float, steps: Array, mins: Array, budget: int
) -> tuple[tuple[Array, float, int], tuple[Array, float, int], int]:
    """(compiled, python, evaluations counted by the compiled run)."""
    D = x0.size
    M = np.zeros((D, 5))
    M[:3, :3] = np.eye(3)
    M[3:, 3] = 1.0
    M[3:, 4] = np.linspace(-0.5, 0.5, D - 3)
    sub = Subspace(prob, np.concatenate([np.zeros(3), x0[3:]]), M)
    y0 = np.concatenate([x0[:3], [0.0, 0.0]])
    py = _python(prob)

    def py_sub(Y: Array) -> Array:
        return py(sub.xs(Y))

    n0 = prob.n_evals
    if search == "simplex":
        comp = batched_simplex_search(sub, y0, f0, steps, mins, budget, sub.batch)
        counted = prob.n_evals - n0
        ref = batched_simplex_search(
            lambda y: float(py_sub(y[None])[0]), y0, f0, steps, mins, budget, py_sub
        )
    else:
        comp = batched_compass_search(sub.batch, y0, f0, steps, mins, budget)
        counted = prob.n_evals - n0
        ref = batched_compass_search(py_sub, y0, f0, steps, mins, budget)
    return comp, ref, counted


@pytest.mark.parametrize("search", ["simplex", "compass"])
@pytest.mark.parametrize("model", ["arc", "line", "clothoid"])
def test_compiled_search_equals_python_on_random_problems(model: str, search: str) -> None:
    steps = np.array([3.0, 3.0, 0.08, 0.3, 0.5])
    mins = np.array([0.4, 0.4, 0.002, 0.05, 0.1])
    moved = 0
    for seed in range(4):
        prob = _problem(model, 10 + seed)
        rng = np.random.default_rng(seed)
        for x0 in _starts(prob, rng, 3):
            f0 = float(prob.batch(x0[None])[0])
            (xc, fc, uc), (xp, fp, up), counted = _both(prob, search, x0, f0, steps, mins, 60)
            assert uc == up == counted  # the same number of evaluations, all counted
            assert fc == pytest.approx(fp, abs=1e-9)
            np.testing.assert_allclose(xc, xp, atol=1e-9)
            moved += fc > f0
    assert moved >= 6  # the searches did improve: the equality is over real trajectories


def test_mutated_search_is_caught() -> None:
    """The comparison above is sensitive: a 1 % change of one step constant shows."""
    prob = _problem("arc", 10)
    x0 = _starts(prob, np.random.default_rng(0), 1)[0]
    f0 = float(prob.batch(x0[None])[0])
    steps = np.array([3.0, 3.0, 0.08, 0.3, 0.5])
    mins = np.array([0.4, 0.4, 0.002, 0.05, 0.1])
    (xc, _, _), _, _ = _both(prob, "simplex", x0, f0, steps, mins, 60)
    (_, _, _), (xm, _, _), _ = _both(prob, "simplex", x0, f0, steps * [1, 1, 1.01, 1, 1], mins, 60)
    assert np.max(np.abs(xc - xm)) > 1e-6


def test_search_runs_compiled_code() -> None:
    prob = _problem("arc", 3)
    assert search_jit.context(prob) is not None
    for name in ("search", "score_x", "simplex", "compass", "_tube_of", "_score_y"):
        assert type(getattr(tube_jit, name)).__module__.startswith("numba"), name
    assert search_jit.context(_problem("clothoid", 3)) is not None
    # a family without a compiled points kernel takes the Python search
    other = _problem("arc", 3)
    other.family = _Renamed(other.family)
    assert search_jit.context(other) is None


class _Renamed:
    """A family the compiled kernels do not know (the arc under another name)."""

    name = "arc-copy"

    def __init__(self, inner: object) -> None:
        self._inner = inner

    def __getattr__(self, key: str) -> object:
        return getattr(self._inner, key)


def test_warm_up_covers_the_compiled_search() -> None:
    """After warm_up (run before the torch is lit) a fit compiles nothing: each kernel has the
    one signature the fit calls it with (a new one would compile for seconds, GIL held)."""
    sf = synth_flame(np.array([0.0, 0.03, 0.16]), np.array([0.008, 0.014, 0.018, 0.02, 0.016]))
    from flamectl.flame import fit_frame, frame_jit, surface_jit

    tube_jit.warm_up()
    names = ("search", "tube_sums", "_sum_iou")
    before = {n: list(getattr(tube_jit, n).signatures) for n in names}
    assert all(len(v) == 1 for v in before.values()), before
    # the frame's other kernels too (a signature the fit adds is a compile, or one more cache
    # load in every process: the GP's solves and the count tables read cached read-only arrays)
    helpers = {
        (m.__name__, n): m
        for m in (frame_jit, surface_jit)
        for n in m._J.kernels
        if getattr(m, n).signatures
    }
    before_h = {k: list(getattr(m, k[1]).signatures) for k, m in helpers.items()}
    assert ("flamectl.flame.frame_jit", "solve_upper") in before_h

    for model in ("arc", "line", "clothoid"):
        fit_frame(sf.images, sf.cameras, sf.T_cam_nozzle, THRESHOLD_K, FitParams(), model)
    assert {n: list(getattr(tube_jit, n).signatures) for n in names} == before
    assert {k: list(getattr(m, k[1]).signatures) for k, m in helpers.items()} == before_h


def _python_spread(prob: SearchProblem, x: Array, f: float) -> Array:
    from flamectl.flame import spread

    real = search_jit.context
    search_jit.context = lambda p: None  # type: ignore[assignment]
    try:
        return spread.tip_spread(prob, x, f)
    finally:
        search_jit.context = real  # type: ignore[assignment]


@pytest.mark.parametrize("model", ["arc", "line", "clothoid"])
def test_compiled_spread_equals_python(model: str) -> None:
    """tube_jit.spread = spread.py's numpy path (probes, Jacobian, covariance diagonal), also
    after a fidelity change (a new context, not the old one's tables or samples)."""
    from flamectl.flame.spread import tip_spread

    checked = 0
    for seed in (3, 4):
        prob = _problem(model, seed)
        rng = np.random.default_rng(seed)
        X = _starts(prob, rng, 12)
        fs = search_jit.score(prob, X)
        assert fs is not None
        for fidelity in ((6, 1), (14, 1), (6, 2)):
            prob.set_fidelity(*fidelity)
            for x, f in zip(X, fs, strict=True):
                n0 = prob.n_evals
                got = tip_spread(prob, x, float(f) + 0.05)
                assert prob.n_evals == n0 + 6
                ref = _python_spread(prob, x, float(f) + 0.05)
                np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)
                checked += int(np.all(ref > 0))
        # a mutated kernel input (the probe) is caught by the comparison
        P = search_jit.context(prob)
        assert P is not None
        x, f = X[0], float(fs[0]) + 0.05
        wrong = tube_jit.spread(x, f, np.array([1.0, 1.0, 0.02]), 0.02, 1e-4, P)
        assert not np.allclose(wrong, _python_spread(prob, x, f), rtol=1e-6)
    assert checked > 20
