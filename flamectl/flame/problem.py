"""The fit's search problem: candidate flames as vectors (tip pixel and depth in the side view,
log knot widths), scored in batches against the views (:class:`SearchProblem`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import GeometryError
from flamectl.flame import search_jit
from flamectl.flame.curves import CenterCurve, CurveFamily
from flamectl.flame.objective import Objective
from flamectl.flame.outline import render_views
from flamectl.flame.params import FitParams
from flamectl.flame.raster import view_raster
from flamectl.flame.silhouette import ViewObservation
from flamectl.flame.viewset import ViewSet
from flamectl.flame.width import knot_operator
from flamectl.geometry.transforms import invert

Array = NDArray[np.float64]


class SearchProblem:
    """The search. Variables: the tip's ideal (undistorted) pixel (u, v) in the side view, its
    depth λ (m) along that pixel's ray, and log knot widths. The side view (the camera farthest from the nozzle) sees the
    whole flame, so (u, v) are well determined by it and λ mostly by the other view: the compass
    search is well conditioned in these coordinates. The tip maps to the family's parameters."""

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
        self._score_tubes = getattr(objective, "score_tubes", None)  # the fast path, if any
        self._points_from_tips = getattr(family, "points_from_tips", None)
        self.params = params
        self.n_evals = 0
        dist = [float(np.linalg.norm(v.T_cam_nozzle[:3, 3])) for v in views]
        self.side = views[int(np.argmax(dist))]
        T_H_side = invert(self.side.T_cam_nozzle)
        self._R_H_side = T_H_side[:3, :3]
        self._o_side = T_H_side[:3, 3]
        c = self.side.camera
        self._side_k = (c.cx, c.fx, c.cy, c.fy)
        self.u = np.linspace(0.0, 1.0, params.n_search_samples)
        self.u_knots = np.linspace(0.0, 1.0, params.n_width_knots)
        self.A = knot_operator(self.u, self.u_knots, params.gp_support, params.gp_signal_std_m)
        self.viewset = ViewSet(
            [view_raster(v.camera, 1) for v in views], [v.T_cam_nozzle for v in views]
        )

    @property
    def side_origin(self) -> Array:
        """The side camera's centre (3,) in {H} (m)."""
        return self._o_side.copy()

    def set_fidelity(self, n_samples: int, scale: int) -> None:
        """Render with ``n_samples`` balls on a raster of ``scale`` pixels per pixel from now on."""
        self.u = np.linspace(0.0, 1.0, n_samples)
        self.A = knot_operator(
            self.u, self.u_knots, self.params.gp_support, self.params.gp_signal_std_m
        )
        rasters = [view_raster(v.camera, scale) for v in self.views]
        if any(a is not b for a, b in zip(rasters, self.viewset.rasters, strict=True)):
            # a new raster: a new ViewSet (and prefix tables); same rasters keep the tables
            self.viewset = ViewSet(rasters, [v.T_cam_nozzle for v in self.views])

    def tip(self, x: Array) -> Array:
        cam = self.side.camera
        d = np.array([(x[0] - cam.cx) / cam.fx, (x[1] - cam.cy) / cam.fy, 1.0])
        d = self._R_H_side @ d
        d *= x[2] / np.sqrt(d @ d)
        d += self._o_side
        out: Array = d
        return out

    def x_from_tip(self, tip: Array, logw: Array) -> Array | None:
        """Search variables of a tip (3,) in {H}: its *ideal* (undistorted) pixel in the side
        view, its distance from the side camera, then ``logw``."""
        cam = self.side.camera
        rel = tip - self._o_side
        p = self._R_H_side.T @ rel
        if not p[2] > 1e-9:
            return None
        px = [cam.fx * p[0] / p[2] + cam.cx, cam.fy * p[1] / p[2] + cam.cy]
        return np.concatenate([px, [float(np.sqrt(rel @ rel))], logw])

    def curve(self, x: Array) -> CenterCurve:
        return self.family.from_params(self.family.params_from_tip(self.tip(x)))

    def radii(self, logw: Array, A: Array) -> Array:
        w = np.exp(logw)
        m = float(w.sum()) / w.size
        r = A @ (w - m)
        r += m
        np.maximum(r, self.params.min_radius_m, out=r)
        np.minimum(r, self.params.max_radius_m, out=r)
        return r

    def tube(self, x: Array) -> tuple[Array, Array] | None:
        if x[2] <= 0.01:
            return None
        fast = getattr(self.family, "points_from_tip", None)
        if fast is not None:
            pts, L = fast(self.tip(x), self.u)
        else:
            c = self.curve(x)
            L = c.length
            pts = c.points(self.u * L)
        if not self.params.min_length_m <= L <= self.params.max_length_m:
            return None
        return pts, self.radii(x[3:], self.A)

    def __call__(self, x: Array) -> float:
        if self._score_tubes is not None and self._points_from_tips is not None:
            return float(self.batch(x[None])[0])
        self.n_evals += 1
        try:
            t = self.tube(x)
        except GeometryError:
            return -1.0
        if t is None:
            return -1.0
        return self.objective(render_views(t[0], t[1], self.viewset))

    def batch(self, X: Array) -> Array:
        """Scores (K,) of the candidates ``X`` (K, D), in one pass where the objective allows
        (an infeasible candidate — too short or long, behind the side camera — scores −1)."""
        X = np.atleast_2d(X)
        K = X.shape[0]
        fast = self._points_from_tips
        if self._score_tubes is None or fast is None:
            return np.array([self(x) for x in X])
        self.n_evals += K
        got = search_jit.score(self, X)  # tip, points, radii and score in one compiled call
        if got is not None:
            return got
        out = np.full(K, -1.0)
        good = X[:, 2] > 0.01
        cx, fx, cy, fy = self._side_k
        d = (
            np.column_stack([(X[:, 0] - cx) / fx, (X[:, 1] - cy) / fy, np.ones(K)])
            @ self._R_H_side.T
        )
        d *= (X[:, 2] / np.sqrt((d * d).sum(axis=1)))[:, None]
        d += self._o_side
        pts, lengths = fast(d, self.u)
        good &= (lengths >= self.params.min_length_m) & (lengths <= self.params.max_length_m)
        good &= np.all(np.isfinite(pts), axis=(1, 2)) & np.all(np.isfinite(X[:, 3:]), axis=1)
        sel = np.flatnonzero(good)
        if sel.size == 0:
            return out
        w = np.exp(X[sel, 3:])
        m = w.mean(axis=1, keepdims=True)
        r = (w - m) @ self.A.T + m
        np.clip(r, self.params.min_radius_m, self.params.max_radius_m, out=r)
        out[sel] = self._score_tubes(self.viewset, pts[sel], r)
        return out
