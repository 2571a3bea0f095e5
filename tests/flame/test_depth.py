"""The depth line search with the bend prior (:mod:`flamectl.flame.depth`) on synthetic flames of
known geometry (rendered by flamectl's renderer, :mod:`flame_synth`)."""

from __future__ import annotations

import numpy as np
import pytest
from flame_synth import THRESHOLD_K, synth_flame

from flamectl.flame import FitParams, fit_frame, observe
from flamectl.flame.curves import curve_family
from flamectl.flame.depth import out_of_plane_bend, penalty, refine_depth
from flamectl.flame.objective import make_objective
from flamectl.flame.problem import SearchProblem

WIDTHS = np.array([0.008, 0.014, 0.018, 0.02, 0.016])
AZ = 0.3  # flame_synth's cam0 azimuth: cam0 sits along (cos AZ, sin AZ, 0) from the flame
TOWARDS_CAM0 = np.array([np.cos(AZ), np.sin(AZ), 0.0])
ACROSS = np.array([-np.sin(AZ), np.cos(AZ), 0.0])
SCAN = 16  # the scan's evaluations measured in FitParams' docstring


def _problem(X_M: np.ndarray, params: FitParams) -> tuple[SearchProblem, object]:
    sf = synth_flame(X_M, WIDTHS)
    views = [
        observe(sf.images[c], sf.cameras[c], sf.T_cam_nozzle[c], THRESHOLD_K, params)
        for c in ("cam0", "cam1")
    ]
    prob = SearchProblem(curve_family("arc"), views, make_objective("iou", views), params)
    prob.set_fidelity(params.n_polish_samples, 1)
    return prob, sf


def test_bend_is_zero_in_the_side_on_plane_and_signed_out_of_it() -> None:
    params = FitParams()
    prob, _ = _problem(np.array([0.0, 0.0, 0.15]), params)
    logw = np.log(WIDTHS)
    tips = [
        np.array([0.0, 0.0, 0.3]),
        0.05 * ACROSS + [0, 0, 0.3],
        0.05 * TOWARDS_CAM0 + [0, 0, 0.3],
    ]
    X = np.stack([prob.x_from_tip(t, logw) for t in tips])
    b = out_of_plane_bend(prob, X)
    assert abs(b[0]) < 1e-9 and abs(b[1]) < 1e-9 and b[2] == pytest.approx(0.05, abs=1e-9)
    p = penalty(prob, X, 0.27)
    delta = 0.01 * 2  # 1 % IoU per view, two views
    assert p[0] == pytest.approx(0.0, abs=1e-12) and p[1] == pytest.approx(0.0, abs=1e-12)
    assert p[2] == pytest.approx(delta * (0.05 / (0.27 * np.linalg.norm(tips[2]))) ** 2)
    assert np.all(penalty(prob, X, 0.0) == 0.0)


def test_scan_finds_the_true_depth_of_a_slipped_tip() -> None:
    """Ground truth: the synthetic flame's own tip and widths, the tip slipped 6 cm along cam0's
    ray. The scan (no prior) brings it back within 1 cm; the slipped start is 6 cm off."""
    params = FitParams(depth_scan_evals=SCAN, depth_prior_bend=0.0)
    prob, sf = _problem(np.array([0.0, 0.02, 0.15]), params)
    true_tip = sf.model.curve_end
    x_true = prob.x_from_tip(true_tip, np.log(WIDTHS))
    assert x_true is not None
    x0 = x_true.copy()
    x0[2] += 0.06
    x, f = refine_depth(prob, x0, prob(x0), params)
    assert f > prob(x0)
    assert np.linalg.norm(prob.tip(x) - true_tip) < 0.01 < np.linalg.norm(prob.tip(x0) - true_tip)


def test_off_leaves_the_fit_unchanged() -> None:
    params = FitParams(depth_scan_evals=0)
    prob, _ = _problem(np.array([0.0, 0.02, 0.15]), params)
    x0 = prob.x_from_tip(np.array([0.02, 0.05, 0.3]), np.log(WIDTHS))
    assert x0 is not None
    x, f = refine_depth(prob, x0, 1.0, params)
    assert x is x0 and f == 1.0


def _flames(n: int, max_bend_m: float, seed: int) -> list[np.ndarray]:
    """Arc midpoints bent up to ``max_bend_m`` towards/away from cam0 and across (at the
    midpoint; the tip bends ~4× as far)."""
    rng = np.random.default_rng(seed)
    return [
        rng.uniform(-max_bend_m, max_bend_m) * TOWARDS_CAM0
        + rng.uniform(-0.03, 0.03) * ACROSS
        + [0.0, 0.0, rng.uniform(0.12, 0.18)]
        for _ in range(n)
    ]


def test_fit_depth_error_is_smaller_with_the_scan() -> None:
    """Ground truth: 16 synthetic arcs bent up to 5 cm at their midpoint towards or away from
    cam0 and 3 cm across. The error of the fitted tip along cam0's line of sight (RMS) is smaller
    with the scan than without it (the default fit, as before the scan; measured 1.58 cm
    without, 1.19 cm with the scan alone, 1.31 cm with the scan and the bend prior, which pulls
    the most bent ones back)."""
    from flamectl.geometry.transforms import invert

    runs = {
        "none": FitParams(),  # the fit before the scan (the scan is opt-in)
        "scan": FitParams(depth_scan_evals=SCAN, depth_prior_bend=0.0),
        "prior": FitParams(depth_scan_evals=SCAN),
    }
    depth: dict[str, list[float]] = {k: [] for k in runs}
    for X_M in _flames(16, 0.05, 1):
        sf = synth_flame(X_M, WIDTHS)
        tip = sf.model.tip
        o = invert(sf.T_cam_nozzle["cam0"])[:3, 3]
        d = (tip - o) / np.linalg.norm(tip - o)
        for key, params in runs.items():
            r = fit_frame(sf.images, sf.cameras, sf.T_cam_nozzle, THRESHOLD_K, params)
            depth[key].append(float((r.model.tip - tip) @ d))
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in depth.items()}
    assert rms["scan"] < 0.85 * rms["none"], rms
    assert rms["prior"] < 0.9 * rms["none"], rms
