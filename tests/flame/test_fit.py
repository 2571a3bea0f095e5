"""The fit pipeline on synthetic flames of known arc and width (rendered by flamectl's renderer)."""

from __future__ import annotations

import numpy as np
import pytest
from flame_synth import THRESHOLD_K, synth_flame

from flamectl.errors import FitError
from flamectl.flame import FitParams, fit_frame
from flamectl.flame.curves import ArcCurve

WIDTHS = np.array([0.008, 0.014, 0.018, 0.02, 0.016])
# the acceptance runs with a larger search budget than the real-time default: more depth starts
# (the default's 5 miss the basin of two of these arcs) and more evaluations
ACCURATE = FitParams(
    max_evals=400, polish_evals=150, n_polish_samples=24, tol_m=0.0005, n_depth_starts=24
)


def _errors(X_M: list[float], params: FitParams, model: str = "arc") -> tuple[float, float, float]:
    sf = synth_flame(np.array(X_M), WIDTHS, family=model)
    r = fit_frame(sf.images, sf.cameras, sf.T_cam_nozzle, THRESHOLD_K, params, model)
    u = np.linspace(0.05, 0.95, 19)
    assert r.model.width is not None and r.model.curve is not None
    w_err = float(np.max(np.abs(r.model.width.mean(u) - sf.model.width.mean(u))))
    X = np.asarray(r.model.params["midpoint"])
    a_err = float("nan")
    if model == "arc":
        a_err = float(np.degrees(abs(ArcCurve(X).alpha - ArcCurve(sf.X_M).alpha)))
    return float(np.linalg.norm(X - sf.X_M)), a_err, w_err


@pytest.mark.parametrize("X_M", [[0.0, 0.03, 0.16], [0.02, 0.0, 0.15], [0.03, -0.02, 0.14]])
def test_arc_recovered(X_M: list[float]) -> None:
    xm, a, w = _errors(X_M, ACCURATE)
    assert xm < 0.005 and a < 1.0 and w < 0.003, (xm, a, w)


def test_straight_flame_recovered() -> None:
    xm, a, w = _errors([0.0, 0.0, 0.15], ACCURATE)
    assert np.isfinite([xm, a, w]).all()
    assert xm < 0.005 and a < 1.0 and w < 0.003, (xm, a, w)


def test_line_model_on_straight_flame() -> None:
    xm, _, w = _errors([0.01, 0.02, 0.15], ACCURATE, model="line")
    assert xm < 0.005 and w < 0.003, (xm, w)


def test_default_budget_is_close() -> None:
    xm, a, w = _errors([0.0, 0.03, 0.16], FitParams())
    assert xm < 0.015 and a < 3.0 and w < 0.005, (xm, a, w)


def test_empty_view_is_a_fit_error() -> None:
    sf = synth_flame(np.array([0.0, 0.0, 0.15]), WIDTHS)
    images = dict(sf.images)
    images["cam1"] = np.full_like(images["cam1"], 290.0)
    with pytest.raises(FitError, match="cam1"):
        fit_frame(images, sf.cameras, sf.T_cam_nozzle, THRESHOLD_K)


def test_fit_reports_the_tips_spread() -> None:
    sf = synth_flame(np.array([0.0, 0.03, 0.16]), WIDTHS)
    r = fit_frame(sf.images, sf.cameras, sf.T_cam_nozzle, THRESHOLD_K, FitParams())
    assert r.tip_std_m.shape == (3,) and np.all(np.isfinite(r.tip_std_m))
    assert np.all(r.tip_std_m > 0.0) and np.all(r.tip_std_m < 0.05), r.tip_std_m
    assert r.record("x")["tip_std_m"] == [round(float(v), 5) for v in r.tip_std_m]


# the cap with the search budget it needs (a short search stops before the blunt-ended optimum)
CAPPED = FitParams(cap_tip=True, max_evals=400, polish_evals=100)


@pytest.mark.parametrize("X_M", [[0.0, 0.03, 0.16], [0.03, -0.02, 0.14]])
def test_fitted_tip_is_where_the_flame_ends(X_M: list[float]) -> None:
    """Ground truth: the synthetic flame's volume ends one tip radius past its centre curve's
    end. The fit's tip (its cap point) lands there; the open end of its centre curve (what the
    tip was before the cap) is farther from it."""
    sf = synth_flame(np.array(X_M), WIDTHS, family="arc")
    r = fit_frame(sf.images, sf.cameras, sf.T_cam_nozzle, THRESHOLD_K, CAPPED)
    c = sf.model.curve
    assert c is not None
    flame_end = c.points([c.length])[0] + WIDTHS[-1] * c.tangents([c.length])[0]
    tip_err = float(np.linalg.norm(r.model.tip - flame_end))
    open_err = float(np.linalg.norm(r.model.curve_end - flame_end))
    assert tip_err < 0.008, tip_err
    assert open_err > tip_err, (open_err, tip_err)
