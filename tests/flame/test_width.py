from __future__ import annotations

import numpy as np
import pytest

from flamectl.flame.width import ThinPlateGP, constant_width, interpolant, thin_plate


def test_thin_plate_kernel_is_psd(rng: np.random.Generator) -> None:
    u = rng.uniform(0, 1, 50)
    K = thin_plate(u, u, 1.25, 0.015)
    assert np.all(np.linalg.eigvalsh(K) > -1e-12)
    assert K[0, 0] == pytest.approx(0.015**2)


def test_gp_recovers_profile_and_variance(rng: np.random.Generator) -> None:
    u = rng.uniform(0.1, 0.7, 200)
    true = lambda x: 0.008 + 0.02 * x  # noqa: E731
    w = true(u) + rng.normal(0, 0.002, u.size)
    gp = ThinPlateGP().fit(u, w)
    q = np.linspace(0.15, 0.65, 11)
    np.testing.assert_allclose(gp.mean(q), true(q), atol=1.5e-3)
    v = gp.var(np.array([0.4, 1.0]))
    assert v[0] < v[1]  # uncertain where there is no data (the tip)
    assert np.all(np.isfinite(gp.var(np.linspace(0, 1, 50))))


def test_interpolant_through_knots() -> None:
    u = np.linspace(0, 1, 5)
    w = np.array([0.01, 0.015, 0.02, 0.018, 0.012])
    f = interpolant(u, w, 1.25, 0.015)
    np.testing.assert_allclose(f.mean(u), w, atol=1e-6)
    c = constant_width(0.02)
    np.testing.assert_allclose(c.mean(np.linspace(0, 1, 7)), 0.02, atol=1e-9)
