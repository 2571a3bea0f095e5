"""The compiled helpers of one frame's fit (flame/frame_jit.py, flame/surface_jit.py) and the
per-session caches (pixel index, knot operators) against the numpy paths they replace."""

from __future__ import annotations

import numpy as np
import pytest
from flame_synth import THRESHOLD_K, poses, synth_flame

from flamectl.flame import FitParams, frame_jit, surface, surface_jit, viewset, width
from flamectl.flame.curves import curve_family
from flamectl.flame.raster import view_raster
from flamectl.flame.silhouette import observe
from flamectl.flame.surface import Polyline, width_samples
from flamectl.flame.viewset import ViewSet

pytestmark = pytest.mark.skipif(not frame_jit.available(), reason="numba not installed")


def _views(seed: int) -> tuple[list, FitParams, object]:
    rng = np.random.default_rng(seed)
    X_M = np.array([rng.normal(0, 0.03), rng.normal(0, 0.03), rng.uniform(0.1, 0.2)])
    sf = synth_flame(X_M, rng.uniform(0.006, 0.025, size=5))
    params = FitParams()
    views = [
        observe(sf.images[n], sf.cameras[n], sf.T_cam_nozzle[n], THRESHOLD_K, params)
        for n in ("cam0", "cam1")
    ]
    return views, params, sf


def _numpy_table(vs: ViewSet, masks: list, monkeypatch: pytest.MonkeyPatch) -> np.ndarray:
    with monkeypatch.context() as m:
        m.setattr(frame_jit, "available", lambda: False)
        return vs.table(masks)


@pytest.mark.parametrize("scale", [1, 2])
def test_table_equals_numpy(scale: int, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(scale)
    views, _, _ = _views(3)
    vs = ViewSet([view_raster(v.camera, scale) for v in views], [v.T_cam_nozzle for v in views])
    for _ in range(5):
        masks = [rng.random(v.camera.shape) < rng.uniform(0.01, 0.9) for v in views]
        fast = vs.table(masks)
        ref = _numpy_table(vs, masks, monkeypatch)
        np.testing.assert_array_equal(fast, ref)
        assert fast[-1] == sum(int(m.sum()) for m in masks)
        # a mutation of one pixel changes the table (the test can fail)
        masks[1].flat[int(rng.integers(masks[1].size))] ^= True
        assert not np.array_equal(vs.table(masks), fast)


@pytest.mark.parametrize("scale", [1, 2])
def test_tables_equal_numpy(scale: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """One compiled pass for a frame's two tables (flame, valid) = the numpy table of each."""
    rng = np.random.default_rng(10 + scale)
    views, _, _ = _views(5)
    vs = ViewSet([view_raster(v.camera, scale) for v in views], [v.T_cam_nozzle for v in views])
    for _ in range(5):
        sets = [[rng.random(v.camera.shape) < rng.uniform(0.01, 0.9) for v in views] for _ in "ab"]
        fast = vs.tables(sets)
        assert fast.shape == (2, vs.size + 1)
        for t, masks in enumerate(sets):
            np.testing.assert_array_equal(fast[t], _numpy_table(vs, masks, monkeypatch))
        # one pixel flipped in the second set changes only the second table
        sets[1][0].flat[int(rng.integers(sets[1][0].size))] ^= True
        again = vs.tables(sets)
        np.testing.assert_array_equal(again[0], fast[0])
        assert not np.array_equal(again[1], fast[1])
    # masks of the wrong size: the per-table path (and its error), not a silent misread
    with pytest.raises(IndexError):  # as vs.table raises
        vs.tables([[np.zeros((3, 3), bool) for _ in views]])


def test_pixel_index_cache_is_keyed_by_rasters() -> None:
    views, _, _ = _views(4)
    T = [v.T_cam_nozzle for v in views]
    a = ViewSet([view_raster(v.camera, 1) for v in views], T)
    moved = [t.copy() for t in T]
    moved[0][:3, 3] += 0.05  # another pose, same rasters: the index is the same (pose-free)
    b = ViewSet([view_raster(v.camera, 1) for v in views], moved)
    c = ViewSet([view_raster(v.camera, 2) for v in views], T)  # other rasters: not reused
    assert a.pixel_index() is b.pixel_index()
    assert c.pixel_index() is not a.pixel_index()
    assert c.pixel_index().size == a.pixel_index().size
    assert c.pixel_index().max() > a.pixel_index().max()
    # an entry under the same key (ids of dead, recycled objects) but for other rasters is not
    # served: it is rebuilt for these rasters
    good = a.pixel_index().copy()
    key = tuple(id(r) for r in a.rasters)
    viewset._PIXEL_INDEX[key] = (tuple(c.rasters), c.pixel_index())
    np.testing.assert_array_equal(ViewSet(a.rasters, T).pixel_index(), good)


def _layout_by_hand(rasters: list) -> dict[str, object]:
    """A ViewSet's raster layout as ViewSet.__init__ computed it before the layout cache."""
    heights = np.array([r.size[0] for r in rasters], dtype=np.int64)
    widths = np.array([r.size[1] for r in rasters], dtype=np.int64)
    stride = int(widths.max()) + 1
    row_base = np.arange(len(rasters) + 1, dtype=np.int64) * int(heights.max())
    return {
        "f": np.stack([r.f for r in rasters]),
        "c": np.stack([r.c for r in rasters]),
        "heights": heights,
        "widths": widths,
        "stride": stride,
        "row_base": row_base,
        "flat_base": row_base * stride,
        "size": int((row_base * stride)[-1]),
        "block_rows": float(heights.max()),
        "block_cols": float(widths.max()),
    }


def test_viewset_layout_cache_is_keyed_by_rasters_and_poses_are_not_cached() -> None:
    views, _, _ = _views(6)
    T = [v.T_cam_nozzle for v in views]
    moved = [t.copy() for t in T]
    moved[0][:3, 3] += 0.05
    for scale in (1, 2, 1):
        rasters = [view_raster(v.camera, scale) for v in views]
        for Ts in (T, moved):
            vs = ViewSet(rasters, Ts)
            for name, want in _layout_by_hand(rasters).items():
                np.testing.assert_array_equal(getattr(vs, name), want, err_msg=name)
            np.testing.assert_array_equal(vs.Rs, np.stack([p[:3, :3] for p in Ts]))
            np.testing.assert_array_equal(vs.ts, np.stack([p[:3, 3] for p in Ts]))
    # a stale entry (the ids of other rasters) is not served
    a = ViewSet([view_raster(v.camera, 1) for v in views], T)
    c = ViewSet([view_raster(v.camera, 2) for v in views], T)
    viewset._LAYOUTS[tuple(id(r) for r in a.rasters)] = viewset._layout(c.rasters)
    assert ViewSet(a.rasters, T).size == a.size != c.size


def test_thin_plate_equals_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(0)
    for _ in range(10):
        a = rng.uniform(-0.2, 1.2, int(rng.integers(1, 50)))
        b = rng.uniform(-0.2, 1.2, int(rng.integers(1, 50)))
        R, sd = float(rng.uniform(1.0, 2.0)), float(rng.uniform(0.005, 0.05))
        fast = width.thin_plate(a, b, R, sd)
        with monkeypatch.context() as m:
            m.setattr(frame_jit, "available", lambda: False)
            ref = width.thin_plate(a, b, R, sd)
        np.testing.assert_allclose(fast, ref, rtol=1e-13, atol=1e-18)


def test_knot_operator_cache() -> None:
    u_knots = np.linspace(0.0, 1.0, 5)
    width._KNOT_OPERATORS.clear()
    A6 = width.knot_operator(np.linspace(0.0, 1.0, 6), u_knots, 1.25, 0.015)
    fresh = A6.copy()
    A6[:] = 0.0  # the caller's copy: mutating it does not poison the cache
    again = width.knot_operator(np.linspace(0.0, 1.0, 6), u_knots, 1.25, 0.015)
    np.testing.assert_array_equal(again, fresh)
    # at the knots the operator is (nearly) the identity: an interpolant
    np.testing.assert_allclose(
        width.knot_operator(u_knots, u_knots, 1.25, 0.015), np.eye(5), atol=1e-5
    )
    A14 = width.knot_operator(np.linspace(0.0, 1.0, 14), u_knots, 1.25, 0.015)
    assert A14.shape == (14, 5)  # other evaluation points: not the cached (6, 5)
    other = width.knot_operator(np.linspace(0.0, 1.0, 6), u_knots, 2.0, 0.015)
    assert not np.allclose(other, again)  # another support R: not reused
    # the interpolant through cached factors equals a fresh solve
    w = np.array([0.01, 0.012, 0.015, 0.011, 0.008])
    gp = width.interpolant(u_knots, w, 1.25, 0.015)
    np.testing.assert_allclose(gp.mean(u_knots), w, atol=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_width_samples_equals_numpy(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    views, params, _ = _views(seed)
    rng = np.random.default_rng(100 + seed)
    fam = curve_family("arc")
    for _ in range(3):  # curves near and away from the flame
        tip = np.array([rng.normal(0, 0.04), rng.normal(0, 0.04), rng.uniform(0.08, 0.3)])
        poly = Polyline.of(fam.from_params(fam.params_from_tip(tip)))
        args = (
            params.d_m,
            np.radians(params.theta_deg),
            np.radians(params.gamma_deg),
            params.max_radius_m,
        )
        u, w = width_samples(views, poly, *args)
        with monkeypatch.context() as m:
            m.setattr(surface_jit, "width_samples", lambda *a, **k: None)
            u0, w0 = surface.width_samples(views, poly, *args)
        # same points; a ray or point at a polyline joint may take the other segment on a
        # float-rounding tie (same place, arc length within ~1e-6)
        assert u.size == u0.size > 0
        np.testing.assert_allclose(u, u0, rtol=0, atol=1e-5)
        np.testing.assert_allclose(w, w0, rtol=0, atol=1e-7)
        assert np.mean(np.abs(u - u0) < 1e-12) > 0.95


def test_rays_follow_the_pose() -> None:
    """The cached boundary rays belong to the observation: another pose, other rays."""
    views, params, sf = _views(1)
    v = views[0]
    o, _d = v.rays
    assert v.rays[0] is o  # computed once
    T = poses(0.7, 0.5)["cam0"]
    v2 = observe(sf.images["cam0"], v.camera, T, THRESHOLD_K, params)
    o2, d2 = v2.camera.rays_in(T, v2.boundary_px)
    np.testing.assert_allclose(v2.rays[0], o2)
    np.testing.assert_allclose(v2.rays[1], d2)
    assert not np.allclose(v2.rays[0], o)


def test_fill_polygons_equals_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    """Random convex polygons (partly outside the raster, on pixel centres, degenerate): the
    compiled scan conversion sets exactly the numpy path's pixels."""
    import cv2

    from flamectl.flame.raster import fill_polygons

    rng = np.random.default_rng(7)
    for trial in range(40):
        h, w = int(rng.integers(5, 60)), int(rng.integers(5, 60))
        polys = []
        for _ in range(int(rng.integers(1, 4))):
            pts = rng.uniform(-10, max(h, w) + 10, (int(rng.integers(3, 12)), 2))
            if trial % 3 == 0:
                pts = np.round(pts)  # vertices on pixel centres: the half-open rule decides
            polys.append(cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(float))
        fast = fill_polygons(np.zeros((h, w), dtype=bool), polys)
        with monkeypatch.context() as m:
            m.setattr(frame_jit, "available", lambda: False)
            ref = fill_polygons(np.zeros((h, w), dtype=bool), polys)
        np.testing.assert_array_equal(fast, ref)
        assert fast.any() or not ref.any()
    square = [np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])]
    assert int(fill_polygons(np.zeros((20, 20), dtype=bool), square).sum()) == 100


def _select_flame_before(candidate, nozzle_px, params, ignore=None):  # type: ignore[no-untyped-def]
    """select_flame as it was (connectedComponentsWithStats, distances always): the reference."""
    import cv2

    n, labels, stats, _ = cv2.connectedComponentsWithStats(
        candidate.astype(np.uint8), connectivity=8
    )
    if n <= 1:
        return np.zeros_like(candidate)
    big = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= params.min_component_px]
    if not big:
        return np.zeros_like(candidate)
    h, w = candidate.shape
    if np.all(np.isfinite(nozzle_px)):
        target = np.zeros((h, w), np.uint8)
        uu = min(max(round(float(nozzle_px[0])), 0), w - 1)
        vv = min(max(round(float(nozzle_px[1])), 0), h - 1)
        target[vv, uu] = 1
        if ignore is not None:
            target[ignore] = 1
        dist = cv2.distanceTransform(1 - target, cv2.DIST_L2, 3)
        if not (0 <= nozzle_px[0] < w and 0 <= nozzle_px[1] < h):
            dist = dist + float(np.hypot(nozzle_px[0] - uu, nozzle_px[1] - vv))
        seed = min(big, key=lambda i: float(dist[labels == i].min()))
    else:
        seed = max(big, key=lambda i: int(stats[i, cv2.CC_STAT_AREA]))
    keep = labels == seed
    if params.neck_gap_px > 0:
        k = 2 * params.neck_gap_px + 1
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        chosen = {seed}
        while True:
            grown = cv2.dilate(keep.astype(np.uint8), kernel).astype(bool)
            touch = set(np.unique(labels[grown & (labels > 0)]).tolist()) & set(big)
            new = touch - chosen
            if not new:
                break
            chosen |= new
            keep = np.isin(labels, list(chosen))
    return np.asarray(keep, dtype=np.bool_)


def test_select_flame_equals_before() -> None:
    """One or many pieces, nozzle inside, outside or unknown: the same flame pixels."""
    import cv2

    from flamectl.flame.silhouette import select_flame

    rng = np.random.default_rng(11)
    params = FitParams()
    n_multi = 0
    for trial in range(60):
        m = np.zeros((120, 160), np.uint8)
        for _ in range(int(rng.integers(1, 6))):
            c = (int(rng.integers(0, 160)), int(rng.integers(0, 120)))
            cv2.ellipse(
                m,
                c,
                (int(rng.integers(1, 25)), int(rng.integers(1, 12))),
                float(rng.uniform(0, 180)),
                0,
                360,
                1,
                -1,
            )
        cand = m.astype(bool) & (rng.random(m.shape) > 0.02)  # speckle: small pieces too
        nz = [np.array([rng.uniform(-30, 190), rng.uniform(-30, 150)]), np.array([np.nan, 0.0])][
            trial % 5 == 0
        ]
        ign = np.zeros_like(cand)
        if trial % 2:
            ign[int(rng.integers(0, 100)) :, int(rng.integers(0, 20)) :][:10, :15] = True
        n_multi += cv2.connectedComponents(cand.astype(np.uint8), connectivity=8)[0] > 2
        np.testing.assert_array_equal(
            select_flame(cand, nz, params, ign), _select_flame_before(cand, nz, params, ign)
        )
    assert n_multi > 20  # the distance and neck paths were exercised


def test_cholesky_solves_equal_scipy(monkeypatch: pytest.MonkeyPatch) -> None:
    """width.cho_factor / cho_solve and the variance's triangular solve (no scipy.linalg at
    start-up) equal scipy's on random thin-plate systems, compiled and numpy alike."""
    scipy_linalg = pytest.importorskip("scipy.linalg")
    rng = np.random.default_rng(7)
    for n in (3, 17, 120):
        u = np.sort(rng.random(n))
        K = width.thin_plate(u, u, 1.25, 0.015)
        K[np.diag_indices_from(K)] += 0.003**2
        c_ref = scipy_linalg.cho_factor(K)
        c = width.cho_factor(K)
        assert c[1] is False
        np.testing.assert_array_equal(c[0], np.triu(c_ref[0]))  # the same potrf
        b = rng.normal(size=n)
        B = rng.normal(size=(n, 4))
        x_ref = scipy_linalg.cho_solve(c_ref, b)
        for jit in (True, False):
            with monkeypatch.context() as m:
                if not jit:
                    m.setattr(frame_jit, "available", lambda: False)
                x = width.cho_solve(c, b)
                np.testing.assert_allclose(x, x_ref, rtol=1e-10, atol=1e-12)
                np.testing.assert_allclose(
                    width.cho_solve(c, B), scipy_linalg.cho_solve(c_ref, B), rtol=1e-10, atol=1e-12
                )
                # a lower factor (K = L Lᵀ) solves the same system
                L = np.linalg.cholesky(K)
                np.testing.assert_allclose(K @ width.cho_solve((L, True), b), b, atol=1e-8)
                v = width._solve_t(c[0], B)
                np.testing.assert_allclose(c[0].T @ v, B, rtol=1e-9, atol=1e-12)
        # a perturbed right-hand side gives another solution (the test can fail)
        b2 = b.copy()
        b2[0] += 1.0
        assert not np.allclose(width.cho_solve(c, b2), x_ref)
    with pytest.raises(np.linalg.LinAlgError):
        width.cho_factor(-np.eye(3))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_centroid_is_the_mean_flame_pixel(seed: int) -> None:
    """observe's centroid (from row/column counts) is bit for bit the mean of the flame's pixel
    indices (what np.nonzero + mean gave)."""
    views, _, _ = _views(seed)
    for v in views:
        rows, cols = np.nonzero(v.flame)
        assert v.centroid_px is not None
        assert v.centroid_px[0] == cols.mean()
        assert v.centroid_px[1] == rows.mean()
        assert not (v.centroid_px[0] == rows.mean() and v.centroid_px[1] == cols.mean())


def _solve_by_column(U: np.ndarray, B: np.ndarray, transposed: bool) -> np.ndarray:
    """The triangular solves one column at a time, each sum in index order (the plain loops)."""
    n = U.shape[0]
    X = np.empty_like(B)
    for c in range(B.shape[1]):
        order = range(n) if transposed else range(n - 1, -1, -1)
        for i in order:
            acc = B[i, c]
            for j in range(i) if transposed else range(i + 1, n):
                acc -= (U[j, i] if transposed else U[i, j]) * X[j, c]
            X[i, c] = acc / U[i, i]
    return X


@pytest.mark.parametrize("m", [1, 3, 23])
def test_triangular_solves_equal_the_column_loops(m: int) -> None:
    """The columns solved side by side give the column-by-column loops' values bit for bit
    (each sum keeps its order), and solve the systems."""
    rng = np.random.default_rng(m)
    for n in (1, 2, 7, 40):
        A = rng.normal(size=(n, n))
        U = np.linalg.cholesky(A @ A.T + n * np.eye(n), upper=True)
        B = rng.normal(size=(n, m))
        Xt = frame_jit.solve_upper_t(U, B)
        X = frame_jit.solve_upper(U, B)
        np.testing.assert_array_equal(Xt, _solve_by_column(U, B, True))
        np.testing.assert_array_equal(X, _solve_by_column(U, B, False))
        np.testing.assert_allclose(U.T @ Xt, B, atol=1e-9)
        np.testing.assert_allclose(U @ X, B, atol=1e-9)


def test_label_areas_equal_bincount() -> None:
    """The compiled per-label pixel counts of select_flame = np.bincount of the label image."""
    import cv2

    rng = np.random.default_rng(4)
    for _ in range(20):
        m = (rng.random((120, 160)) < rng.uniform(0.01, 0.6)).astype(np.uint8)
        n, labels = cv2.connectedComponents(m, connectivity=8)
        got = frame_jit.label_areas(labels, n)
        np.testing.assert_array_equal(got, np.bincount(labels.reshape(-1), minlength=n))
        assert got.dtype == np.int64 and got.sum() == m.size


def test_mask_sums_equal_nonzero() -> None:
    """(count, Σu, Σv) compiled = the sums of np.nonzero's indices (the observation's centroid)."""
    rng = np.random.default_rng(9)
    for shape in ((1, 1), (7, 3), (120, 160)):
        for frac in (0.0, 0.05, 0.7, 1.0):
            m = rng.random(shape) < frac
            vv, uu = np.nonzero(m)
            got = frame_jit.mask_sums(m)
            np.testing.assert_array_equal(got, [m.sum(), uu.sum(), vv.sum()])
