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

The curve family, the width model and the objective are pluggable (:data:`.curves.CURVES`,
:class:`.width.WidthModel`, :data:`.objective.OBJECTIVES`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import FitError, GeometryError
from flamectl.flame.curves import CenterCurve, CurveFamily, curve_family
from flamectl.flame.model import FlameModel
from flamectl.flame.objective import Objective, make_objective, precision_iou
from flamectl.flame.params import FitParams
from flamectl.flame.silhouette import ViewObservation, observe
from flamectl.flame.surface import Polyline, width_samples
from flamectl.flame.tube import render_silhouette
from flamectl.flame.width import GPWidth, ThinPlateGP, WidthModel, interpolant, knot_operator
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
    """

    model: FlameModel
    score: dict[str, dict[str, float]]
    ms: float
    n_evals: int
    views: dict[str, ViewObservation] = field(default_factory=dict)
    objective: float = 0.0

    def record(self, frame_id: str) -> dict[str, object]:
        """The spec's fits.jsonl record."""
        rec: dict[str, object] = {"id": frame_id}
        rec.update(self.model.to_fit_record())
        rec["score"] = {
            c: {k: round(v, 4) for k, v in s.items()} for c, s in self.score.items()
        }
        rec["ms"] = round(self.ms, 2)
        return rec


def compass_search(
    f: Callable[[Array], float],
    x0: Array,
    f0: float,
    steps: Array,
    min_steps: Array,
    budget: int,
) -> tuple[Array, float, int]:
    """Maximise ``f`` by compass (pattern) search: try ±step per coordinate, take the first gain,
    repeat in the same direction while it gains, halve all steps after a sweep without one; stop
    when every step is below ``min_steps`` or after ``budget`` evaluations."""
    x = x0.copy()
    fx = f0
    st = steps.copy()
    used = 0
    while used < budget and np.any(st >= min_steps):
        gained = False
        for i in range(x.size):
            if st[i] < min_steps[i]:
                continue
            for sign in (1.0, -1.0):
                y = x.copy()
                y[i] += sign * st[i]
                fy = f(y)
                used += 1
                if fy > fx + 1e-12:
                    x, fx, gained = y, fy, True
                    while used < budget:  # keep going while it pays
                        y = x.copy()
                        y[i] += sign * st[i]
                        fy = f(y)
                        used += 1
                        if fy > fx + 1e-12:
                            x, fx = y, fy
                        else:
                            break
                    break
                if used >= budget:
                    break
            if used >= budget:
                break
        if not gained:
            st = st * 0.5
    return x, fx, used


class _Problem:
    """The search: curve parameters + log knot widths → objective, counting evaluations."""

    def __init__(
        self,
        family: CurveFamily,
        views: Sequence[ViewObservation],
        objective: Objective,
        params: FitParams,
    ) -> None:
        self.family = family
        self.views = views
        self.objective = objective
        self.params = params
        self.n_evals = 0
        self.np_ = family.n_params
        self.u = np.linspace(0.0, 1.0, params.n_search_samples)
        self.u_knots = np.linspace(0.0, 1.0, params.n_width_knots)
        self.A = knot_operator(self.u, self.u_knots, params.gp_support, params.gp_signal_std_m)

    def curve(self, x: Array) -> CenterCurve:
        return self.family.from_params(x[: self.np_])

    def radii(self, logw: Array, A: Array) -> Array:
        w = np.exp(logw)
        m = float(np.mean(w))
        r = m + A @ (w - m)
        return np.asarray(
            np.clip(r, self.params.min_radius_m, self.params.max_radius_m), dtype=np.float64
        )

    def tube(self, x: Array) -> tuple[Array, Array] | None:
        c = self.curve(x)
        L = c.length
        if not self.params.min_length_m <= L <= self.params.max_length_m:
            return None
        return c.points(self.u * L), self.radii(x[self.np_ :], self.A)

    def __call__(self, x: Array) -> float:
        self.n_evals += 1
        try:
            t = self.tube(x)
        except GeometryError:
            return -1.0
        if t is None:
            return -1.0
        center, radius = t
        masks = [
            render_silhouette(center, radius, v.camera, v.T_cam_nozzle, scale=1) for v in self.views
        ]
        return self.objective(masks)


def _starts(
    family: CurveFamily, views: Sequence[ViewObservation], params: FitParams
) -> list[Array]:
    """Candidate curve parameters: the paper's DLT of silhouette centres, and tips along rays."""
    out: list[Array] = []
    with_c = [v for v in views if v.centroid_px is not None]
    if len(with_c) >= 2:
        try:
            norm = [v.camera.undistort_points(v.centroid_px)[0] for v in with_c]
            X_M = triangulate_dlt(norm, [v.T_cam_nozzle[:3] for v in with_c])
            if np.all(np.isfinite(X_M)) and np.linalg.norm(X_M) > 1e-3:
                out.append(family.params_from_midpoint(X_M))
        except GeometryError:
            pass
    for v in views:
        if not v.flame.any():
            continue
        vv, uu = np.nonzero(v.flame)
        nz = v.nozzle_px if np.all(np.isfinite(v.nozzle_px)) else np.array([uu.mean(), vv.mean()])
        k = int(np.argmax((uu - nz[0]) ** 2 + (vv - nz[1]) ** 2))
        far = np.array([[uu[k], vv[k]]], dtype=np.float64)
        o, d = v.camera.rays_in(v.T_cam_nozzle, far)
        d = d[0]
        lam_c = float(-(o @ d))
        span = params.max_length_m * 0.6
        for lam in np.linspace(lam_c - span, lam_c + span, params.n_depth_starts * 2 + 1):
            if lam <= 0.01:
                continue
            tip = o + lam * d
            n = float(np.linalg.norm(tip))
            if not params.min_length_m <= n <= params.max_length_m * 0.8 or tip[2] <= 0:
                continue
            out.append(family.params_from_tip(tip))
    return out


def _thin_starts(starts: list[Array], n: int) -> list[Array]:
    """At most ``n`` starts, evenly chosen, the first (the paper's) always kept."""
    if len(starts) <= n:
        return starts
    idx = np.unique(np.linspace(0, len(starts) - 1, n).round().astype(int))
    return [starts[i] for i in idx]


def fit_views(
    views: Mapping[str, ViewObservation],
    params: FitParams | None = None,
    model: str = "arc",
    width_model: WidthModel | None = None,
) -> FitResult:
    """Fit one frame from prepared observations (see :func:`fit_frame`)."""
    t0 = time.perf_counter()
    params = params or FitParams()
    family = curve_family(model)
    names = list(views)
    vlist = [views[n] for n in names]
    empty = [n for n in names if not views[n].flame.any()]
    if empty:
        msg = f"no flame visible in {', '.join(empty)}"
        raise FitError(msg)
    objective = make_objective(params.objective, vlist)
    prob = _Problem(family, vlist, objective, params)
    wm = width_model or ThinPlateGP(
        params.gp_signal_std_m, params.gp_noise_std_m, params.gp_support
    )
    K = params.n_width_knots
    npar = family.n_params

    # starts: the paper's DLT midpoint and tips along the side view's ray, a typical width
    starts = _thin_starts(_starts(family, vlist, params), params.n_depth_starts + 1)
    if not starts:
        msg = "no start for the search (no flame pixel with a usable ray)"
        raise FitError(msg)
    cands: list[tuple[float, Array]] = []
    for p in starts:
        x = np.concatenate([p, np.full(K, np.log(params.start_radius_m))])
        cands.append((prob(x), x))
    cands.sort(key=lambda c: -c[0])

    # stage 1: curve + one global width, from the two best distinct starts
    budget1 = params.max_evals // 2
    best_f, best_x = -np.inf, cands[0][1]
    scale_len = max(float(np.linalg.norm(cands[0][1][:npar])), 0.05)
    steps1 = np.array([0.25 * scale_len] * npar + [0.3])
    mins1 = np.array([params.tol_m * 2] * npar + [0.05])
    for f0, x0 in cands[:2]:

        def f1(y: Array, base: Array = x0) -> float:
            x = base.copy()
            x[:npar] = y[:npar]
            x[npar:] = base[npar:] + y[npar]
            return prob(x)

        y0 = np.concatenate([x0[:npar], [0.0]])
        y, fy, _ = compass_search(f1, y0, f0, steps1, mins1, budget1 // 2)
        if fy > best_f:
            best_f = fy
            best_x = x0.copy()
            best_x[:npar] = y[:npar]
            best_x[npar:] = x0[npar:] + y[npar]

    # GP widths from surface points on the stage-1 curve
    curve = prob.curve(best_x)
    poly = Polyline.of(curve)
    u_s, w_s = width_samples(
        vlist,
        poly,
        params.d_m,
        np.radians(params.theta_deg),
        np.radians(params.gamma_deg),
        params.max_radius_m,
    )
    data_gp: GPWidth | None = None
    if u_s.size > params.max_gp_points:  # even subsample along the curve (Cholesky is O(N³))
        order = np.argsort(u_s)
        sel = order[np.linspace(0, u_s.size - 1, params.max_gp_points).round().astype(int)]
        u_s, w_s = u_s[sel], w_s[sel]
    if u_s.size >= 3:
        data_gp = wm.fit(u_s, w_s)  # type: ignore[assignment]
        w_knots = np.clip(
            data_gp.mean(prob.u_knots) if data_gp is not None else np.exp(best_x[npar:]),
            params.min_radius_m,
            params.max_radius_m,
        )
        x_gp = np.concatenate([best_x[:npar], np.log(w_knots)])
        f_gp = prob(x_gp)
        if f_gp > best_f:
            best_f, best_x = f_gp, x_gp

    # stage 2: joint refinement of curve and knot widths
    steps2 = np.array([4 * params.tol_m] * npar + [0.15] * K)
    mins2 = np.array([params.tol_m] * npar + [0.04] * K)
    budget2 = max(params.max_evals - prob.n_evals, 0)
    best_x, best_f, _ = compass_search(prob, best_x, best_f, steps2, mins2, budget2)

    # the model: GP interpolant through the refined knots, variance from the data GP
    w_fin = np.clip(np.exp(best_x[npar:]), params.min_radius_m, params.max_radius_m)
    width = interpolant(
        prob.u_knots, w_fin, params.gp_support, params.gp_signal_std_m, var_source=data_gp
    )
    fm = FlameModel.from_curve(
        prob.curve(best_x), width, params.n_samples, model, params.min_radius_m
    )
    score: dict[str, dict[str, float]] = {}
    for n in names:
        v = views[n]
        sil = fm.silhouette(v.camera, v.T_cam_nozzle)
        p, i = precision_iou(v.raw, sil)
        score[n] = {"precision": p, "iou": i}
    ms = (time.perf_counter() - t0) * 1e3
    return FitResult(fm, score, ms, prob.n_evals, dict(views), best_f)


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
    res = fit_views(views, params, model, width_model)
    ms = (time.perf_counter() - t0) * 1e3
    return FitResult(res.model, res.score, ms, res.n_evals, res.views, res.objective)
