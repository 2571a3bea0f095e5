"""The exact convex-polygon scan conversion behind the silhouette renderer, and event scoring."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from flame_synth import cameras, poses

from flamectl.flame import FitParams
from flamectl.flame.objective import SumIoU
from flamectl.flame.outline import render_silhouette, render_views, tube_runs
from flamectl.flame.raster import fill_polygons, view_raster
from flamectl.flame.silhouette import observe
from flamectl.flame.viewset import ViewSet
from flamectl.geometry.camera import PinholeCamera


def _fill(h: int, w: int, *polys: list[list[float]]) -> np.ndarray:
    return fill_polygons(np.zeros((h, w), dtype=bool), [np.asarray(p, float) for p in polys])


def test_square_fills_exactly_its_pixels() -> None:
    # pixel centres at integers, half-open edges: [0, 10) × [0, 10) holds exactly 100 centres
    m = _fill(20, 20, [[0, 0], [10, 0], [10, 10], [0, 10]])
    assert m.sum() == 100
    assert m[:10, :10].all()
    # the same square offset by half a pixel: still the 10 × 10 centres 0 … 9
    m = _fill(20, 20, [[-0.5, -0.5], [9.5, -0.5], [9.5, 9.5], [-0.5, 9.5]])
    assert m.sum() == 100 and m[:10, :10].all()
    # cv2.fillConvexPoly sets the edge pixels too (the renderer's old ~½ px bias)
    b = np.zeros((20, 20), np.uint8)
    cv2.fillConvexPoly(b, np.array([[0, 0], [10, 0], [10, 10], [0, 10]], np.int32), 1)
    assert b.sum() == 121


def test_triangle_and_union_counts() -> None:
    # right triangle (0,0), (12,0), (0,12): centres with x >= 0, y >= 0, x + y < 12 → 78
    assert _fill(20, 20, [[0, 0], [12, 0], [0, 12]]).sum() == 78
    # two overlapping 8 × 8 squares: 64 + 64 − 16
    m = _fill(20, 20, [[2, 2], [10, 2], [10, 10], [2, 10]], [[6, 6], [14, 6], [14, 14], [6, 14]])
    assert m.sum() == 112
    # clipped at the raster border
    assert _fill(10, 10, [[-5, -5], [5, -5], [5, 5], [-5, 5]]).sum() == 25


def test_random_polygons_match_pixel_centre_test(rng: np.random.Generator) -> None:
    yy, xx = np.mgrid[0:40, 0:40]
    for t in range(200):
        pts = rng.uniform(-5, 45, size=(int(rng.integers(3, 12)), 2)).astype(np.float32)
        if t % 3 == 0:
            pts = np.round(pts)  # vertices (and edges) through pixel centres
        hull = cv2.convexHull(pts).reshape(-1, 2).astype(np.float64)
        if t % 2:
            hull = hull[::-1]  # either orientation
        m = _fill(40, 40, hull)
        k = hull.shape[0]
        area = np.sum(hull[:, 0] * np.roll(hull[:, 1], -1) - np.roll(hull[:, 0], -1) * hull[:, 1])
        closed = np.ones((40, 40), bool)
        open_ = np.ones((40, 40), bool)
        for i in range(k):
            p, q = hull[i], hull[(i + 1) % k]
            cr = np.sign(area) * ((q[0] - p[0]) * (yy - p[1]) - (q[1] - p[1]) * (xx - p[0]))
            closed &= cr >= 0
            open_ &= cr > 0
        assert not (open_ & ~m).any(), t  # every centre strictly inside is set
        assert not (m & ~closed).any(), t  # nothing outside the closed polygon is


def test_sphere_silhouette_pixel_count() -> None:
    # a ball on the optical axis of a distortion-free camera: a disc of radius f·r/√(d²−r²) px
    cam = PinholeCamera(
        np.array([[150.0, 0, 80.0], [0, 150.0, 60.0], [0, 0, 1]]), np.zeros(5), 160, 120, "c"
    )
    T = np.eye(4)
    T[2, 3] = 0.5
    r = 0.05
    rho = 150.0 * r / np.sqrt(0.5**2 - r**2)
    sil = render_silhouette(np.zeros((1, 3)), np.array([r]), cam, T, 1)  # one ball
    v, u = np.mgrid[0:120, 0:160]
    disc = (u - 80.0) ** 2 + (v - 60.0) ** 2 <= rho**2
    # the 12-gon of the disc's area differs from the disc only at its rim
    assert abs(int(sil.sum()) - int(disc.sum())) <= 0.015 * disc.sum()
    assert not (sil & ~disc).sum() > 2 * np.pi * rho * 0.1
    assert sil[60, 80] and not sil[60, 80 + int(rho) + 2]


@pytest.mark.parametrize("narrowing", [False, True])
def test_event_scores_equal_mask_scores(narrowing: bool) -> None:
    cams, Ts = cameras(), poses()
    c = np.column_stack([0.02 * np.linspace(0, 1, 6) ** 2, np.zeros(6), np.linspace(0, 0.3, 6)])
    r = np.linspace(0.01, 0.025, 6)
    if narrowing:
        r = r[::-1].copy()
    views = []
    for n in cams:
        m = render_silhouette(c + [0.005, 0.0, 0.01], r * 1.1, cams[n], Ts[n], 2)
        views.append(observe(np.where(m, 600.0, 290.0), cams[n], Ts[n], 373.15, FitParams()))
    vs = ViewSet([view_raster(cams[n], 1) for n in cams], [Ts[n] for n in cams])
    obj = SumIoU(views)
    assert obj.score_events(vs, *tube_runs(c, r, vs)) == pytest.approx(
        obj(render_views(c, r, vs)), abs=1e-12
    )
