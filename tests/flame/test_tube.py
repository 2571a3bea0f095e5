from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from flame_synth import cameras, poses

from flamectl.errors import FormatError, GeometryError
from flamectl.flame import FlameModel, Tube, model_from_fit_record
from flamectl.flame.curves import ArcFamily
from flamectl.flame.evaluate import evaluate_3d, voxel_iou
from flamectl.flame.width import interpolant
from flamectl.geometry.transforms import invert


def _model() -> FlameModel:
    curve = ArcFamily().from_params([0.04, 0.01, 0.15])
    width = interpolant(np.linspace(0, 1, 4), [0.008, 0.015, 0.02, 0.012], 1.25, 0.015)
    return FlameModel.from_curve(curve, width, 16, "arc")


def test_cylinder_sdf_exact() -> None:
    t = Tube(np.array([[0, 0, 0], [0, 0, 0.1], [0, 0, 0.2]]), np.array([0.02, 0.02, 0.02]))
    P = np.array([[0.03, 0, 0.1], [0, 0, 0.1], [0, 0, 0.23], [0, 0, -0.01], [0.01, 0, -0.001]])
    np.testing.assert_allclose(t.sdf(P), [0.01, -0.02, 0.01, 0.01, 0.001], atol=1e-12)
    # flat cut at the nozzle, round tip
    assert not t.contains([[0.0, 0.0, -0.001]])[0]
    assert t.contains([[0.0, 0.0, 0.219]])[0]


def test_sdf_matches_brute_force(rng: np.random.Generator) -> None:
    m = _model()
    P = rng.uniform([-0.1, -0.1, -0.05], [0.2, 0.1, 0.35], size=(800, 3))
    d = m.sdf(P)
    # brute force: distance to a dense sampling of the balls' hull surfaces, on the outside
    c, r = m.center, m.radius
    t = np.linspace(0, 1, 400)
    balls_c = np.concatenate([c[i] + t[:, None] * (c[i + 1] - c[i]) for i in range(len(c) - 1)])
    balls_r = np.concatenate([r[i] + t * (r[i + 1] - r[i]) for i in range(len(c) - 1)])
    inside_dense = (np.linalg.norm(P[:, None] - balls_c[None], axis=2) <= balls_r[None]).any(axis=1)
    front = (P - c[0]) @ (c[1] - c[0]) >= 0
    far = np.abs(d) > 1e-3
    inside_dense = inside_dense & (front | (np.linalg.norm(P - c[1], axis=1) < 0))
    # the union of interpolated balls is inside the hull union; allow the first-segment cut
    assert np.all(inside_dense[far & (d > 0)] == 0)
    assert np.mean(inside_dense[far & (d < 0)]) > 0.97


def test_silhouette_matches_ray_marching() -> None:
    m = _model()
    cams, Ts = cameras(), poses()
    for name in ("cam0", "cam1"):
        cam, T = cams[name], Ts[name]
        sil = m.silhouette(cam, T, scale=2)
        # ray-march the pixels of a band around the rendered edge, and a sample of the rest
        k = np.ones((7, 7), np.uint8)
        band = cv2.dilate(sil.astype(np.uint8), k).astype(bool) & ~cv2.erode(
            sil.astype(np.uint8), k
        ).astype(bool)
        idx = np.concatenate([np.flatnonzero(band), np.arange(0, sil.size, 97)])
        Ti = invert(T)
        rays = cam.pixel_rays.reshape(-1, 3)[idx] @ Ti[:3, :3].T
        o = Ti[:3, 3]
        best = np.full(rays.shape[0], np.inf)
        for lam in np.linspace(0.001, 0.8, 800):
            best = np.minimum(best, m.sdf(o + lam * rays))
        truth = best <= 0
        got = sil.ravel()[idx]
        assert got[best < -1e-3].all(), name  # clearly inside: always rendered
        assert not got[best > 2e-3].any(), name  # clearly outside: never
        diff = np.count_nonzero(got ^ truth)
        assert diff <= 0.1 * np.count_nonzero(band), (name, diff, np.count_nonzero(band))


def test_record_round_trip() -> None:
    m = _model()
    rec = m.to_fit_record()
    json.dumps(rec)
    assert rec["model"] == "arc" and len(rec["center"]) == 16
    assert set(rec) >= {
        "center",
        "radius",
        "radius_lo",
        "radius_hi",
        "midpoint",
        "alpha",
        "beta",
        "r",
    }
    assert np.all(np.array(rec["radius_lo"]) <= np.array(rec["radius"]))
    assert np.all(np.array(rec["radius_hi"]) >= np.array(rec["radius"]))
    m2 = model_from_fit_record({"id": "1", **rec})
    np.testing.assert_allclose(m2.center, m.center, atol=1e-5)
    P = np.random.default_rng(1).uniform(-0.1, 0.3, size=(500, 3))
    np.testing.assert_allclose(m2.sdf(P), m.sdf(P), atol=2e-5)
    np.testing.assert_allclose(m2.tip, m.tip, atol=1e-5)
    with pytest.raises(FormatError):
        model_from_fit_record({"id": "2", "error": "no flame"})
    with pytest.raises(FormatError):
        model_from_fit_record({"id": "3", "center": [[0, 0, 0]], "radius": [0.1]})


def test_footprint_of_vertical_cylinder() -> None:
    t = Tube(np.array([[0, 0, 0], [0, 0, 0.3]]), np.array([0.02, 0.02]))
    fp = FlameModel(t).footprint([0, 0, 0.15], [0, 0, 1], cell_m=0.001)
    assert fp.area_m2 == pytest.approx(np.pi * 0.02**2, rel=0.05)
    np.testing.assert_allclose(fp.centroid_3d, [0, 0, 0.15], atol=1e-3)
    assert fp.polygon.shape[1] == 3
    np.testing.assert_allclose(fp.polygon[:, 2], 0.15, atol=1e-12)
    empty = FlameModel(t).footprint([0, 0, 0.5], [0, 0, 1])
    assert empty.area_m2 == 0 and empty.centroid_3d is None and empty.empty
    with pytest.raises(GeometryError):
        FlameModel(t).footprint([0, 0, 0], [0, 0, 0])


def test_voxel_iou_self_and_shifted() -> None:
    m = _model()
    o = np.array([-0.1, -0.1, -0.02])
    occ = m.tube.voxelize(o, 0.005, (60, 40, 70))
    assert voxel_iou(m.tube, occ, o, 0.005)[0] == pytest.approx(1.0)
    shifted = Tube(m.center + [0.01, 0, 0], m.radius)
    ev = evaluate_3d(shifted, shifted.center[-1], occ, o, 0.005, m.tip)
    assert 0.2 < ev.iou < 0.9
    assert ev.tip_error_m == pytest.approx(0.01)
    # a tube leaving the grid is charged for the voxels outside it
    long = Tube(np.vstack([m.center, m.center[-1] + [0, 0, 0.5]]), np.append(m.radius, 0.02))
    assert voxel_iou(long, occ, o, 0.005)[0] < 0.6


def test_batched_runs_match_single_tube() -> None:
    """tube_runs_batch: each candidate's coverage is its tube's silhouette up to the support-point
    hull (inscribed in the exact hull), and candidates do not leak into each other."""
    from flamectl.flame.outline import tube_runs, tube_runs_batch
    from flamectl.flame.raster import view_raster
    from flamectl.flame.viewset import ViewSet

    cams, T = cameras(), poses()
    vs = ViewSet([view_raster(cams[c], 1) for c in cams], [T[c] for c in cams])
    rng = np.random.default_rng(1)
    fam = ArcFamily()
    centers, radii = [], []
    for _ in range(4):
        c = fam.from_params([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), 0.15])
        centers.append(c.points(np.linspace(0, 1, 6) * c.length))
        radii.append(rng.uniform(0.005, 0.025, 6))
    pos, sign, ok = tube_runs_batch(np.stack(centers), np.stack(radii), vs)
    assert ok.all()
    cov = np.cumsum(np.bincount(pos, weights=sign, minlength=4 * vs.size + 1))[: 4 * vs.size]
    batch = cov.reshape(4, vs.size) > 0.5
    for k in range(4):
        p1, s1 = tube_runs(centers[k], radii[k], vs)
        single = np.cumsum(np.bincount(p1, weights=s1, minlength=vs.size + 1))[: vs.size] > 0.5
        assert not np.any(batch[k] & ~single)  # inscribed: never more than the exact hull
        assert np.count_nonzero(batch[k]) >= 0.97 * np.count_nonzero(single)


def test_cap_puts_the_tip_where_the_volume_ends() -> None:
    """The tube's last centre point is the flame's end (within the cap's radius), its volume is
    the open-ended tube's, and the open end (the centre curve's end, what a tip was before) falls
    one tip radius short of where the volume ends."""
    curve0 = ArcFamily().from_params([0.04, 0.01, 0.15])
    width = interpolant(np.linspace(0, 1, 4), [0.008, 0.015, 0.02, 0.012], 1.25, 0.015)
    m = FlameModel.from_curve(curve0, width, 16, "arc", cap=True)
    curve = m.curve
    assert curve is not None
    end = curve.points([curve.length])[0]
    t_end = curve.tangents([curve.length])[0]
    open_r = float(m.radius[-2])  # the last sampled radius, before the cap
    np.testing.assert_allclose(m.center[-2], end, atol=1e-12)
    np.testing.assert_allclose(m.curve_end, end, atol=1e-12)
    # the volume ends one tip radius past the curve's end, along its tangent
    far = end + open_r * t_end
    assert np.linalg.norm(m.tip - far) <= m.radius[-1] + 1e-9
    assert np.linalg.norm(end - far) == pytest.approx(open_r)  # the open tip's error
    assert abs(float(m.sdf([far])[0])) < 1e-9
    # the cap adds no volume: the same voxels as the open-ended tube
    open_tube = Tube(m.center[:-1], m.radius[:-1])
    lo, hi = open_tube.bounds()
    shape = tuple(int(v) for v in np.ceil((hi - lo) / 0.002) + 1)
    np.testing.assert_array_equal(
        m.tube.voxelize(lo, 0.002, shape), open_tube.voxelize(lo, 0.002, shape)
    )
