"""Camera viewpoints that keep the weed in view and clear of the torch; top-down weed centre."""

from __future__ import annotations

import numpy as np

from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import invert, transform_points
from flamectl.mission.verify import top_down_area
from flamectl.mission.views import aim_camera, disk_points, free_pixel, region_clear


def _camera() -> PinholeCamera:
    K = np.array([[300.0, 0.0, 159.5], [0.0, 300.0, 119.5], [0.0, 0.0, 1.0]])
    return PinholeCamera(K, np.zeros(5), 320, 240, "test")


def test_aim_camera_puts_the_target_at_the_pixel_for_any_roll() -> None:
    cam = _camera()
    eye = np.array([0.1, -0.2, 0.45])
    target = np.array([0.3, 0.05, 0.02])
    for pixel in [(160.0, 60.0), (40.0, 200.0), (300.0, 20.0)]:
        for roll in (0.0, 0.7, -2.0):
            T = aim_camera(eye, target, cam, pixel, roll)
            uv = cam.project(transform_points(invert(T), target[None]))[0]
            np.testing.assert_allclose(uv, pixel, atol=1e-6)
            np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
            np.testing.assert_allclose(T[:3, 3], eye)


def test_region_clear_rejects_blocked_or_outside_regions() -> None:
    cam = _camera()
    eye = np.array([0.0, 0.0, 0.5])
    target = np.array([0.0, 0.0, 0.0])
    blocked = np.zeros(cam.shape, dtype=bool)
    blocked[170:, 100:220] = True  # a "torch" in the lower middle
    T = aim_camera(eye, target, cam, (160.0, 80.0))
    small = disk_points(target, 0.05, 0.0)
    assert region_clear(small, cam, T, blocked)
    # a big region reaches the torch (and the border)
    assert not region_clear(disk_points(target, 0.4, 0.0), cam, T, blocked)
    # the same small region at the image centre is not clear of the "torch" when it is lower
    T_low = aim_camera(eye, target, cam, (160.0, 170.0))
    assert not region_clear(small, cam, T_low, blocked)
    # behind the camera
    assert not region_clear(small + [0.0, 0.0, 1.0], cam, T, blocked)


def test_free_pixel_is_above_the_torch_near_the_middle_column() -> None:
    cam = _camera()
    blocked = np.zeros(cam.shape, dtype=bool)
    blocked[170:, 100:220] = True
    u, v = free_pixel(blocked, cam)
    assert abs(u - cam.cx) < 5
    assert 70 <= v <= 100  # halfway between the top border and the torch (~85)


def test_top_down_centroid_of_an_oblique_disk_is_its_centre() -> None:
    # a horizontal disk seen obliquely: plain pixel means are pulled toward the camera; weighting
    # every pixel by the ground area it covers recovers the disk's centre
    cam = _camera()
    centre = np.array([0.5, 0.0, 0.0])
    T = aim_camera(np.array([0.0, 0.0, 0.4]), centre, cam)
    T_inv = invert(T)
    rays = cam.pixel_rays.reshape(-1, 3)
    R, o = T[:3, :3], T[:3, 3]
    rw = rays @ R.T
    s = -o[2] / rw[:, 2]
    P = o + s[:, None] * rw
    on = (s > 0) & (np.hypot(P[:, 0] - centre[0], P[:, 1] - centre[1]) <= 0.12)
    Pc = transform_points(T_inv, P[on])
    depth = Pc[:, 2]
    w = top_down_area(depth, rays[on], T)
    plain = P[on, :2].mean(axis=0)
    weighted = (P[on, :2] * w[:, None]).sum(axis=0) / w.sum()
    assert np.linalg.norm(plain - centre[:2]) > 0.004  # biased toward the camera
    assert plain[0] < centre[0]
    assert np.linalg.norm(weighted - centre[:2]) < 0.0015
