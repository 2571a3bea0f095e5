"""Weed localisation through a known calibration chain: odom ← body ← arm ← ee(q) ← rgbd."""

from __future__ import annotations

import numpy as np
import pytest

from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import compose, matrix_from_rotvec, se2_matrix
from flamectl.hardware.kinematics import z1
from flamectl.mission.chain import Chain
from flamectl.mission.detect import ExgDetector
from flamectl.mission.localize import locate_scene, nearest_plant

RGB = PinholeCamera(
    np.array([[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]]), np.zeros(5), 320, 240, "rgbd"
)
T_EE_RGBD = np.array(
    [
        [0.0, -0.43474906583117584, 0.9005516363645784, 0.02],
        [-1.0, 0.0, 0.0, 0.0],
        [0.0, -0.9005516363645784, -0.43474906583117584, 0.08],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
EXTRINSICS = {
    "T_body_arm": compose(se2_matrix(0.15, 0.0, 0.0, 0.09)),
    "T_ee_rgbd": T_EE_RGBD,
    "T_ee_nozzle": np.eye(4),
    "T_body_cam0": np.eye(4),
    "T_ee_cam1": np.eye(4),
}


def render(
    T_odom_rgbd: np.ndarray, plants: list[tuple[float, float, float, float]]
) -> tuple[np.ndarray, np.ndarray]:
    """Colour + z-depth of soil (z = 0) with flat green discs (x, y, radius, height) above it."""
    rays_c = RGB.pixel_rays
    rays = rays_c @ T_odom_rgbd[:3, :3].T
    o = T_odom_rgbd[:3, 3]
    s = (0.0 - o[2]) / rays[..., 2]
    color = np.empty((*RGB.shape, 3), np.uint8)
    rng = np.random.default_rng(1)
    color[...] = np.clip(np.array([60, 90, 125]) + rng.normal(0, 8, (*RGB.shape, 1)), 0, 255)
    for x, y, r, h in plants:
        sh = (h - o[2]) / rays[..., 2]
        p = o + sh[..., None] * rays
        on = np.hypot(p[..., 0] - x, p[..., 1] - y) <= r
        nearer = on & (sh < s)
        s = np.where(nearer, sh, s)
        color[nearer] = (45, 150, 60)
    depth = (s * rays_c[..., 2]).astype(np.float32)
    return color, depth


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.0])
def test_weed_centre_through_the_chain(yaw: float) -> None:
    T_odom_body = se2_matrix(1.0, -0.5, yaw, 0.52) @ matrix_from_rotvec([0.0, 0.02, 0.0])
    q = np.array([0.0, 2.01, -1.2, 0.24, 0.0, 0.0])  # flange 0.4 m ahead, pitched 60° down
    chain = Chain(T_odom_body, z1.forward_kinematics(q), EXTRINSICS)
    T = chain.T_odom_rgbd
    # the plant: where the camera's optical axis meets the ground, offset a little
    axis = T[:3, 2]
    hit = T[:3, 3] + (-T[2, 3] / axis[2]) * axis
    weed = (hit[0] + 0.03, hit[1] - 0.02, 0.05, 0.04)
    other = (hit[0] - 0.15, hit[1] + 0.12, 0.03, 0.02)
    color, depth = render(T, [weed, other])
    scene = locate_scene(color, depth, RGB, T, ExgDetector())
    assert len(scene.plants) == 2
    p = nearest_plant(scene, np.array(weed[:2]))
    assert p is not None
    # centre within 5 mm horizontally, at the plant's top height
    assert np.hypot(p.center_odom[0] - weed[0], p.center_odom[1] - weed[1]) < 0.005
    assert p.center_odom[2] == pytest.approx(0.04, abs=0.003)
    assert p.radius_m == pytest.approx(0.05, rel=0.35)  # box half-size ≥ radius (tilted view)
    assert scene.ground_z == pytest.approx(0.0, abs=0.003)
    # the other plant is located too
    q2 = nearest_plant(scene, np.array(other[:2]))
    assert q2 is not p
    assert np.hypot(q2.center_odom[0] - other[0], q2.center_odom[1] - other[1]) < 0.006


def test_chain_composes_in_matrix_order() -> None:
    T_odom_body = se2_matrix(0.3, 0.2, 0.5, 0.5)
    q = np.array([0.2, 1.0, -1.2, 0.1, 0.1, 0.2])
    ex = dict(EXTRINSICS)
    ex["T_ee_nozzle"] = matrix_from_rotvec([0, np.pi / 2, 0], [0.12, 0, 0])
    ex["T_body_cam0"] = se2_matrix(0.45, 0.0, 0.0, 0.05)
    chain = Chain(T_odom_body, z1.forward_kinematics(q), ex)
    expect = T_odom_body @ ex["T_body_arm"] @ z1.forward_kinematics(q) @ ex["T_ee_nozzle"]
    np.testing.assert_allclose(chain.T_odom_nozzle, expect)
    np.testing.assert_allclose(
        chain.T_cam_nozzle("cam0"),
        np.linalg.inv(T_odom_body @ ex["T_body_cam0"]) @ expect,
        atol=1e-12,
    )
    np.testing.assert_allclose(
        chain.T_cam_nozzle("cam1"), ex["T_ee_nozzle"], atol=1e-12
    )  # T_ee_cam1 = I
    g = chain.gravity_nozzle()
    np.testing.assert_allclose(expect[:3, :3] @ g, [0, 0, -1], atol=1e-12)


def _plant(x: float, y: float) -> object:
    from flamectl.mission.detect import Detection
    from flamectl.mission.localize import PlantLocation

    return PlantLocation(
        Detection((0, 0, 1, 1), 1.0), np.array([x, y, 0.05]), 0.05, 1.0, np.zeros((1, 2))
    )


def test_crop_rows_are_found_weeds_are_not() -> None:
    from flamectl.mission.localize import in_rows

    rng = np.random.default_rng(3)
    row = [
        _plant(0.3 + 0.45 * k + rng.normal(0, 0.02), 0.75 + rng.normal(0, 0.015))
        for k in (0, 1, 3, 4)
    ]  # a gap
    pieces = [_plant(0.3 + 0.45 + 0.05, 0.78)]  # the second crop seen in two pieces
    weeds = [_plant(1.0, 0.1), _plant(1.7, -0.3), _plant(2.1, 0.2)]
    plants = row + pieces + weeds
    rows = in_rows(plants)
    assert rows == set(range(len(row) + len(pieces)))
    assert in_rows(weeds) == set()
