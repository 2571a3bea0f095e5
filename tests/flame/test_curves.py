from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flamectl.errors import GeometryError
from flamectl.flame.clothoid import MAX_TIP_ANGLE_RAD, THETA_STEP
from flamectl.flame.curves import CURVES, ArcCurve, ArcFamily, curve_family


def test_arc_closed_form_matches_paper() -> None:
    X_M = np.array([0.05, 0.02, 0.15])
    c = ArcCurve(X_M)
    n = np.linalg.norm(X_M)
    alpha = 4 * np.arcsin(np.linalg.norm(X_M[:2]) / n)
    assert c.alpha == pytest.approx(alpha)
    assert c.beta == pytest.approx(np.arctan2(0.02, 0.05))
    assert c.radius == pytest.approx((n / 2) / np.sin(alpha / 4))
    assert c.length == pytest.approx(c.radius * alpha)
    np.testing.assert_allclose(c.points([c.length / 2])[0], X_M, atol=1e-12)
    # the arc centre X_O = R_Z(β) [r 0 0] is equidistant from every point
    X_O = c.radius * np.array([np.cos(c.beta), np.sin(c.beta), 0.0])
    d = np.linalg.norm(c.points(np.linspace(0, c.length, 9)) - X_O, axis=1)
    np.testing.assert_allclose(d, c.radius, rtol=1e-10)


@pytest.mark.parametrize("eps", [0.0, 1e-15, 1e-9, 1e-6, 1e-3])
def test_straight_limit_is_finite(eps: float) -> None:
    c = ArcFamily().from_params([eps, 0.0, 0.2])
    pts = c.points(np.linspace(0, c.length, 11))
    tan = c.tangents(np.linspace(0, c.length, 11))
    assert np.all(np.isfinite(pts)) and np.all(np.isfinite(tan))
    assert c.length == pytest.approx(0.4, rel=1e-4)
    np.testing.assert_allclose(pts[-1], [0, 0, 0.4], atol=4 * eps + 1e-9)  # h ∝ s²
    rec = c.record_params()
    assert rec["alpha"] <= 4.01 * eps / 0.2 + 1e-12
    assert rec["r"] is None or np.isfinite(rec["r"])


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-0.3, 0.3),
    st.floats(-0.3, 0.3),
    st.floats(0.01, 0.5),
    st.sampled_from(["arc", "line"]),
)
def test_curve_properties(x: float, y: float, z: float, name: str) -> None:
    fam = CURVES[name]
    c = fam.from_params([x, y, z])
    s = np.linspace(0, c.length, 33)
    P = c.points(s)
    T = c.tangents(s)
    np.testing.assert_allclose(P[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(T, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(P[16], [x, y, z], atol=1e-9)  # midpoint parametrisation
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
    assert seg == pytest.approx(c.length, rel=2e-3)
    if name == "arc":
        np.testing.assert_allclose(T[0], [0, 0, 1], atol=1e-12)  # leaves the nozzle along +Z
    # tip round trip (an arc from a tip reaches at most a half turn: z of the tip > 0)
    if P[-1][2] > 1e-3:
        p2 = fam.params_from_tip(P[-1])
        np.testing.assert_allclose(p2, [x, y, z], atol=1e-7)


def test_unknown_family() -> None:
    with pytest.raises(GeometryError, match="known: arc, clothoid, line"):
        curve_family("spline")


@settings(max_examples=60, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(0.05, 0.5))
def test_clothoid_properties(x: float, y: float, z: float) -> None:
    fam = CURVES["clothoid"]
    tip = np.array([x, y, z])
    if np.arctan2(np.hypot(x, y), z) > MAX_TIP_ANGLE_RAD:
        pts, _ = fam.points_from_tips(tip[None], np.linspace(0, 1, 5))
        assert np.isnan(pts).all()  # no clothoid from +Z ends there: infeasible
        return
    c = fam.from_params(tip)
    s = np.linspace(0, c.length, 401)
    P, T = c.points(s), c.tangents(s)
    np.testing.assert_allclose(P[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(P[-1], tip, atol=2e-4 * c.length)  # parametrised by its tip
    np.testing.assert_allclose(T[0], [0, 0, 1], atol=1e-12)
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
    assert seg == pytest.approx(c.length, rel=1e-4)
    # the tangent is the derivative of the points, and its turn grows as s² (curvature ∝ s)
    np.testing.assert_allclose(np.gradient(P, s, axis=0)[1:-1], T[1:-1], atol=1e-3)
    np.testing.assert_allclose(T[:, 2], np.cos(c.theta * (s / c.length) ** 2), atol=1e-9)
    # the search's path interpolates the positions in Θ (clothoid.fraction_table): within its
    # bound (h² / 8 · max |∂²/∂Θ²| = (THETA_STEP)² / 40 of the length) of the exact Fresnel points
    pts, L = fam.points_from_tips(tip[None], s[::20] / c.length)  # a table per fraction set
    np.testing.assert_allclose(pts[0], P[::20], atol=THETA_STEP**2 / 40 * c.length + 1e-12)
    assert L[0] == pytest.approx(c.length)
    mid = fam.params_from_midpoint(c.points([c.length / 2])[0])
    np.testing.assert_allclose(mid, tip, atol=5e-4 * c.length)


def test_clothoid_straight_limit() -> None:
    c = CURVES["clothoid"].from_params([1e-9, 0.0, 0.2])
    assert np.isfinite(c.points([0.0, 0.1, c.length])).all()
    assert c.length == pytest.approx(0.2)
