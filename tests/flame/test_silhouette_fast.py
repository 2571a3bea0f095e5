"""The observation's shortcuts (flamejit5) against the plain computations they replace: the
farthest flame pixel searched on the outer contour only, the centroid from image moments, the
nozzle pixel cached with the burner mask (and not reused for another pose or camera)."""

from __future__ import annotations

import cv2
import numpy as np
from flame_synth import THRESHOLD_K, cameras, poses, synth_flame

from flamectl.flame import FitParams
from flamectl.flame.silhouette import observe


def _blobs(rng: np.random.Generator, h: int = 120, w: int = 160) -> np.ndarray:
    """A few random filled ellipses and speckle: several components, ties in distance likely."""
    m = np.zeros((h, w), np.uint8)
    for _ in range(int(rng.integers(1, 5))):
        c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        ax = (int(rng.integers(1, 40)), int(rng.integers(1, 30)))
        cv2.ellipse(m, c, ax, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    m[rng.random((h, w)) < 0.002] = 1
    return m.astype(bool)


def _farthest_all(flame: np.ndarray, nz: np.ndarray) -> np.ndarray:
    vv, uu = np.nonzero(flame)
    k = int(np.argmax((uu - nz[0]) ** 2 + (vv - nz[1]) ** 2))
    return np.array([[uu[k], vv[k]]], dtype=np.float64)


def test_farthest_pixel_on_the_contour_equals_the_full_search() -> None:
    rng = np.random.default_rng(0)
    sf = synth_flame(np.array([0.02, -0.01, 0.15]), np.full(5, 0.015))
    v = observe(
        sf.images["cam0"], sf.cameras["cam0"], sf.T_cam_nozzle["cam0"], THRESHOLD_K, FitParams()
    )
    n_ties = 0
    for _ in range(300):
        flame = _blobs(rng)
        nz = (
            rng.integers(-20, 180, 2).astype(float)
            if rng.random() < 0.5
            else rng.uniform(-20, 180, 2)
        )
        if rng.random() < 0.3:  # a rectangle: whole distances that tie
            u0, v0 = int(rng.integers(0, 100)), int(rng.integers(0, 80))
            u1, v1 = u0 + int(rng.integers(1, 50)), v0 + int(rng.integers(1, 35))
            flame = np.zeros_like(flame)
            flame[v0 : v1 + 1, u0 : u1 + 1] = True
            # from its centre its four corners tie; from its left edge its right two do, and
            # the contour (traced from the top left, down first) meets the bottom one first
            nz = np.array([(u0 + u1) / 2 if rng.random() < 0.5 else u0, (v0 + v1) / 2])
        contours, _ = cv2.findContours(
            flame.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE
        )
        outline = np.concatenate([c.reshape(-1, 2) for c in contours]).astype(np.int64)
        obs = v.__class__(**{**v.__dict__, "flame": flame, "outline_px": outline})
        got = obs.farthest_flame_px(nz)
        want = _farthest_all(flame, nz)
        np.testing.assert_array_equal(got, want)
        vv, uu = np.nonzero(flame)
        d2 = (uu - nz[0]) ** 2 + (vv - nz[1]) ** 2
        n_ties += int(np.count_nonzero(d2 == d2.max()) > 1)
        # without an outline it searches every flame pixel: the same answer
        np.testing.assert_array_equal(
            v.__class__(**{**obs.__dict__, "outline_px": None}).farthest_flame_px(nz), want
        )
    assert n_ties > 5  # the tie rule was exercised
    # a mutation is caught: a wrong outline (a corner of the image) gives another pixel
    bad = v.__class__(**{**v.__dict__, "outline_px": np.array([[0, 0]])})
    assert not np.array_equal(
        bad.farthest_flame_px(v.nozzle_px), _farthest_all(v.flame, v.nozzle_px)
    )


def test_centroid_and_nozzle_equal_the_direct_computation() -> None:
    params = FitParams()
    cams = cameras()
    for seed in range(6):
        rng = np.random.default_rng(seed)
        X_M = np.array([rng.normal(0, 0.03), rng.normal(0, 0.03), rng.uniform(0.1, 0.2)])
        sf = synth_flame(X_M, rng.uniform(0.006, 0.025, size=5))
        for n in ("cam0", "cam1"):
            v = observe(sf.images[n], sf.cameras[n], sf.T_cam_nozzle[n], THRESHOLD_K, params)
            vv, uu = np.nonzero(v.flame)
            assert v.centroid_px is not None
            np.testing.assert_array_equal(v.centroid_px, [uu.mean(), vv.mean()])
            nz = sf.cameras[n].project_from(sf.T_cam_nozzle[n], np.zeros((1, 3)))[0]
            np.testing.assert_array_equal(v.nozzle_px, nz)
    # the cache is keyed by pose and camera: a moved or another camera gets its own nozzle pixel
    T = poses()["cam1"]
    img = np.full(cams["cam1"].shape, 300.0)
    a = observe(img, cams["cam1"], T, THRESHOLD_K, params).nozzle_px
    T2 = T.copy()
    T2[0, 3] += 0.01
    b = observe(img, cams["cam1"], T2, THRESHOLD_K, params).nozzle_px
    c = observe(img, cams["cam0"], T, THRESHOLD_K, params).nozzle_px
    np.testing.assert_array_equal(b, cams["cam1"].project_from(T2, np.zeros((1, 3)))[0])
    np.testing.assert_array_equal(c, cams["cam0"].project_from(T, np.zeros((1, 3)))[0])
    assert not np.allclose(a, b) and not np.allclose(a, c)
