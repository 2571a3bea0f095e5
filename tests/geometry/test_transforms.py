from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from flamectl.errors import GeometryError
from flamectl.geometry.transforms import (
    check_transform,
    compose,
    invert,
    look_at,
    matrix_from_quat,
    matrix_from_rotvec,
    quat_from_matrix,
    rotation_angle_deg,
    rotvec_from_matrix,
    se2_matrix,
    transform_points,
)

finite = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
vec3 = arrays(np.float64, 3, elements=finite)


@st.composite
def rigid(draw: st.DrawFn) -> np.ndarray:
    rv = draw(vec3)
    t = draw(vec3)
    return matrix_from_rotvec(rv, t)


@given(rigid())
def test_inverse_composes_to_identity(T: np.ndarray) -> None:
    np.testing.assert_allclose(compose(T, invert(T)), np.eye(4), atol=1e-9)
    np.testing.assert_allclose(compose(invert(T), T), np.eye(4), atol=1e-9)
    np.testing.assert_allclose(invert(invert(T)), T, atol=1e-9)


@given(rigid(), rigid(), arrays(np.float64, (5, 3), elements=finite))
def test_composition_matches_sequential_mapping(
    T_a_b: np.ndarray, T_b_c: np.ndarray, P: np.ndarray
) -> None:
    direct = transform_points(compose(T_a_b, T_b_c), P)
    stepwise = transform_points(T_a_b, transform_points(T_b_c, P))
    np.testing.assert_allclose(direct, stepwise, atol=1e-9)
    np.testing.assert_allclose(
        invert(compose(T_a_b, T_b_c)), compose(invert(T_b_c), invert(T_a_b)), atol=1e-9
    )


@given(rigid())
def test_rotvec_and_quat_round_trip(T: np.ndarray) -> None:
    R = T[:3, :3]
    np.testing.assert_allclose(matrix_from_rotvec(rotvec_from_matrix(T))[:3, :3], R, atol=1e-9)
    q = quat_from_matrix(T)
    assert q[3] >= 0
    np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-12)
    np.testing.assert_allclose(matrix_from_quat(q, T[:3, 3]), T, atol=1e-9)
    check_transform(T)


def test_known_values() -> None:
    T = matrix_from_rotvec([0, 0, np.pi / 2], [1, 0, 0])
    np.testing.assert_allclose(transform_points(T, [1, 0, 0]), [1, 1, 0], atol=1e-12)
    np.testing.assert_allclose(
        matrix_from_quat([0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)])[:3, :3],
        T[:3, :3],
        atol=1e-12,
    )
    assert rotation_angle_deg(T, np.eye(4)) == pytest.approx(90.0)
    np.testing.assert_allclose(se2_matrix(1, 2, np.pi / 2)[:3, 3], [1, 2, 0])


def test_look_at_points_the_optical_axis() -> None:
    T_world_cam = look_at([0, 0, 1], [1, 0, 0])
    z = T_world_cam[:3, 2]
    np.testing.assert_allclose(z, np.array([1, 0, -1]) / np.sqrt(2), atol=1e-12)
    check_transform(T_world_cam)
    # image "down" (+y) points towards the ground
    assert T_world_cam[2, 1] < 0


@pytest.mark.parametrize(
    ("bad", "fragment"),
    [
        (np.eye(3), "shape (4, 4)"),
        (np.full((4, 4), np.nan), "NaN"),
        (np.diag([2.0, 1, 1, 1]), "not a proper rotation"),
        (np.diag([-1.0, 1, 1, 1]), "not a proper rotation"),
        (np.vstack([np.eye(4)[:3], [1, 0, 0, 1]]), "last row"),
    ],
)
def test_check_transform_rejects(bad: np.ndarray, fragment: str) -> None:
    with pytest.raises(GeometryError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        check_transform(bad, "T_x_y")


@settings(max_examples=50)
@given(arrays(np.float64, 4, elements=st.floats(-1, 1)))
def test_quat_rejects_zero_or_accepts_any_nonzero(q: np.ndarray) -> None:
    if np.linalg.norm(q) < 1e-12:
        with pytest.raises(GeometryError):
            matrix_from_quat(q)
    else:
        check_transform(matrix_from_quat(q))


def test_import_does_not_load_scipy_spatial() -> None:
    """scipy.spatial (~0.5 s of start-up) loads on the first rotation call, not on import:
    ``flamectl flame-fit`` only composes rigid transforms."""
    import subprocess
    import sys

    code = (
        "import sys, flamectl.geometry.transforms as t; "
        "assert 'scipy.spatial' not in sys.modules, 'imported'; "
        "t.matrix_from_rotvec([0, 0, 0.1]); assert 'scipy.spatial' in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def _check_reference(A: np.ndarray, tol: float = 1e-4) -> bool:
    """check_transform's acceptance as numpy's allclose and det say it."""
    R = A[:3, :3]
    if not np.allclose(A[3], [0.0, 0.0, 0.0, 1.0], atol=tol):
        return False
    return not (float(np.max(np.abs(R.T @ R - np.eye(3)))) > tol or np.linalg.det(R) < 0)


def test_check_transform_accepts_exactly_what_allclose_and_det_accept() -> None:
    """The fast checks (frame lists parse thousands of poses) decide as allclose/det do, at and
    around the tolerance's edge, for reflections and for perturbed last rows."""
    rng = np.random.default_rng(7)
    n_ok = n_bad = 0
    for _ in range(3000):
        q = rng.normal(size=4)
        T = np.eye(4)
        T[:3, :3] = matrix_from_quat(q / np.linalg.norm(q))[:3, :3]
        T[:3, 3] = rng.normal(size=3)
        kind = rng.integers(4)
        if kind == 0:  # rotation noise around the tolerance
            T[:3, :3] += rng.normal(size=(3, 3)) * 10 ** rng.uniform(-6, -3.5)
        elif kind == 1:  # last row off by about the tolerance
            T[3, int(rng.integers(4))] += rng.choice([-1, 1]) * 10 ** rng.uniform(-4.5, -3.7)
        elif kind == 2:  # a reflection
            T[:3, int(rng.integers(3))] *= -1
        want = _check_reference(T)
        try:
            check_transform(T)
            got = True
        except GeometryError:
            got = False
        assert got == want, T
        n_ok += want
        n_bad += not want
    assert n_ok > 500 and n_bad > 500
