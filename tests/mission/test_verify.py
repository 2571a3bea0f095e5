"""Verification metrics against hand-computed values; the hot-spot reprojection through depth."""

from __future__ import annotations

import numpy as np
import pytest

from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import compose, invert, look_at, transform_points
from flamectl.mission.verify import (
    evaluate,
    hotspot_mask,
    overlay,
    precision_in_box,
    reproject_mask,
)


def _cam(w: int = 80, h: int = 60, f: float = 60.0, name: str = "cam") -> PinholeCamera:
    return PinholeCamera(
        np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]]), np.zeros(5), w, h, name
    )


def test_precision_hand_computed() -> None:
    hot = np.zeros((20, 20), bool)
    hot[5:9, 5:10] = True  # 4 × 5 = 20 hot pixels, columns 5..9
    # box covers columns 5..7 (x1 = 8), rows 0..19: 4 × 3 = 12 inside
    prec, n_hot, n_in = precision_in_box(hot, (5.0, 0.0, 8.0, 20.0))
    assert (n_hot, n_in) == (20, 12)
    assert prec == pytest.approx(12 / 20)
    assert precision_in_box(np.zeros((4, 4), bool), (0, 0, 4, 4))[0] is None


def test_hotspot_threshold_is_ambient_plus_delta_largest_region() -> None:
    t = np.full((30, 40), 295.0, np.float32)
    t[10:14, 10:16] = 340.0  # 24 px
    t[25, 35] = 400.0  # a single hot pixel elsewhere
    mask, thr = hotspot_mask(t, 15.0)
    assert thr == pytest.approx(310.0)
    assert mask.sum() == 24 and mask[10, 10] and not mask[25, 35]
    all_mask, _ = hotspot_mask(t, 15.0, keep="all", min_area_px=1)
    assert all_mask.sum() == 25
    ex = np.zeros_like(mask)
    ex[10:14, 10:16] = True
    mask2, _ = hotspot_mask(t, 15.0, exclude=ex, min_area_px=1)
    assert mask2.sum() == 1 and mask2[25, 35]


def test_evaluate_offset_and_centre_on_a_flat_ground() -> None:
    # RGB-D camera 1 m above flat ground looking straight down; depth = 1 m everywhere
    cam = _cam()
    T_odom_rgbd = look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], up=(0.0, 1.0, 0.0))
    depth = np.ones(cam.shape, np.float32)
    hot = np.zeros(cam.shape, bool)
    hot[20:30, 30:40] = True  # 100 px, centre (34.5, 24.5)
    bbox = (25.0, 15.0, 45.0, 35.0)  # contains the hot square
    # weed centre: ground point seen at pixel (34.5, 24.5) shifted by 6 px in u → 6/60 m = 10 cm
    ray = cam.backproject(np.array([[34.5 + 6, 24.5]]))[0]
    weed_cam = ray / ray[2] * 1.0
    weed_odom = transform_points(T_odom_rgbd, weed_cam)
    r = evaluate(hot, bbox, depth, cam, T_odom_rgbd, weed_odom)
    assert r.precision == pytest.approx(1.0)
    assert r.hotspot_center == pytest.approx((34.5, 24.5))
    assert r.center_offset_cm == pytest.approx(10.0, rel=1e-6)
    assert r.hot_px == 100 and r.hot_in_box_px == 100
    assert r.hotspot_center_odom[2] == pytest.approx(0.0, abs=1e-9)


def test_evaluate_without_hot_spot() -> None:
    cam = _cam()
    r = evaluate(
        np.zeros(cam.shape, bool), (0, 0, 5, 5), np.ones(cam.shape), cam, np.eye(4), np.zeros(3)
    )
    assert r.precision is None and r.center_offset_cm is None and r.hot_px == 0


def test_reprojection_through_depth_matches_direct_projection() -> None:
    # a thermal camera beside the RGB-D camera; a hot disc on the ground
    rgb = _cam(160, 120, 120.0, "rgb")
    th = _cam(80, 60, 60.0, "th")
    T_odom_rgbd = look_at([0.0, 0.0, 0.8], [0.05, 0.0, 0.0], up=(1.0, 0.0, 0.0))
    T_odom_th = look_at([0.05, 0.05, 0.7], [0.0, 0.0, 0.0], up=(1.0, 0.0, 0.0))
    # depth of the ground plane z = 0 for every RGB pixel
    rays = rgb.pixel_rays @ T_odom_rgbd[:3, :3].T
    s = -T_odom_rgbd[2, 3] / rays[..., 2]
    depth = (s * rgb.pixel_rays[..., 2]).astype(np.float32)
    # hot disc of radius 5 cm at (0.02, -0.01) drawn in the thermal image
    ray_th = th.pixel_rays @ T_odom_th[:3, :3].T
    s_th = -T_odom_th[2, 3] / ray_th[..., 2]
    ground_th = T_odom_th[:3, 3] + s_th[..., None] * ray_th
    hot_th = np.hypot(ground_th[..., 0] - 0.02, ground_th[..., 1] + 0.01) < 0.05
    T_th_rgbd = compose(invert(T_odom_th), T_odom_rgbd)
    hot_rgb = reproject_mask(hot_th, th, depth, rgb, T_th_rgbd)
    ground_rgb = T_odom_rgbd[:3, 3] + s[..., None] * rays
    truth = np.hypot(ground_rgb[..., 0] - 0.02, ground_rgb[..., 1] + 0.01) < 0.05
    # agree except along the border (thermal pixels are coarser)
    disagree = np.count_nonzero(hot_rgb != truth)
    assert disagree < 0.12 * truth.sum()
    r = evaluate(hot_rgb, (0, 0, 160, 120), depth, rgb, T_odom_rgbd, np.array([0.02, -0.01, 0.0]))
    assert r.center_offset_cm < 0.5


def test_overlay_draws_box_and_red() -> None:
    img = np.zeros((20, 20, 3), np.uint8)
    hot = np.zeros((20, 20), bool)
    hot[8:12, 8:12] = True
    out = overlay(img, hot, (2.0, 2.0, 18.0, 18.0))
    assert out[10, 10, 2] > 100 and out[10, 10, 1] == 0
    assert tuple(out[2, 10]) == (0, 255, 0)


def test_reprojection_skips_ground_hidden_behind_a_leaf() -> None:
    """Soil that the thermal camera cannot see (behind a raised leaf) does not take the leaf's heat."""
    rgb = _cam(160, 120, 120.0, "rgb")
    th = _cam(80, 60, 60.0, "th")
    T_odom_rgbd = look_at([0.0, 0.0, 0.8], [0.0, 0.0, 0.0], up=(1.0, 0.0, 0.0))
    T_odom_th = look_at([0.3, 0.0, 0.6], [0.0, 0.0, 0.0], up=(1.0, 0.0, 0.0))  # oblique view
    rays = rgb.pixel_rays @ T_odom_rgbd[:3, :3].T
    # ground z = 0, with a 10 cm high leaf (disc of radius 5 cm at the origin)
    s_g = -T_odom_rgbd[2, 3] / rays[..., 2]
    s_l = (0.10 - T_odom_rgbd[2, 3]) / rays[..., 2]
    pl = T_odom_rgbd[:3, 3] + s_l[..., None] * rays
    on_leaf = np.hypot(pl[..., 0], pl[..., 1]) < 0.05
    s = np.where(on_leaf, s_l, s_g)
    depth = (s * rgb.pixel_rays[..., 2]).astype(np.float32)
    # the thermal camera sees the hot leaf (and nothing else hot)
    ray_th = th.pixel_rays @ T_odom_th[:3, :3].T
    s_th = (0.10 - T_odom_th[2, 3]) / ray_th[..., 2]
    p_th = T_odom_th[:3, 3] + s_th[..., None] * ray_th
    hot_th = np.hypot(p_th[..., 0], p_th[..., 1]) < 0.05
    T_th_rgbd = compose(invert(T_odom_th), T_odom_rgbd)
    naive = reproject_mask(hot_th, th, depth, rgb, T_th_rgbd, occlusion_tol_m=None)
    hot = reproject_mask(hot_th, th, depth, rgb, T_th_rgbd)
    assert np.count_nonzero(naive & ~on_leaf) > 20  # the leaf's shadow on the soil
    assert np.count_nonzero(hot & ~on_leaf) < 0.2 * np.count_nonzero(naive & ~on_leaf)
    assert np.count_nonzero(hot & on_leaf) > 0.8 * np.count_nonzero(on_leaf)
