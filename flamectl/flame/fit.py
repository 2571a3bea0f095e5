"""The online flame fit (paper Sec. IV): silhouettes → X_M → surface points → GP widths → IoU refinement.

:func:`fit_frame` runs the whole pipeline on one synchronised multi-view frame:

1. per view: threshold, burner mask, flame components, boundary points (:mod:`.silhouette`);
2. the paper's start: the DLT triangulation of the views' silhouette centres gives X_M;
3. more starts (the end-effector camera's silhouette is cut by the border, so its centre is not
   the projection of X_M): curves ending on the back-projected ray of a view's farthest flame
   pixel from the nozzle, at several depths;
4. stage 1: compass search on (curve parameters, global width) from the best starts, on a coarse
   tube (``n_search_samples``);
5. surface points and the thin-plate GP width function on the stage-1 curve (:mod:`.surface`,
   :mod:`.width`), compressed to ``n_width_knots`` knots;
6. stage 2: joint compass search on (curve parameters, knot widths), early stopping on the step
   size and a hard evaluation cap;
7. the model is sampled at ``n_samples`` points and scored against the raw silhouettes.

Every candidate is scored without drawing an image: the tube's convex pieces are scan-converted
into runs and the objective sums prefix tables of the observations over their union
(:meth:`.objective.SumIoU.score_tubes`: the compiled :mod:`.tube_jit`, or the numpy path of
:mod:`.tube`). Moves that are known in advance (the starts, initial simplices, shrinks, every
coordinate move of a pattern-search round) are scored as one batch (:meth:`SearchProblem.batch`).

The curve family, the width model and the objective are pluggable (:data:`.curves.CURVES`,
:class:`.width.WidthModel`, :data:`.objective.OBJECTIVES`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import FitError, GeometryError
from flamectl.flame.curves import MODEL_SETS, CurveFamily, curve_family
from flamectl.flame.depth import refine_depth
from flamectl.flame.grids import even_indices, linspace
from flamectl.flame.model import FlameModel
from flamectl.flame.objective import make_objective, precision_iou
from flamectl.flame.outline import render_views
from flamectl.flame.params import FitParams
from flamectl.flame.problem import SearchProblem
from flamectl.flame.raster import view_raster
from flamectl.flame.search import Subspace, batched_compass_search, batched_simplex_search
from flamectl.flame.silhouette import ViewObservation, observe
from flamectl.flame.spread import tip_spread
from flamectl.flame.surface import Polyline, width_samples
from flamectl.flame.viewset import ViewSet
from flamectl.flame.width import (
    GPWidth,
    ThinPlateGP,
    WidthFunction,
    WidthModel,
    interpolant,
)
from flamectl.geometry.camera import PinholeCamera, triangulate_dlt

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class FitResult:
    """One frame's fit.

    Attributes
    ----------
    model : FlameModel
    score : dict[str, dict[str, float]]
        Per camera: ``precision`` and ``iou`` against the raw thresholded silhouette.
    ms : float
        Wall time of the fit (ms), image decoding excluded.
    n_evals : int
        Objective evaluations used.
    views : dict[str, ViewObservation]
    objective : float
        The final objective value (search resolution).
    stage_ms : dict[str, float]
        Wall time (ms) per pipeline stage (``observe``, ``starts``, ``stage1``, ``widths``,
        ``stage2``, ``polish``, ``score``), for profiling.
    tip_std_m : ndarray (3,)
        Standard deviation of the tip per {H} axis (m), from the objective's local curvature
        (:mod:`.spread`).
    """

    model: FlameModel
    score: dict[str, dict[str, float]]
    ms: float
    n_evals: int
    views: dict[str, ViewObservation] = field(default_factory=dict)
    objective: float = 0.0
    stage_ms: dict[str, float] = field(default_factory=dict)
    tip_std_m: Array = field(default_factory=lambda: np.zeros(3))

    def record(self, frame_id: str) -> dict[str, object]:
        """The spec's fits.jsonl record."""
        rec: dict[str, object] = {"id": frame_id}
        rec.update(self.model.to_fit_record())
        rec["score"] = {c: {k: round(v, 4) for k, v in s.items()} for c, s in self.score.items()}
        rec["tip_std_m"] = [round(float(v), 5) for v in self.tip_std_m]
        rec["ms"] = round(self.ms, 2)
        return rec


def view_scores(
    fm: FlameModel, names: Sequence[str], views: Sequence[ViewObservation]
) -> dict[str, dict[str, float]]:
    """Per view, the spec's ``precision`` and ``iou`` of the model's silhouette (on a 2× raster)
    against the raw thresholded image."""
    out_views = ViewSet([view_raster(v.camera, 2) for v in views], [v.T_cam_nozzle for v in views])
    score: dict[str, dict[str, float]] = {}
    for n, v, sil in zip(names, views, render_views(fm.center, fm.radius, out_views), strict=True):
        p, i = precision_iou(v.raw, sil)
        score[n] = {"precision": p, "iou": i}
    return score


def _width_from_surface(
    prob: SearchProblem,
    x: Array,
    views: Sequence[ViewObservation],
    wm: WidthModel,
    params: FitParams,
) -> WidthFunction | None:
    """The width model fitted to surface-point widths on the curve of ``x`` (None if < 3 points)."""
    poly = Polyline.of(prob.curve(x))
    u_s, w_s = width_samples(
        views,
        poly,
        params.d_m,
        np.radians(params.theta_deg),
        np.radians(params.gamma_deg),
        params.max_radius_m,
    )
    if u_s.size > params.max_gp_points:  # even subsample along the curve (Cholesky is O(N³))
        order = np.argsort(u_s)
        sel = order[even_indices(0, u_s.size - 1, params.max_gp_points)]
        u_s, w_s = u_s[sel], w_s[sel]
    if u_s.size < 3:
        return None
    return wm.fit(u_s, w_s)


def _start_tips(
    family: CurveFamily, views: Sequence[ViewObservation], side: ViewObservation, params: FitParams
) -> list[Array]:
    """Candidate tips in {H}: the paper's start (the curve through the DLT triangulation of the
    silhouette centres, X_M) first, then points along the ray of the side view's flame pixel
    farthest from the nozzle, at several depths."""
    out: list[Array] = []
    with_c = [v for v in views if v.centroid_px is not None]
    if len(with_c) >= 2:
        try:
            norm = [v.camera.undistort_points(np.asarray(v.centroid_px))[0] for v in with_c]
            X_M = triangulate_dlt(norm, [v.T_cam_nozzle[:3] for v in with_c])
            if np.all(np.isfinite(X_M)) and np.linalg.norm(X_M) > 1e-3:
                c = family.from_params(family.params_from_midpoint(X_M))
                out.append(c.points([c.length])[0])
        except GeometryError:
            pass
    v = side
    if np.all(np.isfinite(v.nozzle_px)):
        nz = v.nozzle_px
    else:
        vv, uu = np.nonzero(v.flame)
        nz = np.array([uu.mean(), vv.mean()])
    far = v.farthest_flame_px(nz)
    o, d = v.camera.pixel_rays_in(v.T_cam_nozzle, far)
    d = d[0]
    lam_c = float(-(o @ d))
    span = params.max_length_m * 0.5
    lams = linspace(lam_c - span, lam_c + span, 4 * params.n_depth_starts + 1)
    tips = o[None, :] + lams[:, None] * d[None, :]  # each row as o + lam * d
    norms = np.sqrt((tips * tips).sum(axis=1))  # |tip| of all depths at once
    keep = (
        (lams > 0.01)
        & (norms >= params.min_length_m)
        & (norms <= params.max_length_m * 0.8)
        & (tips[:, 2] > 0)
    )
    out.extend(tips[i] for i in np.flatnonzero(keep))
    if len(out) > params.n_depth_starts + 1:  # keep the paper's start and an even spread
        idx = np.unique(even_indices(1, len(out) - 1, params.n_depth_starts))
        out = [out[0], *[out[i] for i in idx]]
    return out


def knot_widths(m: FlameModel, u_knots: Array, params: FitParams) -> Array:
    """The radii (m) of ``m`` at the arc-length fractions ``u_knots``, clipped to the fit's range."""
    if m.width is not None:
        w = m.width.mean(u_knots)
    else:
        w = np.interp(u_knots, np.linspace(0.0, 1.0, m.tube.radius.size), m.tube.radius)
    return np.asarray(np.clip(w, params.min_radius_m, params.max_radius_m), dtype=np.float64)


def fit_views(
    views: Mapping[str, ViewObservation],
    params: FitParams | None = None,
    model: str = "arc",
    width_model: WidthModel | None = None,
    starts: Sequence[FlameModel] = (),
) -> FitResult:
    """Fit one frame from prepared observations (see :func:`fit_frame`); ``starts``: more
    candidate starts (e.g. other frames' fits of the same burn: :mod:`.temporal`), scored with
    the others. A :data:`.curves.MODEL_SETS` name (``auto``)
    fits each of its families with an equal share of the evaluation budget and keeps the fit
    with the best objective (:func:`_select`)."""
    if model in MODEL_SETS:
        return _select(views, params or FitParams(), MODEL_SETS[model], width_model, starts)
    t0 = time.perf_counter()
    stage_ms: dict[str, float] = {}
    mark = [t0]

    def lap(name: str) -> None:
        now = time.perf_counter()
        stage_ms[name] = (now - mark[0]) * 1e3
        mark[0] = now

    params = params or FitParams()
    family = curve_family(model)
    names = list(views)
    vlist = [views[n] for n in names]
    empty = [n for n in names if not views[n].flame.any()]
    if empty:
        msg = f"no flame visible in {', '.join(empty)}"
        raise FitError(msg)
    objective = make_objective(params.objective, vlist)
    prob = SearchProblem(family, vlist, objective, params)
    wm = width_model or ThinPlateGP(
        params.gp_signal_std_m, params.gp_noise_std_m, params.gp_support
    )
    K = params.n_width_knots
    logw0 = np.full(K, np.log(params.start_radius_m))

    # starts, scored with a typical constant width
    cands: list[tuple[float, Array]] = []
    xs = [prob.x_from_tip(tip, logw0) for tip in _start_tips(family, vlist, prob.side, params)]
    xs += [
        prob.x_from_tip(m.curve_end, np.log(knot_widths(m, prob.u_knots, params))) for m in starts
    ]
    xs_ok = [x for x in xs if x is not None]
    if xs_ok:
        cands = [(float(fv), x) for fv, x in zip(prob.batch(np.stack(xs_ok)), xs_ok, strict=True)]
    if not cands:
        msg = "no start for the search (no flame pixel with a usable ray)"
        raise FitError(msg)
    cands.sort(key=lambda c: -c[0])
    n_start = prob.n_evals  # the starts are not part of the refinement budget
    lap("starts")

    # stage 1: tip (u, v, λ) + a log-linear width profile (level, slope), from the best starts
    budget1 = int(params.max_evals * 0.4)
    steps1 = np.array([3.0, 3.0, 0.08, 0.3, 0.5])
    mins1 = np.array([0.4, 0.4, params.tol_m, 0.05, 0.1])
    slope = prob.u_knots - 0.5
    best_f, best_x = cands[0]
    M1 = np.zeros((3 + K, 5))  # x = (y[:3], base widths + y[3] + y[4]·slope)
    M1[:3, :3] = np.eye(3)
    M1[3:, 3] = 1.0
    M1[3:, 4] = slope
    for f0, x0 in cands[:2]:
        sub1 = Subspace(prob, np.concatenate([np.zeros(3), x0[3:]]), M1)
        y, fy, _ = batched_simplex_search(
            sub1, np.concatenate([x0[:3], [0.0, 0.0]]), f0, steps1, mins1, budget1 // 2, sub1.batch
        )
        if fy > best_f:
            best_f, best_x = fy, sub1.x(y)

    lap("stage1")

    # alternate: GP widths from surface points on the current curve, then the tip (+ a global
    # width scale) with that profile; the widths are measured, not searched
    data_gp: GPWidth | None = None
    for _ in range(params.n_alternations):
        fitted = _width_from_surface(prob, best_x, vlist, wm, params)
        if fitted is None:
            break
        w_knots = np.clip(fitted.mean(prob.u_knots), params.min_radius_m, params.max_radius_m)
        x_gp = np.concatenate([best_x[:3], np.log(w_knots)])
        f_gp = prob(x_gp)
        if f_gp <= best_f:
            break
        data_gp = fitted if isinstance(fitted, GPWidth) else None
        best_f, best_x = f_gp, x_gp
        base = best_x.copy()
        M2 = np.zeros((3 + K, 4))  # x = (y[:3], base widths + y[3])
        M2[:3, :3] = np.eye(3)
        M2[3:, 3] = 1.0
        sub2 = Subspace(prob, np.concatenate([np.zeros(3), base[3:]]), M2)
        y, fy, _ = batched_compass_search(
            sub2.batch,
            np.concatenate([base[:3], [0.0]]),
            best_f,
            np.array([1.5, 1.5, 0.03, 0.1]),
            np.array([0.4, 0.4, params.tol_m, 0.03]),
            params.max_evals // (3 * params.n_alternations),
        )
        if fy > best_f:
            best_f, best_x = fy, sub2.x(y)

    lap("widths")

    # stage 2: joint refinement of the tip and the knot widths
    steps2 = np.array([1.0, 1.0, 4 * params.tol_m] + [0.15] * K)
    mins2 = np.array([0.25, 0.25, params.tol_m] + [0.04] * K)
    budget2 = max(params.max_evals + n_start - prob.n_evals, 0)
    best_x, best_f, used2 = batched_compass_search(
        prob.batch, best_x, best_f, steps2, mins2, budget2
    )
    if budget2 - used2 > 2 * best_x.size:  # budget left (converged early): Nelder–Mead from there
        best_x, best_f, _ = batched_simplex_search(
            prob, best_x, best_f, steps2 / 2, mins2 / 2, budget2 - used2, prob.batch
        )

    lap("stage2")

    # polish at output fidelity (n_samples balls, 2× raster): removes the coarse tube's bias
    if params.polish_evals > 0 or params.depth_scan_evals > 0:
        prob.set_fidelity(params.n_polish_samples, 1)
        best_f = prob(best_x)
    if params.polish_evals > 0:
        best_x, best_f, _ = batched_compass_search(
            prob.batch, best_x, best_f, steps2 / 2, mins2, params.polish_evals
        )

    # depth along the side camera's line of sight, under the bend prior (:mod:`.depth`)
    best_x, best_f = refine_depth(prob, best_x, best_f, params)
    lap("polish")
    tip_std = tip_spread(prob, best_x, best_f)  # at the polish fidelity, where the optimum is
    lap("spread")

    # the model: GP interpolant through the refined knots, variance from the data GP
    w_fin = np.clip(np.exp(best_x[3:]), params.min_radius_m, params.max_radius_m)
    width = interpolant(
        prob.u_knots, w_fin, params.gp_support, params.gp_signal_std_m, var_source=data_gp
    )
    fm = FlameModel.from_curve(
        prob.curve(best_x), width, params.n_samples, model, params.min_radius_m, params.cap_tip
    )
    score = view_scores(fm, names, vlist)
    lap("score")
    ms = (time.perf_counter() - t0) * 1e3
    return FitResult(fm, score, ms, prob.n_evals, dict(views), best_f, stage_ms, tip_std)


SELECT_BUDGET = 2.0
"""The evaluations of a model-set fit (``auto``) as a multiple of one fit's budget, shared equally
among its families: 2 gives each family a whole fit's budget (``auto`` costs two fits). With 1.2
(the same cost as one fit + 20 %) each family's search stops short of its optimum and the
selection loses its gain (flame-sample: 2-D IoU 0.715, below the arc's 0.727)."""


def _select(
    views: Mapping[str, ViewObservation],
    params: FitParams,
    families: Sequence[str],
    width_model: WidthModel | None,
    starts: Sequence[FlameModel],
) -> FitResult:
    """The fit of the family whose fit scores best (the paper's objective at the polish
    fidelity, the same for every family), each searched with ``1/len(families)`` of the
    refinement and polish budgets (the cost of one fit, but for the fixed per-fit stages)."""
    n = len(families)
    frac = SELECT_BUDGET / n
    share = params.with_overrides(
        max_evals=max(round(params.max_evals * frac), 1),
        polish_evals=round(params.polish_evals * frac),
    )
    fits = [fit_views(views, share, f, width_model, starts) for f in families]
    best = max(fits, key=lambda r: r.objective)
    ms = sum(r.ms for r in fits)
    n_evals = sum(r.n_evals for r in fits)
    return replace(best, ms=ms, n_evals=n_evals)


def fit_frame(
    images_K: Mapping[str, NDArray[np.floating]],
    cameras: Mapping[str, PinholeCamera],
    T_cam_nozzle: Mapping[str, Array],
    threshold_K: float,
    params: FitParams | None = None,
    model: str = "arc",
    width_model: WidthModel | None = None,
) -> FitResult:
    """Fit the flame model to one synchronised frame.

    Parameters
    ----------
    images_K : mapping camera name → ndarray (H, W)
        Temperatures in Kelvin. The first two cameras (in this order) are the views used.
    cameras : mapping camera name → PinholeCamera
    T_cam_nozzle : mapping camera name → ndarray (4, 4)
        Each camera's pose relative to the nozzle {H}.
    threshold_K : float
        Silhouette threshold.
    params : FitParams
    model : str
        Curve family (``arc``, ``line``, or any registered in :data:`flamectl.flame.curves.CURVES`).

    Raises
    ------
    FitError
        If a view shows no flame.
    """
    t0 = time.perf_counter()
    params = params or FitParams()
    names = [n for n in images_K if n in cameras and n in T_cam_nozzle]
    if len(names) < 2:
        msg = f"need two views with image, camera and pose; got {names}"
        raise FitError(msg)
    views = {
        n: observe(images_K[n], cameras[n], np.asarray(T_cam_nozzle[n]), threshold_K, params)
        for n in names[:2]
    }
    t_obs = (time.perf_counter() - t0) * 1e3
    res = fit_views(views, params, model, width_model)
    ms = (time.perf_counter() - t0) * 1e3
    return FitResult(
        res.model,
        res.score,
        ms,
        res.n_evals,
        res.views,
        res.objective,
        {"observe": t_obs, **res.stage_ms},
        res.tip_std_m,
    )
