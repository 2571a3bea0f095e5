from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flamectl.errors import GeometryError
from flamectl.geometry.camera import PinholeCamera, camera_from_hfov, triangulate_dlt
from flamectl.geometry.lines import closest_points_lines, point_line_distance, ray_angle_rad
from flamectl.geometry.transforms import invert, look_at, matrix_from_rotvec, transform_points

# A Lepton-like camera with the distortion of the flame-sample cam1 (realistic, fairly strong).
LEPTON = PinholeCamera(
    np.array([[148.53, 0, 79.65], [0, 149.62, 59.56], [0, 0, 1]]),
    np.array([-0.1198, 0.0319, -0.00065, 0.00022, 0.0]),
    160,
    120,
    "cam1",
)


@settings(max_examples=200, deadline=None)
@given(st.floats(-0.5, 159.5), st.floats(-0.5, 119.5), st.floats(0.05, 20.0))
def test_backproject_then_project_round_trips(u: float, v: float, depth: float) -> None:
    ray = LEPTON.backproject([[u, v]])[0]
    np.testing.assert_allclose(np.linalg.norm(ray), 1.0, atol=1e-12)
    X = ray * depth / ray[2]
    np.testing.assert_allclose(LEPTON.project(X[None])[0], [u, v], atol=1e-6)


@settings(max_examples=100, deadline=None)
@given(st.floats(-0.4, 0.4), st.floats(-0.3, 0.3), st.floats(0.1, 5.0))
def test_project_then_backproject_recovers_direction(x: float, y: float, z: float) -> None:
    X = np.array([x * z, y * z, z])
    px = LEPTON.project(X[None])
    ray = LEPTON.backproject(px)[0]
    np.testing.assert_allclose(ray, X / np.linalg.norm(X), atol=1e-8)


def test_exact_values_without_distortion() -> None:
    cam = PinholeCamera(np.array([[100.0, 0, 50], [0, 100, 40], [0, 0, 1]]), np.zeros(5), 100, 80)
    np.testing.assert_allclose(cam.project([[0.1, -0.2, 1.0]]), [[60.0, 20.0]])
    assert np.isnan(cam.project([[0, 0, -1.0]])).all()
    np.testing.assert_allclose(cam.undistort_points([[60.0, 20.0]]), [[0.1, -0.2]])
    assert cam.hfov_deg() == pytest.approx(2 * np.degrees(np.arctan(0.5)))


def test_pixel_rays_match_backproject() -> None:
    rays = LEPTON.pixel_rays
    assert rays.shape == (120, 160, 3)
    np.testing.assert_allclose(rays[7, 11], LEPTON.backproject([[11, 7]])[0], atol=1e-12)


def test_the_pixel_grid_is_undistorted_once_and_serves_rays_and_rasters() -> None:
    """pixel_normalised is undistort_points of the grid row by row (bit for bit), read-only; the
    rays are backproject of the grid, bit for bit (rasters and rays share one undistortion)."""
    cam = PinholeCamera(LEPTON.K, LEPTON.dist, LEPTON.width, LEPTON.height)
    v, u = np.mgrid[0 : cam.height, 0 : cam.width]
    grid = np.column_stack([u.ravel(), v.ravel()]).astype(np.float64)
    n = cam.pixel_normalised
    assert n is cam.pixel_normalised and not n.flags.writeable
    assert np.array_equal(n, cam.undistort_points(grid))
    assert np.array_equal(cam.pixel_rays.reshape(-1, 3), cam.backproject(grid))


def test_rays_in_another_frame_pass_through_the_point() -> None:
    T_cam_world = invert(look_at([0.5, -0.4, 0.3], [0, 0, 0]))
    X = np.array([[0.01, 0.02, -0.03]])
    px = LEPTON.project_from(T_cam_world, X)
    origin, d = LEPTON.rays_in(T_cam_world, px)
    assert point_line_distance(X, origin, d[0])[0] < 1e-9


def test_dlt_triangulation_recovers_point(rng: np.random.Generator) -> None:
    X = np.array([0.05, -0.02, 0.3])
    poses = [invert(look_at([0.5, 0, 0.3], X)), invert(look_at([0, 0.1, -0.1], X + [0, 0, 0.05]))]
    normalised = [LEPTON.undistort_points(LEPTON.project_from(T, X[None]))[0] for T in poses]
    Xh = triangulate_dlt(normalised, [T[:3] for T in poses])
    np.testing.assert_allclose(Xh, X, atol=1e-9)


def test_camera_validation() -> None:
    with pytest.raises(GeometryError, match="shape"):
        PinholeCamera(np.eye(2), np.zeros(5), 10, 10)
    with pytest.raises(GeometryError, match="NaN"):
        PinholeCamera(np.full((3, 3), np.nan), np.zeros(5), 10, 10)
    with pytest.raises(GeometryError, match="coefficients"):
        PinholeCamera(np.eye(3), np.zeros(3), 10, 10)
    with pytest.raises(GeometryError, match="positive"):
        PinholeCamera(np.eye(3), np.zeros(5), 0, 10)


def test_scaled_and_hfov() -> None:
    cam = camera_from_hfov(57.0, 160, 120)
    assert cam.hfov_deg() == pytest.approx(57.0)
    half = cam.scaled(0.5)
    assert half.shape == (60, 80)
    # the same 3-D point lands at half the pixel coordinates (pixel-centre convention)
    X = np.array([[0.1, 0.05, 1.0]])
    np.testing.assert_allclose((cam.project(X) + 0.5) * 0.5 - 0.5, half.project(X), atol=1e-9)


@settings(max_examples=100)
@given(
    st.lists(st.floats(-2, 2), min_size=12, max_size=12),
)
def test_closest_points_are_mutually_perpendicular(vals: list[float]) -> None:
    p1, d1, p2, d2 = (np.array(vals[i : i + 3]) for i in range(0, 12, 3))
    if np.linalg.norm(d1) < 1e-3 or np.linalg.norm(d2) < 1e-3:
        return
    if np.linalg.norm(np.cross(d1 / np.linalg.norm(d1), d2 / np.linalg.norm(d2))) < 1e-3:
        return  # near-parallel: the closest pair is not unique
    X1, X2, _, _ = closest_points_lines(p1, d1, p2, d2)
    w = X1 - X2
    assert abs(w @ d1) < 1e-6 * max(1, np.linalg.norm(w))
    assert abs(w @ d2) < 1e-6 * max(1, np.linalg.norm(w))


def test_ray_angle_is_acute() -> None:
    assert ray_angle_rad([1, 0, 0], [-1, 0, 0]) == pytest.approx(0.0)
    assert ray_angle_rad([1, 0, 0], [0, 1, 0]) == pytest.approx(np.pi / 2)
    T = matrix_from_rotvec([0, 0, 0.3])
    assert ray_angle_rad([1, 0, 0], transform_points(T, [1, 0, 0])) == pytest.approx(0.3)


def test_pixel_rays_in_equals_rays_in_on_whole_pixels(rng: np.random.Generator) -> None:
    """The cached lookup gives exactly the rays of :meth:`rays_in` (bit for bit: the fit's
    results must not move), and falls back to it for fractional or outside pixels."""
    T = np.eye(4)
    T[:3, :3] = matrix_from_rotvec(rng.normal(size=3))[:3, :3]
    T[:3, 3] = rng.normal(size=3)
    px = np.column_stack([rng.integers(0, 160, 200), rng.integers(0, 120, 200)]).astype(float)
    o0, d0 = LEPTON.rays_in(T, px)
    o1, d1 = LEPTON.pixel_rays_in(T, px)
    assert np.array_equal(o0, o1) and np.array_equal(d0, d1)
    for odd in ([[10.5, 3.0]], [[-1.0, 3.0]], [[160.0, 3.0]], [[3.0, 120.0]]):
        assert np.array_equal(LEPTON.pixel_rays_in(T, odd)[1], LEPTON.rays_in(T, odd)[1])
    # another pose is not served from the first one's rays
    T2 = T.copy()
    T2[:3, :3] = matrix_from_rotvec(rng.normal(size=3))[:3, :3]
    assert np.array_equal(LEPTON.pixel_rays_in(T2, px)[1], LEPTON.rays_in(T2, px)[1])
    assert not np.allclose(LEPTON.pixel_rays_in(T2, px)[1], d0)
