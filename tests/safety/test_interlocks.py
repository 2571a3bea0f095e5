"""Interlock and supervision building blocks on synthetic data: keep-out cones, the horizon, person
detection, the flame probe."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from flamectl.config.schema import SafetyConfig
from flamectl.geometry.camera import PinholeCamera, camera_from_hfov
from flamectl.geometry.transforms import compose, invert, transform_from_rt
from flamectl.hardware.interfaces import BaseHealth
from flamectl.hardware.kinematics import z1
from flamectl.hardware.sim import mounts
from flamectl.safety import interlocks as il
from flamectl.safety.supervision import head_mask, probe_mask

S = SafetyConfig()
CAM = camera_from_hfov(57.0, 160, 120)


def _model() -> il.RobotModel:
    intr = mounts.nominal_intrinsics()
    return il.RobotModel(mounts.nominal_extrinsics(), {n: intr[n] for n in ("cam0", "cam1")}, S)


def _T_arm_ee_for_nozzle(position_body, direction_body) -> np.ndarray:
    d = np.asarray(direction_body, float)
    d /= np.linalg.norm(d)
    x = np.cross([0, 0, 1.0], d) if abs(d[2]) < 0.99 else np.array([1.0, 0, 0])
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(d, x), d])
    T_body_nozzle = transform_from_rt(R, position_body)
    return compose(invert(mounts.T_BODY_ARM), T_body_nozzle, invert(mounts.T_EE_NOZZLE))


def test_capture_pose_is_clear() -> None:
    m = _model()
    T = z1.forward_kinematics(mounts.capture_pose_q())
    assert il.check_keep_out(m, T, S) is None
    assert il.check_nozzle_horizon(np.eye(4), m.T_body_nozzle(T), S) is None


@pytest.mark.parametrize(
    ("pos", "direction", "hit"),
    [
        ((0.1, 0.0, 0.35), (0, 0, -1), "body"),  # above the body, straight down
        ((0.0, 0.45, -0.1), (0.0, -1.0, -0.3), "body"),  # beside it, pointing at it
        ((0.1, 0.0, 0.45), (-1.0, 0.0, -0.5), "gas_tank"),  # backwards at the tank
        ((0.75, -0.14, -0.1), (-0.28, 0.0, 0.12), "camera_cam0"),  # back at the body camera
    ],
)
def test_keep_out_hits(pos, direction, hit: str) -> None:
    m = _model()
    T = _T_arm_ee_for_nozzle(pos, direction)
    trip = il.check_keep_out(m, T, S)
    assert trip is not None
    assert hit in trip.detail


def test_keep_out_clear_ahead_and_down() -> None:
    m = _model()
    for x in (0.6, 0.7, 0.8):
        for down in (30, 60, 90):
            a = np.radians(down)
            T = _T_arm_ee_for_nozzle((x, 0.0, -0.2), (np.cos(a), 0.0, -np.sin(a)))
            assert il.check_keep_out(m, T, S) is None, (x, down)


def test_cone_hits_capsule_geometry() -> None:
    cap = il.Capsule("c", np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), 0.1)
    o = np.zeros(3)
    assert il.cone_hits_capsule(o, np.array([1.0, 0, 0]), 0.0, 5.0, cap)
    assert not il.cone_hits_capsule(o, np.array([0, 1.0, 0]), np.radians(10), 5.0, cap)
    assert not il.cone_hits_capsule(o, np.array([1.0, 0, 0]), 0.0, 0.5, cap)  # out of reach
    inside = il.Capsule("c", np.zeros(3), np.zeros(3), 0.1)
    assert il.cone_hits_capsule(o, np.array([0, 0, 1.0]), 0.0, 5.0, inside)


def test_horizon_follows_the_body_pitch() -> None:
    T_body_nozzle = transform_from_rt(
        np.eye(3)[:, [1, 2, 0]], [0.6, 0, -0.2]
    )  # nozzle +Z = body +X
    T_body_nozzle[:3, :3] = np.array(
        [[0, 0, np.cos(0.3)], [1, 0, 0], [0, 1, -np.sin(0.3)]]
    )  # 17° down
    assert il.check_nozzle_horizon(np.eye(4), T_body_nozzle, S) is None
    pitch_up = transform_from_rt(
        np.array([[np.cos(0.3), 0, np.sin(0.3)], [0, 1, 0], [-np.sin(0.3), 0, np.cos(0.3)]]).T,
        [0, 0, 0.5],
    )
    assert il.check_nozzle_horizon(pitch_up, T_body_nozzle, S) is not None


def test_base_checks() -> None:
    assert il.check_base(BaseHealth(False, 0.1, True, False), S) is None
    assert il.check_base(BaseHealth(True, 0.1, True, False), S).name == "estop"
    assert il.check_base(BaseHealth(False, float("nan"), True, False), S).name == "estop_keepalive"
    assert il.check_base(BaseHealth(False, 0.1, False, False), S).name == "lease"
    assert il.check_base(BaseHealth(False, 0.1, True, True), S).name == "base_moving"


def test_arm_pose_check() -> None:
    T = np.eye(4)
    assert il.check_arm_pose(T, T, S) is None
    T2 = T.copy()
    T2[0, 3] = 0.02
    assert il.check_arm_pose(T2, T, S).name == "arm_pose"
    assert il.check_arm_pose(np.full((4, 4), np.nan), T, S).name == "arm_pose"


# -- person detection ---------------------------------------------------------------------------


def _scene(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (298.0 + rng.normal(0, 0.3, (120, 160))).astype(np.float32)


def _person(img: np.ndarray, u0: int = 60, v0: int = 20, w: int = 30, h: int = 60) -> np.ndarray:
    img = img.copy()
    img[v0 : v0 + h, u0 : u0 + w] = 306.5
    img[v0 : v0 + 10, u0 + 8 : u0 + w - 8] = 310.5  # head
    return img


def test_person_is_detected() -> None:
    trip = il.check_person("cam0", _person(_scene()), CAM, S)
    assert trip is not None
    assert trip.name == "person"


def test_person_next_to_the_flame_is_detected() -> None:
    img = _person(_scene(), u0=60)
    img[10:110, 92:130] = 900.0  # the flame right beside the person in the image
    img[10:110, 90:92] = 340.0
    assert il.check_person("cam1", img, CAM, S) is not None


def test_far_or_small_warm_things_are_not_people() -> None:
    img = _person(_scene(), w=8, h=16)
    assert il.check_person("cam0", img, CAM, S) is None


def test_warm_plume_and_sunny_ground_are_not_people() -> None:
    img = _scene()
    # the flame's plume: warm gas fading smoothly out of a hot core
    yy, xx = np.mgrid[0:120, 0:160]
    r = np.hypot(xx - 80, yy - 60)
    img = np.maximum(img, (700 - 9.0 * r).astype(np.float32))
    assert il.check_person("cam1", img, CAM, S) is None
    # sun-warmed ground: a broad, smooth patch just inside the band
    img = _scene() + (6.5 * np.exp(-((xx - 40) ** 2 + (yy - 80) ** 2) / 900)).astype(np.float32)
    assert il.check_person("cam0", img, CAM, S) is None


def test_ignored_pixels_are_the_robots_own() -> None:
    img = _person(_scene())
    ignore = np.zeros(img.shape, bool)
    ignore[10:90, 50:100] = True
    assert il.check_person("cam1", img, CAM, S, ignore) is None
    assert il.check_person("cam1", img, CAM, S.model_copy(update={"person_check": False})) is None


def _fringe_scene() -> np.ndarray:
    """Burnt ground next to the flame (the seed-99 false stop, cam1): a hot zone, and around it a
    band cooling from the band's top to 304 K over 14 px, then the cool ground (a sharp step)."""
    img = _scene()
    yy, xx = np.mgrid[0:120, 0:160]
    r = np.hypot(xx - 20.0, yy - 119.0)
    img[r < 60] = 360.0
    band = (r >= 60) & (r < 74)
    img[band] = (313.0 - (r[band] - 60.0) * (9.0 / 14.0)).astype(np.float32)
    return img


def test_the_warm_band_around_burnt_ground_is_not_a_person() -> None:
    img = _fringe_scene()
    assert il.check_person("cam1", img, CAM, S) is None
    # the band alone passes every older filter (size, contrast, outline): only its cooling with
    # distance from the hot zone tells it apart
    blob = (img >= S.person_temp_min_K) & (img <= S.person_temp_max_K)
    assert blob.sum() > 500


def test_a_person_standing_in_front_of_burnt_ground_is_still_seen() -> None:
    img = _fringe_scene()
    img[20:100, 95:125] = 306.5  # uniform warm body overlapping the band and the hot zone's edge
    img[20:30, 103:117] = 310.5
    trip = il.check_person("cam1", img, CAM, S)
    assert trip is not None and trip.name == "person"


# a camera 0.5 m above the ground looking 30° down, in a ground frame (x ahead, z up)
_R_CAM_DOWN = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # cam → ground
_T_GROUND_CAM = transform_from_rt(
    _R_CAM_DOWN
    @ np.array(
        [[1.0, 0, 0], [0, np.cos(-0.52), -np.sin(-0.52)], [0, np.sin(-0.52), np.cos(-0.52)]]
    ),
    [0.0, 0.0, 0.5],
)


def _render(person_at=None, patch_at=None, patch_r=0.15) -> np.ndarray:
    """Ray-cast a standing person (vertical cylinder r 0.22 m, 1.75 m, 306.5 K) and/or a warm
    disc on the ground (radius ``patch_r`` m, 307 K) from :data:`_T_GROUND_CAM` into a 298 K
    scene."""
    img = _scene()
    d = CAM.pixel_rays.reshape(-1, 3) @ _T_GROUND_CAM[:3, :3].T
    c = _T_GROUND_CAM[:3, 3]
    flat = img.reshape(-1)
    down = d[:, 2] < 0
    t_ground = np.where(down, -c[2] / np.where(down, d[:, 2], -1.0), np.inf)
    if patch_at is not None:
        g = c[:2] + t_ground[:, None] * d[:, :2]
        on = down & (np.hypot(g[:, 0] - patch_at[0], g[:, 1] - patch_at[1]) < patch_r)
        flat[on] = 307.0
    if person_at is not None:
        p = np.asarray(person_at, float)
        oc = c[:2] - p
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = 2 * (oc[0] * d[:, 0] + oc[1] * d[:, 1])
        disc = b * b - 4 * a * (oc @ oc - 0.22**2)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-b - np.sqrt(disc)) / (2 * a)
        z = c[2] + t * d[:, 2]
        hit = (disc > 0) & (t > 0) & (z >= 0) & (z <= 1.75) & (t < t_ground)
        flat[hit] = 306.5
    return flat.reshape(img.shape)


def test_with_the_camera_pose_a_warm_patch_on_the_ground_is_not_a_person() -> None:
    img = _render(patch_at=(0.7, 0.0))
    # by its size alone it would be a person-sized object within reach
    assert il.check_person("cam0", img, CAM, S) is not None
    assert il.check_person("cam0", img, CAM, S, T_ground_cam=_T_GROUND_CAM) is None
    # a person-sized warm shape lying on the ground (someone lying there) still counts
    lying = _render(patch_at=(1.0, 0.0), patch_r=0.45)
    assert il.check_person("cam0", lying, CAM, S, T_ground_cam=_T_GROUND_CAM) is not None


def test_a_blob_under_a_downward_camera_is_not_ranged_by_the_ground() -> None:
    """Straight below the camera nobody can stand: such a blob keeps its size-based range (the
    seed-99 trial-4 false stop "in cam1 at about 0.0 m" with the ground pose)."""
    down = transform_from_rt(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.5])  # looking straight down
    img = _scene()
    img[0:65, 75:85] = 307.0  # a narrow warm streak from the border to the nadir
    (blob,) = il.warm_blobs(img, CAM, S, T_ground_cam=down)
    assert blob.range_from == "size"
    assert il.check_person("cam1", img, CAM, S, T_ground_cam=down) is None


def test_an_implausible_ground_pose_is_not_trusted() -> None:
    """A camera 5 cm above the 'ground' (a wrong base pose): sizes decide, as without a pose."""
    img = _render(patch_at=(0.7, 0.0))
    low = _T_GROUND_CAM.copy()
    low[2, 3] = 0.05
    assert il.check_person("cam0", img, CAM, S, T_ground_cam=low) is not None


def test_with_the_camera_pose_a_standing_person_is_ranged_where_they_stand() -> None:
    img = _render(person_at=(1.5, 0.2))
    trip = il.check_person("cam0", img, CAM, S, T_ground_cam=_T_GROUND_CAM)
    assert trip is not None and trip.name == "person"
    assert "at about 1.3 m (where it meets the ground)" in trip.detail
    (blob,) = il.warm_blobs(img, CAM, S, T_ground_cam=_T_GROUND_CAM)
    assert blob.range_from == "ground"
    assert abs(blob.range_m - (np.hypot(1.5, 0.2) - 0.22)) < 0.1
    # the same person beside a warm patch of ground is still seen
    both = np.maximum(img, _render(patch_at=(0.7, -0.3)))
    assert il.check_person("cam0", both, CAM, S, T_ground_cam=_T_GROUND_CAM) is not None


def test_person_interlock_needs_the_outline_to_persist() -> None:
    pi = il.PersonInterlock(_model(), S)
    person, empty = _person(_scene()), _scene()
    assert pi.check("cam0", empty, CAM) is None
    assert pi.check("cam0", person, CAM) is None  # first sight: one more frame to confirm
    assert pi.check("cam0", empty, CAM) is None  # gone again: a flicker
    assert pi.check("cam0", person, CAM) is None
    trip = pi.check("cam0", person, CAM)  # still there, same place: a person
    assert trip is not None and trip.name == "person"
    moved = _person(_scene(), u0=63)  # walking: a few pixels on, still the same outline
    assert pi.check("cam0", moved, CAM) is not None
    elsewhere = _person(_scene(), u0=120)
    assert pi.check("cam0", elsewhere, CAM) is None  # a new outline elsewhere: confirm first
    pi.reset()  # armed again: the check before igniting has no history and does not wait
    assert pi.check("cam0", person, CAM) is not None
    assert il.PersonInterlock(_model(), S, persist_frames=1).check("cam0", person, CAM) is not None


def test_person_interlock_uses_the_camera_pose_from_the_robot_model() -> None:
    m = _model()
    pi = il.PersonInterlock(m, S, persist_frames=1)
    T_arm_ee = z1.forward_kinematics(mounts.capture_pose_q())
    T_odom_body = transform_from_rt(np.eye(3), [2.0, 1.0, 0.5])
    T = pi.T_ground_cam("cam0", T_odom_body, T_arm_ee)
    assert np.allclose(T, T_odom_body @ mounts.nominal_extrinsics()["T_body_cam0"])
    T1 = pi.T_ground_cam("cam1", T_odom_body, T_arm_ee)
    ext = mounts.nominal_extrinsics()
    assert np.allclose(T1, T_odom_body @ ext["T_body_arm"] @ T_arm_ee @ ext["T_ee_cam1"])


# -- the flame probe --------------------------------------------------------------------------------


def test_probe_in_front_and_head_excluded() -> None:
    intr = mounts.nominal_intrinsics()["cam1"]
    T = invert(mounts.T_EE_CAM1) @ mounts.T_EE_NOZZLE
    probe = probe_mask(intr, T, S)
    head = head_mask(intr, T, S)
    assert probe is not None
    assert probe.sum() > 100
    assert head.sum() > 100
    assert not (probe & head).any()


def test_probe_none_when_behind_the_camera() -> None:
    T = transform_from_rt(
        np.eye(3), [0.0, 0.0, -1.0]
    )  # the nozzle 1 m behind the camera, looking on
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # pointing away, backwards
    assert probe_mask(CAM, T, S) is None


# -- a recorded false stop (issue 16): run-trial --trials 15 --seed 0 --wind light, trial 15 ------
#
# Two consecutive cam0 frames (t ≈ 30.1 s and 30.2 s, burning) with the camera's ground pose: a
# warm band (30 → 37 °C, rising towards a hot spot in the bottom-right corner, r = -0.74 against
# the distance from it) cut by the right image border, 104 and 61 px, foot at 0.74 m, rising
# 0.13 / 0.09 m. Its contact with the hot zone (0.12 / 0.19 of its seen outline) is just under
# FRINGE_MIN_CONTACT, and because it touches the border the flat-patch test does not apply. A
# vertical through its innermost foot pixel leaves the image at ≈ 0.10 m, so its visible shape is
# also what a person standing there mostly out of view would show: geometry alone cannot tell.
# Measured on the band before the opening (which cut the thin part hugging the hot zone), its
# contact is 0.32 / 0.36: the fringe test recognises it.

_FALSE_STOP = Path(__file__).parent / "data" / "person_false_stop_light15.npz"


def _false_stop_frames() -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    d = np.load(_FALSE_STOP)
    return [(d["temp_K"][i], d["ignore"][i], d["T_ground_cam"][i]) for i in range(2)]


def _false_stop_camera() -> PinholeCamera:
    d = np.load(_FALSE_STOP)
    return PinholeCamera(d["K"], d["dist"], 160, 120, name="cam0")


def test_recorded_border_fringe_is_a_fringe_with_and_without_the_ground_pose() -> None:
    """Failed before the fix (issue 16): with the pose, the 61 px frame tripped at 0.7 m."""
    cam = _false_stop_camera()
    for temp_K, ignore, T_ground_cam in _false_stop_frames():
        assert il.warm_blobs(temp_K, cam, S, ignore) == []
        assert il.check_person("cam0", temp_K, cam, S, ignore) is None
        assert il.check_person("cam0", temp_K, cam, S, ignore, T_ground_cam) is None


def test_a_person_where_the_recorded_fringe_was_is_still_seen() -> None:
    """A person mostly out of view at the border, right beside the same hot spot, is as warm
    throughout: the fringe test (now judging contact on the band) does not take them for one."""
    cam = _false_stop_camera()
    for temp_K, ignore, T_ground_cam in _false_stop_frames():
        img = temp_K.copy()
        body = np.zeros(img.shape, bool)
        body[30:101, 150:160] = True
        body &= img <= S.person_temp_max_K  # the hot spot stays in front of them
        img[body] = 306.5
        trip = il.check_person("cam0", img, cam, S, ignore, T_ground_cam)
        assert trip is not None and trip.name == "person"


# -- recorded false stops in run-plot (issue 14) --------------------------------------------------
#
# Two consecutive frames each (the persistence pair that tripped), with the camera's ground pose.
# - plot_s3_strong (`run-plot --weeds 4 --rows 1 --length 2 --seed 3 --wind strong`, cam1 0.34 m
#   above the ground over the burn): the warm band around the burn, with a 34 °C plateau where
#   the strong wind laid the flame's gas on the ground; 1237 / 1295 px, cut by the top and right
#   borders, at the camera's nadir (so ranged by its size: 3.2 m). It borders the hot zone
#   (contact 0.49) but cools only to the plateau (r = -0.45 > FRINGE_MAX_CORR), so the fringe
#   test kept it, and its outline looked sharp (4.2 K) only because the rim facing the hot zone
#   (38-40 °C, against the unmeasured hot margin) entered the median. Where it faces the ground
#   it fades out: 1.4-1.5 K < person_edge_K, a ground gradient.
# - plot_s1_strong (`... --seed 1 --wind strong`, cam0) and plot_s0_light (`... --seed 0`, cam0):
#   ground heated by the burns, cut by the bottom border (58 px, and 60 px in the bottom-right
#   corner), 30 -> 37-39 °C rising towards the border, feet at 0.5-0.6 m, rising < 0.1 m. They
#   still trip: a limb of a person lying across the border shows the same sliver (a test below),
#   and a person standing just beyond the corner shows the corner sliver.

_DATA = Path(__file__).parent / "data"


def _recorded(name: str, cam: str) -> tuple[PinholeCamera, list[tuple[np.ndarray, ...]]]:
    d = np.load(_DATA / f"{name}.npz")
    frames = [(d["temp_K"][i], d["ignore"][i], d["T_ground_cam"][i]) for i in range(2)]
    return PinholeCamera(d["K"], d["dist"], 160, 120, name=cam), frames


def test_recorded_plot_fringe_with_a_plateau_is_not_a_person() -> None:
    """Failed before the fix (issue 14): both frames tripped, 'in cam1 at about 3.3 / 3.2 m'."""
    cam, frames = _recorded("person_false_stop_plot_s3_strong", "cam1")
    for temp_K, ignore, T_ground_cam in frames:
        assert il.check_person("cam1", temp_K, cam, S, ignore, T_ground_cam) is None
        assert il.check_person("cam1", temp_K, cam, S, ignore) is None
        hot = temp_K > S.person_temp_max_K
        (blob,) = [
            b.mask
            for b in il.warm_blobs(temp_K, cam, S.model_copy(update={"person_edge_K": 0.0}), ignore)
            if b.mask is not None
        ]
        # with the rim facing the hot zone in the median (as before the fix) it looked sharp
        assert il._edge_step(temp_K, blob, hot) > S.person_edge_K


def _paint(img: np.ndarray, hit: np.ndarray, temp: np.ndarray) -> np.ndarray:
    """``temp`` where ``hit``, with the Lepton's optics blur (0.6 px), behind anything hotter
    than the person band (the flame stays in front)."""
    w = cv2.GaussianBlur(hit.astype(np.float32), (0, 0), 0.6)
    layer = cv2.GaussianBlur((temp * hit).astype(np.float32), (0, 0), 0.6)
    out = img * (1 - w) + layer
    return np.where(img > S.person_temp_max_K, img, out).astype(np.float32)


def _paint_standing(
    img: np.ndarray, cam: PinholeCamera, T_ground_cam: np.ndarray, xy, r: float = 0.22
) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast a standing person (vertical cylinder, 1.75 m, 306 K, head 311 K) into ``img``;
    returns the image and the person's pixels."""
    d = cam.pixel_rays.reshape(-1, 3) @ T_ground_cam[:3, :3].T
    c = T_ground_cam[:3, 3]
    oc = c[:2] - np.asarray(xy, float)
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2 * (oc[0] * d[:, 0] + oc[1] * d[:, 1])
    disc = b * b - 4 * a * (oc @ oc - r * r)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    z = (c[2] + t * d[:, 2]).reshape(img.shape)
    hit = ((disc > 0) & (t > 0)).reshape(img.shape) & (z >= 0) & (z <= 1.75)
    return _paint(img, hit, np.where(z > 1.5, 311.0, 306.0)), hit


def _paint_lying(
    img: np.ndarray, cam: PinholeCamera, T_ground_cam: np.ndarray, xy, yaw: float, r: float
) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast a limb or body lying on the ground (horizontal cylinder of radius ``r``, 1.6 m
    long, centred at ``xy``, along ``yaw``, 306 K)."""
    d = cam.pixel_rays.reshape(-1, 3) @ T_ground_cam[:3, :3].T
    o = T_ground_cam[:3, 3]
    w = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    A = np.array([xy[0], xy[1], r]) - 0.8 * w
    dp, op = d - np.outer(d @ w, w), (o - A) - ((o - A) @ w) * w
    a, b, cc = np.einsum("ij,ij->i", dp, dp), 2 * dp @ op, op @ op - r * r
    disc = b * b - 4 * a * cc
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    s = (o + t[:, None] * d - A) @ w
    hit = ((disc > 0) & (t > 0) & (s >= 0) & (s <= 1.6)).reshape(img.shape)
    return _paint(img, hit, np.full(img.shape, 306.0)), hit


def _ground_point(cam: PinholeCamera, T_ground_cam: np.ndarray, u: int, v: int) -> np.ndarray:
    d = T_ground_cam[:3, :3] @ cam.pixel_rays[v, u]
    c = T_ground_cam[:3, 3]
    return c[:2] + (-c[2] / d[2]) * d[:2]


def _sees(img, hit, cam, ignore, T_ground_cam) -> bool:
    """A near candidate on the painted person's pixels."""
    return any(
        b.range_m <= S.person_max_distance_m and b.mask is not None and (b.mask & hit).any()
        for b in il.warm_blobs(img, cam, S, ignore, T_ground_cam)
    )


def test_a_person_beside_the_recorded_burn_is_seen() -> None:
    """cam1 looks down from 0.34 m: its view is ground within 0.5 m, and a leg 0.3-0.5 m away,
    beside the flame, must stop the torch; so must a warm body bordering the hot zone whose
    outline faces no ground at all (hot zone, burner head and image border all round)."""
    cam, frames = _recorded("person_false_stop_plot_s3_strong", "cam1")
    for temp_K, ignore, T_ground_cam in frames:
        c = T_ground_cam[:3, 3]
        for u, v in ((5, 5), (5, 30), (20, 5), (20, 30), (35, 5), (50, 5), (50, 30)):
            g = _ground_point(cam, T_ground_cam, u, v)
            xy = g + 0.1 * (g - c[:2]) / np.linalg.norm(g - c[:2])
            img, hit = _paint_standing(temp_K, cam, T_ground_cam, xy, r=0.1)
            assert _sees(img, hit, cam, ignore, T_ground_cam), (u, v)
            trip = il.check_person("cam1", img, cam, S, ignore, T_ground_cam)
            assert trip is not None and trip.name == "person", (u, v)
        img = temp_K.copy()
        body = np.zeros(img.shape, bool)
        body[0:60, 120:160] = True
        body &= img <= S.person_temp_max_K
        img[body] = 307.0
        assert il.check_person("cam1", img, cam, S, ignore, T_ground_cam) is not None


@pytest.mark.parametrize(
    "name", ["person_false_stop_plot_s1_strong", "person_false_stop_plot_s0_light"]
)
def test_a_warm_sliver_cut_by_the_border_still_counts(name: str) -> None:
    """The recorded heated ground at cam0's bottom border still trips, because a limb of a person
    lying across the border shows the same: a low sliver whose rest is out of view. (What must not
    be given up to remove those stops: ruling out a person standing there by the verticals above
    the sliver, tried for issue 14, dismissed 27 of 400 such ray-cast limbs that tripped before.)"""
    cam, frames = _recorded(name, "cam0")
    rng = np.random.default_rng(0)
    checked = 0
    for temp_K, ignore, T_ground_cam in frames:
        assert il.check_person("cam0", temp_K, cam, S, ignore, T_ground_cam) is not None
        c = T_ground_cam[:3, 3]
        for u in (30, 80, 130):
            g = _ground_point(cam, T_ground_cam, u, 119)
            yaw = float(rng.uniform(0, np.pi))
            xy = g + 0.7 * np.array([np.cos(yaw), np.sin(yaw)]) - 0.05 * (g - c[:2])
            img, hit = _paint_lying(temp_K, cam, T_ground_cam, xy, yaw, r=0.08)
            if (hit & (img >= S.person_temp_min_K)).sum() >= S.person_min_blob_px:
                assert _sees(img, hit, cam, ignore, T_ground_cam), (u, yaw)
                checked += 1
    assert checked >= 4


# -- recorded false stops in run-plot, cam1's top border (issue 14, round 3) ------------------------
#
# `run-plot --seed 2` (default plot, light) stopped after 1 weed and `--seed 0` after 4: "a
# person-sized warm object in cam1 at about 0.4 / 0.5 m (where it meets the ground)", 37 / 33 px
# at (43, 2) / (17, 2), each on the check before arming (the first frame after the arm reached a
# new pose, which trips at once). Both are the torch's own heat: seed 2 the weed w13 flamed by its
# sighting burn 6 s before (seen again from the parking pose of the re-estimate that followed),
# seed 0 the ring around w12, flamed 50 s before, 12 cm from its centre. cam1 is 0.42-0.50 m
# above the ground and looks 65° down; at its top border it sees the ground 0.44-0.49 m away and
# only the lowest 3.5-4.2 cm of anything standing there. Both slivers are 8 px wide at the border
# and 5-6 px deep, 33-40 °C in thin leaf stripes. A painted leg (r 3-5 cm) whose foot just enters
# there makes the same blob (33-44 px, 8 px wide, 6 deep): shape cannot tell, and cam0 does not
# see the spot (the column above it projects to u >= 165). What tells is where the torch burnt:
# every pixel meets the ground within 0.14 / 0.20 m of where the nozzle axis met it during a burn
# 7 / 49 s before. Each file: the frame that tripped, its pose, the frame time and the burns of
# the 120 s before it (`burnt_t_s`, `burnt_xy`: nozzle ground points, from the plot's events).


def _own_heat_recording(name: str):
    d = np.load(_DATA / f"person_false_stop_plot_{name}_cam1_top.npz")
    cam = PinholeCamera(d["K"], d["dist"], 160, 120, name="cam1")
    frame = (d["temp_K"][0], d["ignore"][0], d["T_ground_cam"][0])
    return cam, frame, float(d["t_s"][0]), d["burnt_t_s"], d["burnt_xy"]


def _interlock_with_burns(t_s: np.ndarray, xy: np.ndarray) -> il.PersonInterlock:
    pi = il.PersonInterlock(_model(), S)
    for t, g in zip(t_s, xy, strict=True):
        pi.note_burnt_ground(float(t), g)
    return pi


class _PosedCam1:
    """Poses that put the model's cam1 at a recorded ``T_ground_cam`` (the capture pose's flange,
    the base solved for), so :meth:`PersonInterlock.check` sees what the recorded run saw."""

    def __init__(self, T_ground_cam: np.ndarray) -> None:
        ext = mounts.nominal_extrinsics()
        self.T_arm_ee = z1.forward_kinematics(mounts.capture_pose_q())
        T_body_cam = ext["T_body_arm"] @ self.T_arm_ee @ ext["T_ee_cam1"]
        self.T_odom_body = T_ground_cam @ invert(T_body_cam)


@pytest.mark.parametrize("name", ["s2", "s0"])
def test_recorded_own_heat_at_cam1s_top_border_is_not_a_person(name: str) -> None:
    """Failed before the fix (the interlock had no memory of its burns: both tripped)."""
    cam, (temp_K, ignore, T_gc), t_s, burnt_t, burnt_xy = _own_heat_recording(name)
    # alone, the frame still trips: its shape is a foot's
    assert il.check_person("cam1", temp_K, cam, S, ignore, T_gc) is not None
    pose = _PosedCam1(T_gc)
    assert np.allclose(
        il.PersonInterlock(_model(), S).T_ground_cam("cam1", pose.T_odom_body, pose.T_arm_ee), T_gc
    )
    pi = _interlock_with_burns(burnt_t, burnt_xy)
    pi.reset()  # the check before arming
    assert pi.check("cam1", temp_K, cam, ignore, pose.T_odom_body, pose.T_arm_ee, t_s) is None
    (blob,) = il.warm_blobs(temp_K, cam, S, ignore, T_gc)
    assert blob.mask is not None and il.is_own_heat(cam, T_gc, blob.mask, burnt_xy)
    # the same frame with those burns more than OWN_HEAT_MEMORY_S ago, or elsewhere, trips
    old = _interlock_with_burns(burnt_t - il.OWN_HEAT_MEMORY_S - 1.0, burnt_xy)
    assert old.check("cam1", temp_K, cam, ignore, pose.T_odom_body, pose.T_arm_ee, t_s) is not None
    far = _interlock_with_burns(burnt_t, burnt_xy + [2.0, 0.0])
    assert far.check("cam1", temp_K, cam, ignore, pose.T_odom_body, pose.T_arm_ee, t_s) is not None
    # without the frame time the memory is not used
    pi.reset()
    assert pi.check("cam1", temp_K, cam, ignore, pose.T_odom_body, pose.T_arm_ee) is not None


def _top_border_legs(cam, T_gc, temp_K):
    """Standing legs (r 3-10 cm) whose foot crosses cam1's top border in 1 cm steps (``step``
    from 10 cm inside to 13 cm beyond), every 8 px along it: (image, person pixels, foot
    position, radius, path (r, u), step)."""
    c = T_gc[:3, 3]
    for r in (0.03, 0.05, 0.1):
        for u in range(4, 157, 8):
            g = _ground_point(cam, T_gc, u, 0)
            away = (g - c[:2]) / np.linalg.norm(g - c[:2])
            for step in range(-10, 14):
                xy = g + 0.01 * step * away
                img, hit = _paint_standing(temp_K, cam, T_gc, xy, r=r)
                if hit.any():
                    yield img, hit, xy, r, (r, u), step


@pytest.mark.parametrize("name", ["s2", "s0"])
def test_legs_entering_from_cam1s_top_border_are_still_seen(name: str) -> None:
    """A leg walking in across cam1's top border is seen as it enters, with the burn memory as
    without it. The one case given up: the tip of a leg (narrower at the border than an ankle)
    poking in over ground the torch burnt within OWN_HEAT_MEMORY_S. The same leg trips at most
    3 cm further in, so it is given up only for someone standing still exactly there."""
    cam, (temp_K, ignore, T_gc), t_s, burnt_t, burnt_xy = _own_heat_recording(name)
    pose = _PosedCam1(T_gc)
    seen: dict[tuple[float, int], dict[int, bool]] = {}
    for img, hit, xy, r, path, step in _top_border_legs(cam, T_gc, temp_K):
        if not any(
            b.range_m <= S.person_max_distance_m
            and b.mask is not None
            and (b.mask & hit).sum() >= 0.5 * b.area_px
            for b in il.warm_blobs(img, cam, S, ignore, T_gc)
        ):
            continue  # no candidate mostly on the leg before either (thinner than the opening,
            # below the band, or the recorded sliver beside it)
        pi = _interlock_with_burns(burnt_t, burnt_xy)
        trip = pi.check("cam1", img, cam, ignore, pose.T_odom_body, pose.T_arm_ee, t_s)
        assert trip is None or trip.name == "person"
        seen.setdefault(path, {})[step] = trip is not None
        if trip is None:  # given up: only over burnt ground, and only the tip
            assert np.min(np.hypot(*(burnt_xy - xy).T)) <= il.OWN_HEAT_RADIUS_M + r, (xy, r)
            assert hit.sum() < 100, (xy, r, hit.sum())
    n = sum(len(v) for v in seen.values())
    given_up = [(p, st) for p, v in seen.items() for st, ok in v.items() if not ok]
    assert n >= 600
    assert len(given_up) <= 0.05 * n, given_up
    for path, step in given_up:  # ... and the same leg at most 3 cm further in trips
        assert any(seen[path].get(step - k) for k in (1, 2, 3)), (path, step, seen[path])


def test_the_interlock_remembers_where_the_flame_met_the_ground_while_burning() -> None:
    pi = il.PersonInterlock(_model(), S)
    T_arm_ee = _T_arm_ee_for_nozzle((0.7, 0.1, -0.1), (0.0, 0.0, -1.0))  # straight down
    T_odom_body = transform_from_rt(np.eye(3), [2.0, 1.0, 0.5])  # nozzle 0.4 m up
    g = pi.nozzle_ground_point(T_odom_body, T_arm_ee)
    assert g is not None and np.allclose(g, [2.7, 1.1], atol=1e-6)
    empty = _scene()
    pi.check("cam1", empty, CAM, None, T_odom_body, T_arm_ee, 10.0)  # lit but not burning
    pi.check("cam1", empty, CAM, None, T_odom_body, T_arm_ee, 10.1, burning=False)
    assert len(pi._burnt_xy(10.1)) == 0
    pi.check("cam1", empty, CAM, None, T_odom_body, T_arm_ee, 10.2, burning=True)
    pi.reset()  # arming again keeps it
    for t in (10.15, 10.3):  # another camera's slightly older frame, then a newer one
        burnt = pi._burnt_xy(t)
        assert burnt.shape == (1, 2) and np.allclose(burnt, [[2.7, 1.1]]), t
    assert len(pi._burnt_xy(10.2 + il.OWN_HEAT_MEMORY_S + 0.1)) == 0  # forgotten
    # a nozzle pointing at the horizon meets no ground within reach
    level = _T_arm_ee_for_nozzle((0.7, 0.1, -0.1), (1.0, 0.0, -0.01))
    assert pi.nozzle_ground_point(T_odom_body, level) is None


@pytest.mark.xfail(
    strict=True,
    reason="known miss (issue 14, left open): a leg standing on the warm plateau merges with it "
    "into one blob, whose outline facing the ground is mostly the plateau's soft edge",
)
def test_a_leg_standing_on_ground_warmer_than_itself_is_seen() -> None:
    """cam1, run-plot seed 3 strong: the plateau around the burn is 34 °C, the painted leg 32.9
    °C. Leg and plateau are one warm blob (1278 px); its rim facing the ground steps 2.8 K
    (median) against person_edge_K = 3, so the whole blob is taken for a ground gradient. Only
    6 of the 11 rim pixels facing the ground step >= 3 K locally (the plateau alone: 1-2 of
    64-70), too thin a margin to split on."""
    cam, frames = _recorded("person_false_stop_plot_s3_strong", "cam1")
    temp_K, ignore, T_gc = frames[0]
    c = T_gc[:3, 3]
    g = _ground_point(cam, T_gc, 81, 51)
    xy = g + 0.1 * (g - c[:2]) / np.linalg.norm(g - c[:2])
    img, _ = _paint_standing(temp_K, cam, T_gc, xy, r=0.1)
    assert il.check_person("cam1", img, cam, S, ignore, T_gc) is not None


def test_the_burnt_ground_memory_is_the_robots_across_its_controllers() -> None:
    """run-plot makes one torch controller per weed: the seed-0 sliver (w12's ring) was burnt
    under the previous weed's controller. Failed before the fix (each controller forgot)."""
    cam, (temp_K, ignore, T_gc), t_s, burnt_t, burnt_xy = _own_heat_recording("s0")
    pose = _PosedCam1(T_gc)

    class _Robot:  # stands for the plot's one Robot object
        pass

    robot, other = _Robot(), _Robot()
    memory = il.burnt_ground_of(robot)
    assert il.burnt_ground_of(robot) is memory and il.burnt_ground_of(other) is not memory
    for t, g in zip(burnt_t, burnt_xy, strict=True):  # the earlier weeds' controllers
        il.PersonInterlock(_model(), S).check(
            "cam1", _scene(), cam, None, pose.T_odom_body, pose.T_arm_ee, float(t), False, memory
        )
        memory.note(float(t), g)
    fresh = il.PersonInterlock(_model(), S)  # the next weed's controller
    args = ("cam1", temp_K, cam, ignore, pose.T_odom_body, pose.T_arm_ee, t_s)
    fresh.reset()  # the check before arming
    assert fresh.check(*args, burnt=memory) is None
    fresh.reset()
    assert fresh.check(*args, burnt=il.burnt_ground_of(other)) is not None  # another robot's


def test_recorded_cam0_corner_sliver_after_ten_weeds_still_trips() -> None:
    """Left open (issue 14): `run-plot --seed 0` (light, torch unit timeout 1 s for the loaded
    test machine) stopped after 10 weeds on cam0's bottom-right corner: 58 px, foot 0.6 m, 10 px
    of border against an ankle's 10.5 px, its farthest pixel 0.34 m from the nearest burn point
    (OWN_HEAT_RADIUS_M = 0.3). The same class as the recorded cam0 corner slivers above; kept,
    not tuned away: a person standing just beyond the corner shows the same."""
    d = np.load(_DATA / "person_false_stop_plot_s0_cam0_corner.npz")
    cam = PinholeCamera(d["K"], d["dist"], 160, 120, name="cam0")
    temp_K, ignore, T_gc = d["temp_K"][0], d["ignore"][0], d["T_ground_cam"][0]
    (blob,) = il.warm_blobs(temp_K, cam, S, ignore, T_gc)
    assert blob.mask is not None
    assert not il.is_own_heat(cam, T_gc, blob.mask, d["burnt_xy"])
    assert il.check_person("cam0", temp_K, cam, S, ignore, T_gc) is not None


# -- recorded false stop in run-plot, cam0's bottom-right corner (issue 14, round 4) ---------------
#
# `run-plot --seed 1` (default plot, light) stopped after 3 weeds, during w12's dwell: "a
# person-sized warm object in cam0 at about 0.6 m (where it meets the ground) (67 px at
# (156, 115))". cam0 is 0.54 m up, looking 26° down (±22° vertically): its bottom row meets the
# ground 0.48 m ahead. The sliver is the ground w10's sighting burn heated 40 s before, 0.12 m
# from where the nozzle axis met it: every pixel lies on burnt ground, it rises 7 cm, and 11 px
# of it run along the right border, against an ankle's 10.2 px there — so the cam1 rule (the
# most border pixels on one border) kept it. But a standing leg's image runs along the verticals,
# which fan out from their vanishing point 300 px below the image: in the bottom corners they
# leave through the side border, nearly along it. The 11 px along the right border are a leg's
# length there, not its width (3.6-3.9 cm across the verticals), and a leg's edge there is just
# such a narrow strip, so narrowness cannot rule a leg out in the corners. What does: a leg is
# warm all the way up its verticals to the image border (it reaches up to v ≈ 93 there), while
# the sliver's verticals run into 26 °C ground above v = 109. Nor is it a limb lying there: it
# holds no 6 cm disc on the ground. (Further in along the bottom border a standing leg would rise
# through the whole view.) The file: the persistence pair that tripped, poses, frame times and
# the burns of the 120 s before it.


def _cam0_recording():
    d = np.load(_DATA / "person_false_stop_plot_s1_cam0_corner.npz")
    cam = PinholeCamera(d["K"], d["dist"], 160, 120, name="cam0")
    frames = [
        (
            d["temp_K"][i],
            d["ignore"][i],
            d["T_ground_cam"][i],
            d["T_odom_body"][i],
            d["T_arm_ee"][i],
        )
        for i in range(2)
    ]
    return cam, frames, d["t_s"], d["burnt_t_s"], d["burnt_xy"]


def test_recorded_own_heat_in_cam0s_bottom_corner_is_not_a_person() -> None:
    """Failed before the fix: the 11 px along the right border counted as the sliver's width
    (against an ankle's 10.2 px), so both frames tripped."""
    cam, frames, t_s, burnt_t, burnt_xy = _cam0_recording()
    model = _model()
    pi = _interlock_with_burns(burnt_t, burnt_xy)
    pi.reset()
    for (temp_K, ignore, T_gc, T_odom_body, T_arm_ee), t in zip(frames, t_s, strict=True):
        assert np.allclose(pi.T_ground_cam("cam0", T_odom_body, T_arm_ee), T_gc)
        # alone, the frame still trips: its shape is the lowest part of a leg beyond the corner
        assert il.check_person("cam0", temp_K, cam, S, ignore, T_gc) is not None
        (blob,) = il.warm_blobs(temp_K, cam, S, ignore, T_gc)
        assert blob.mask is not None and blob.mask[:, -1].sum() >= 10  # along the right border
        # its verticals leave through the right border, and most run into cool ground first
        assert not il._verticals_leave_through_the_top(cam, T_gc, blob.mask)
        assert not il.stands_up_the_verticals(temp_K, cam, T_gc, blob.mask, S)
        assert not il._holds_a_lying_part(cam, T_gc, blob.mask)
        assert il.is_own_heat(cam, T_gc, blob.mask, burnt_xy, temp_K, S)
        assert not il.is_own_heat(cam, T_gc, blob.mask, burnt_xy)  # without the image: in doubt
        assert pi.check("cam0", temp_K, cam, ignore, T_odom_body, T_arm_ee, float(t)) is None
        assert model.camera_mounts["cam0"][0] == "body"
    # the same frames with those burns elsewhere trip
    far = _interlock_with_burns(burnt_t, burnt_xy + [2.0, 0.0])
    temp_K, ignore, _, T_odom_body, T_arm_ee = frames[0]
    assert far.check("cam0", temp_K, cam, ignore, T_odom_body, T_arm_ee, float(t_s[0])) is not None


def _cam0_bottom_legs(cam, T_gc, temp_K):
    """Standing legs (r 3-10 cm) whose foot crosses cam0's bottom border in 1 cm steps (``step``
    from 10 cm inside to 13 cm beyond, towards the camera), every 8 px along it, and the right
    and left borders' lowest 40 px: (image, person pixels, foot, radius, path, step)."""
    c = T_gc[:3, 3]
    starts = [(u, 119) for u in range(4, 157, 8)] + [
        (u, v) for u in (0, 159) for v in range(80, 119, 8)
    ]
    for r in (0.03, 0.05, 0.1):
        for u, v in starts:
            g = _ground_point(cam, T_gc, u, v)
            if v == 119:
                out = (c[:2] - g) / np.linalg.norm(c[:2] - g)  # beyond the bottom: nearer
            else:  # beyond a side border: sideways, away from the optical axis
                ax = T_gc[:2, 2] / np.linalg.norm(T_gc[:2, 2])
                side = np.array([ax[1], -ax[0]]) * (1 if u > 80 else -1)
                out = side
            for step in range(-10, 14):
                xy = g + 0.01 * step * out
                img, hit = _paint_standing(temp_K, cam, T_gc, xy, r=r)
                if hit.any():
                    yield img, hit, xy, r, (r, u, v), step


def _given_up_sweep(cam, frame, t_s, burnt_t, burnt_xy, cases):
    """Run the interlock with the burn memory over painted cases that were candidates without
    it; returns (candidates, given up (path, step), seen)."""
    _, ignore, T_gc, T_odom_body, T_arm_ee = frame
    seen: dict[tuple, dict[int, bool]] = {}
    for img, hit, xy, r, path, step in cases:
        if not any(
            b.range_m <= S.person_max_distance_m
            and b.mask is not None
            and (b.mask & hit).sum() >= 0.5 * b.area_px
            for b in il.warm_blobs(img, cam, S, ignore, T_gc)
        ):
            continue  # no candidate mostly on the person before either
        pi = _interlock_with_burns(burnt_t, burnt_xy)
        trip = pi.check("cam0", img, cam, ignore, T_odom_body, T_arm_ee, t_s)
        assert trip is None or trip.name == "person"
        seen.setdefault(path, {})[step] = trip is not None
        if trip is None:  # given up: only over burnt ground, and only the edge or tip
            assert np.min(np.hypot(*(burnt_xy - xy).T)) <= il.OWN_HEAT_RADIUS_M + 0.8 + r
            assert hit.sum() < 100, (path, step, hit.sum())
    n = sum(len(v) for v in seen.values())
    given_up = [(p, st) for p, v in seen.items() for st, ok in v.items() if not ok]
    return n, given_up, seen


def test_legs_entering_cam0s_bottom_border_and_corners_are_still_seen() -> None:
    """A leg stepping in across cam0's bottom border or the lowest part of its side borders, on
    and beside the recorded burnt ground, is seen as it enters, with the burn memory as without
    it: none is given up (measured: 0 of 1891 candidates; the old rule gave up none either). A
    leg merged with the recorded sliver into one blob still has verticals running up warm."""
    cam, frames, t_s, burnt_t, burnt_xy = _cam0_recording()
    temp_K, _, T_gc = frames[0][:3]
    n, given_up, _ = _given_up_sweep(
        cam, frames[0], float(t_s[0]), burnt_t, burnt_xy, _cam0_bottom_legs(cam, T_gc, temp_K)
    )
    assert n >= 1500
    assert given_up == []


def _limbs_across_cam0s_bottom_border(cam, temp_K, T_gc):  # type: ignore[no-untyped-def]
    """Painted limbs (r 3-8 cm, 1.6 m) lying across cam0's bottom border or the lowest part of its
    side borders, at 7 yaws, stepped from beyond the border inwards: (image, hit, xy, r, key, step)."""
    c = T_gc[:3, 3]
    for r in (0.03, 0.05, 0.08):
        for u, v in [(u, 119) for u in range(10, 160, 20)] + [(159, 100), (159, 112)]:
            g = _ground_point(cam, T_gc, u, v)
            for yaw in np.linspace(0, np.pi, 7, endpoint=False):
                w = np.array([np.cos(yaw), np.sin(yaw)])
                # the limb's near end beyond the border (nearer the camera), the rest crossing
                for step in range(-4, 10, 2):
                    xy = g + 0.01 * step * (c[:2] - g) / np.linalg.norm(c[:2] - g) + 0.6 * w
                    img, hit = _paint_lying(temp_K, cam, T_gc, xy, yaw, r)
                    if hit.any() and il._touches_border(hit):
                        yield img, hit, xy, r, (r, u, v, round(yaw, 2)), step


def test_limbs_lying_across_cam0s_bottom_border_are_still_seen() -> None:
    """A limb (r 3-8 cm, 1.6 m) lying across cam0's bottom border or the lowest part of its side
    borders, at any angle, by the recorded burnt ground, trips with the burn memory as without
    (but for the edge of a thin one clipping the corner on the sliver: 2 cm further in it trips)."""
    cam, frames, t_s, burnt_t, burnt_xy = _cam0_recording()
    temp_K, _, T_gc = frames[0][:3]

    cases = _limbs_across_cam0s_bottom_border(cam, temp_K, T_gc)
    n, given_up, seen = _given_up_sweep(cam, frames[0], float(t_s[0]), burnt_t, burnt_xy, cases)
    assert n >= 200
    # measured: 1 of 1469 (the old rule: 0), a 6 cm limb whose edge clips the corner exactly
    # over the recorded sliver, merged with it (74 px, 5 rows); 2 cm further in it trips
    assert len(given_up) <= 0.01 * n, given_up
    for path, step in given_up:
        assert any(seen[path].get(step + k) for k in (-2, 2)), (path, step)


def test_recorded_cam0_corner_slivers_beyond_the_burn_memory_still_trip() -> None:
    """Left open (issue 14): the arm-moves test plot (tests/mission/test_plot_time_moves.py, seed
    5, person check on) stops during its first dwell on cam0's bottom-right corner: 48 / 39 px,
    foot 0.6 m. Its shape is the torch's heat's (its verticals all run into cool ground, it holds
    no lying limb's width), but its ground lies 0.34 m from where the nozzle axis met the ground
    0.6 s before, outside OWN_HEAT_RADIUS_M = 0.3: the memory does not say the torch heated it,
    and the radius is not widened for one recording (the ten-weeds corner above: 0.34 m too).
    Round 5: it is not burnt ground but the lit flame's edge, and with the flame's probe zone
    (which the controller passes while burning) it no longer trips:
    test_recorded_flame_edge_in_cam0s_corner_is_not_a_person."""
    d = np.load(_DATA / "person_false_stop_plot_moves_cam0_corner.npz")
    cam = PinholeCamera(d["K"], d["dist"], 160, 120, name="cam0")
    for i in range(2):
        temp_K, ignore, T_gc = d["temp_K"][i], d["ignore"][i], d["T_ground_cam"][i]
        (blob,) = il.warm_blobs(temp_K, cam, S, ignore, T_gc)
        assert blob.mask is not None
        assert not il.stands_up_the_verticals(temp_K, cam, T_gc, blob.mask, S)
        assert not il._holds_a_lying_part(cam, T_gc, blob.mask)
        assert not il.is_own_heat(cam, T_gc, blob.mask, d["burnt_xy"], temp_K, S)
        g = il._ground_points(cam, T_gc, blob.mask)
        assert g is not None
        far = np.sqrt(((g[:, None] - d["burnt_xy"][None]) ** 2).sum(2)).min(1).max()
        assert 0.3 < far < 0.36
        pi = _interlock_with_burns(d["burnt_t_s"], d["burnt_xy"])
        pi.reset()
        args = (temp_K, cam, ignore, d["T_odom_body"][i], d["T_arm_ee"][i], float(d["t_s"][i]))
        assert pi.check("cam0", *args) is not None


# -- the lit flame's edge in cam0's bottom-right corner (issue 14, round 5) -----------------------
#
# `run-plot --seed 0` (default plot, light) stopped after 3 weeds during w12's dwell: "a
# person-sized warm object in cam0 at about 0.6 m (where it meets the ground) (62 px at (156,
# 116))", 0.31-0.39 m from where the nozzle axis and the aimed flame met the ground. The
# simulator's field at that moment (dumped with the frames) shows the ground under the sliver
# unheated (25 °C): it is not burnt ground. The nozzle is 0.46 m up, pointing straight down, 0.3 m
# in front of cam0; the corner pixels' lines of sight pass 3.6-5.2 cm from the nozzle axis 8-15 cm
# below the tip, through the flame's thin outer gas, and the sliver warms smoothly towards the
# corner (26 -> 39 °C), towards the flame just out of view. The same holds for the arm-moves plot's
# corner (48 / 39 px), the 5 cm keep-out plot's (tests/mission/test_plot_keepout.py: 35 / 39 px)
# and plot seed 1's (67 px) recorded earlier: each lies wholly in the
# flame's probe zone (the supervision's probe_mask) and cools with distance from the axis's image
# (r = -0.58..-0.90). The file: the persistence pair that tripped, poses, frame times, the burns.


def _flame_edge_recordings():
    for name in (
        "person_false_stop_plot_s0_cam0_flame_edge",
        "person_false_stop_plot_keepout_cam0_flame_edge",
        "person_false_stop_plot_moves_cam0_corner",
        "person_false_stop_plot_s1_cam0_corner",
    ):
        d = np.load(_DATA / f"{name}.npz")
        cam = PinholeCamera(d["K"], d["dist"], 160, 120, name="cam0")
        for i in range(2):
            yield name, cam, d, i


def test_recorded_flame_edge_in_cam0s_corner_is_not_a_person() -> None:
    """Failed before the fix (the interlock had no notion of the lit flame's zone): every frame
    tripped, the burn memory or not."""
    model = _model()
    for name, cam, d, i in _flame_edge_recordings():
        temp_K, ignore, T_gc = d["temp_K"][i], d["ignore"][i], d["T_ground_cam"][i]
        T_odom_body, T_arm_ee, t = d["T_odom_body"][i], d["T_arm_ee"][i], float(d["t_s"][i])
        zone = probe_mask(cam, model.T_cam_nozzle("cam0", T_arm_ee), S)
        assert zone is not None
        (blob,) = il.warm_blobs(temp_K, cam, S, ignore, T_gc)
        assert blob.mask is not None and np.all(zone[blob.mask]), name
        T_cn = model.T_cam_nozzle("cam0", T_arm_ee)
        assert il.is_flame_edge(temp_K, cam, T_cn, blob.mask, zone, S), name

        poses = (cam, ignore, T_odom_body, T_arm_ee, t)

        def check(burning: bool, flame_px, img, poses=poses):
            pi = il.PersonInterlock(model, S)
            return pi.check("cam0", img, *poses, burning, il.BurntGround(), flame_px)

        assert check(True, zone, temp_K) is None, name
        assert check(True, None, temp_K) is not None  # as before the fix
        assert check(False, zone, temp_K) is not None  # no flame lit (arming): no flame's edge
        # a body there, as warm throughout, is not the flame's edge
        img = temp_K.copy()
        img[blob.mask] = 306.0
        assert check(True, zone, img) is not None, name


def test_legs_and_limbs_by_the_flame_zone_in_cam0_are_still_seen() -> None:
    """Painted standing legs (r 3-10 cm) and lying limbs across cam0's bottom border and corners,
    on the seed-1 corner recording (its flame-edge sliver in place), while the flame burns: with
    the flame zone, measured: 15 of 1891 leg candidates given up (0.8 %), all merged with the
    flame's edge in the bottom-right corner: a 3 cm leg 5-9 cm inside the corner, and up the right
    border's lowest 16 px the edge of a 3-10 cm leg standing 1 cm inside to 8 cm beyond it; each
    trips within 5 cm of where it was given up. 0 of 1469 lying limbs."""
    cam, frames, _, _, _ = _cam0_recording()
    temp_K, ignore, T_gc, T_odom_body, T_arm_ee = frames[0]
    model = _model()
    zone = probe_mask(cam, model.T_cam_nozzle("cam0", T_arm_ee), S)
    assert zone is not None

    def lying():
        return _limbs_across_cam0s_bottom_border(cam, temp_K, T_gc)

    def sweep(cases):
        seen: dict[tuple, dict[int, bool]] = {}
        for img, hit, _, _, path, step in cases:
            if not any(
                b.range_m <= S.person_max_distance_m
                and b.mask is not None
                and (b.mask & hit).sum() >= 0.5 * b.area_px
                for b in il.warm_blobs(img, cam, S, ignore, T_gc)
            ):
                continue  # no candidate mostly on the person before either
            pi = il.PersonInterlock(model, S)
            args = (img, cam, ignore, T_odom_body, T_arm_ee, 1000.0, True, il.BurntGround())
            seen.setdefault(path, {})[step] = pi.check("cam0", *args, zone) is not None
        given_up = [(p, st) for p, v in seen.items() for st, ok in v.items() if not ok]
        return sum(len(v) for v in seen.values()), given_up, seen

    n, given_up, seen = sweep(_cam0_bottom_legs(cam, T_gc, temp_K))
    assert n >= 1500
    assert len(given_up) <= 0.01 * n, given_up
    for path, step in given_up:
        assert path[1] >= 150 and path[2] >= 104, path  # at the bottom-right corner
        near = [k for k in range(-5, 6) if k]
        assert any(seen[path].get(step + k) for k in near), (path, step, seen[path])
    n, given_up, _ = sweep(lying())
    assert n >= 1000
    assert given_up == []


def test_the_controller_gives_the_person_interlock_the_flame_zone_while_burning(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The controller passes each view's probe zone; the interlock uses it only while burning."""
    from safety_fakes import sim_config_file

    from flamectl.config import load_config
    from flamectl.hardware.registry import open_robot
    from flamectl.io.events import EventLog
    from flamectl.safety import TorchController

    cfg = load_config(sim_config_file(tmp_path))
    robot = open_robot(cfg, seed=2)  # its igniter lights at the first attempt
    robot.arm.move_joints(np.array([0.04112, 2.5266, -1.205, -0.18197, -0.06919, 0.14916]))
    calls: list[tuple[bool, bool]] = []
    orig = il.PersonInterlock.check

    def spy(self, cam, *args, **kw):  # type: ignore[no-untyped-def]
        c_masks = controller._masks
        calls.append((bool(args[6]), args[8] is not None and args[8] is c_masks.get(cam)))
        return orig(self, cam, *args, **kw)

    monkeypatch.setattr(il.PersonInterlock, "check", spy)
    with TorchController.from_config(robot, cfg, EventLog(None, robot.clock.now)) as controller:
        controller.arm(robot.arm.forward_kinematics())
        controller.ignite()
        for _ in range(5):
            controller.tick()
        controller.shutdown("done")
    assert calls and all(passed for _, passed in calls)
    assert any(burning for burning, _ in calls) and not calls[0][0]


# -- recorded false stop at arming: a weed flamed 87 s before (issue 14, round 7) ------------------
#
# `run-plot --seed 1` (default plot, light) stopped after 4 weeds at w13's arming (the check
# before igniting, which trips on its first frame): "cam1 at about 0.4 m (where it meets the
# ground) (336 px at (26, 7))". The simulator's field at that moment shows what it is: weed w14's
# canopy (4 cm tall), flamed by the first dwell 87-98 s before, still 9-12 K above the soil
# (33-34 °C), 0.03-0.14 m from that dwell's nozzle ground points. Cut by cam1's top border, 24 px
# of it on the border (an ankle there: 12 px) and 17 cm across on the ground, it holds a lying
# limb's 6 cm width, so neither sliver rule of the burn memory gives it up (a rule giving up any
# border-cut blob on the flame's own 0.25 m footprint gave up 263 px lying limbs in the cam0 sweep
# above: not taken). What does: the torch knows which weed it dosed, where the flame footprint was
# centred (the mission's flame ground point, 6.175, -0.202: every pixel of the blob meets the
# ground within 0.10 m of it) and when the gas closed, so how warm that weed can still be.
# The plot's aimed burns before the frame (events.jsonl of /tmp/pp5/1-light: flame_confirmed,
# gas_closed); each confirmation noted the nozzle axis's ground point, then the flame ground point
# (the second of the points noted then, in the recorded `burnt_xy`).
_S1_DOSES = (  # (flame confirmed, gas closed), backend clock, s: w14, w10, w12, w11 (sight, dwell)
    (55.747, 56.782),
    (59.195, 66.782),
    (89.195, 90.230),
    (93.103, 96.667),
    (107.126, 108.161),
    (110.230, 119.310),
    (125.862, 126.897),
    (128.851, 132.414),
)


def _s1_arming():  # type: ignore[no-untyped-def]
    d = np.load(_DATA / "person_false_stop_plot_s1_cam1_arming.npz")
    cam = PinholeCamera(d["K"], d["dist"], 160, 120, name="cam1")
    return cam, d


def _s1_memory(d, doses=_S1_DOSES, shift=(0.0, 0.0), dt: float = 0.0) -> il.BurntGround:  # type: ignore[no-untyped-def]
    """The robot's memory as the controller and the interlock filled it: the recorded burnt
    points, and each aimed burn noted at its confirmation, extended by the frames (8.7 Hz) the
    interlock judged while it burnt; ``shift`` (m) moves the doses, ``dt`` (s) makes them older."""
    bt, bxy = d["burnt_t_s"], d["burnt_xy"]
    notes = [(float(t) - dt, None, g) for t, g in zip(bt, bxy, strict=True)]
    for t0, t1 in doses:
        k = int(np.nonzero(np.abs(bt - t0) < 0.15)[0][1])  # axis point, then the flame's
        notes.append((t0 - dt - 1e-6, bxy[k] + np.asarray(shift), bxy[k]))
        notes += [(float(t) - dt, None, bxy[k - 1]) for t in np.arange(t0 + 0.115, t1, 0.115)]
    memory = il.BurntGround()
    for t, dose_xy, g in sorted(notes, key=lambda n: n[0]):
        if dose_xy is None:
            memory.note(t, g)
        else:
            memory.note_dose(t, dose_xy)
    return memory


def _s1_check(d, img, memory, cam, flame_xy=None):  # type: ignore[no-untyped-def]
    pi = il.PersonInterlock(_model(), S)
    pi.reset()  # the check before arming
    args = (img, cam, d["ignore"][0], d["T_odom_body"][0], d["T_arm_ee"][0], float(d["t_s"][0]))
    return pi.check("cam1", *args, burnt=memory, flame_xy=flame_xy)


def test_recorded_dosed_weed_at_cam1s_top_border_at_arming_is_not_a_person() -> None:
    """Failed before the fix (the memory knew no doses: it tripped, as the plot did)."""
    cam, d = _s1_arming()
    temp_K, ignore, T_gc = d["temp_K"][0], d["ignore"][0], d["T_ground_cam"][0]
    (blob,) = il.warm_blobs(temp_K, cam, S, ignore, T_gc)
    assert blob.mask is not None and blob.area_px == 336
    # what the older rules see: a limb's width across the border, no standing leg
    assert il._border_chord_px(blob.mask) == 24
    assert il._holds_a_lying_part(cam, T_gc, blob.mask)
    assert not il.stands_up_the_verticals(temp_K, cam, T_gc, blob.mask, S)
    assert not il.is_own_heat(cam, T_gc, blob.mask, d["burnt_xy"], temp_K, S)
    memory = _s1_memory(d)
    (w14_dwell,) = [x for x in memory.doses(float(d["t_s"][0])) if abs(x.start_s - 59.195) < 0.01]
    assert abs(w14_dwell.end_s - 66.782) < 0.12  # extended by the burning frames
    g = il._ground_points(cam, T_gc, blob.mask)
    assert g is not None and np.hypot(*(g - w14_dwell.xy).T).max() < il.DOSE_RADIUS_M
    assert _s1_check(d, temp_K, memory, cam) is None
    # ... and the same frame still trips
    assert _s1_check(d, temp_K, _s1_memory(d, doses=()), cam) is not None  # no dose noted
    w14 = _S1_DOSES[:2]
    assert _s1_check(d, temp_K, _s1_memory(d, doses=w14), cam) is None
    # the dose 8 cm elsewhere (the blob fits in a 0.085 m disc: it no longer fits in the dose's)
    for shift in ((0.08, 0.0), (0.0, 0.08), (-0.08, 0.0), (0.0, -0.08)):
        assert _s1_check(d, temp_K, _s1_memory(d, w14, shift), cam) is not None, shift
    # a dose that cannot have left the heat the blob shows: 117 s after the gas closed (still
    # remembered) it is at most 7.1 K above the soil, the blob's warmest pixel 7.8 K
    old = _s1_memory(d, w14, dt=30.0)
    (old_dwell,) = [x for x in old.doses(float(d["t_s"][0])) if x.start_s > 29.0]
    assert old_dwell.max_excess_K(float(d["t_s"][0])) < 7.2
    assert _s1_check(d, temp_K, old, cam) is not None
    assert _s1_check(d, temp_K, _s1_memory(d, w14, dt=20.0), cam) is None  # 107 s: 8.5 K
    # the weed this burn is aimed at (or beside) is judged afresh, without the memory
    assert _s1_check(d, temp_K, memory, cam, flame_xy=np.array([6.05, -0.25])) is not None
    # a dose of this very arming is not an earlier weed's heat
    late = il.BurntGround()
    late.note_dose(float(d["t_s"][0]) + 0.5, w14_dwell.xy)
    assert _s1_check(d, temp_K, late, cam) is not None


def _tripping_on(monkeypatch: pytest.MonkeyPatch):  # type: ignore[no-untyped-def]
    """A judge of painted persons over the recorded s1 frame: whether the interlock, with a
    memory, trips on a candidate overlapping the person's pixels."""
    caught: list[list[np.ndarray]] = []
    orig = il._person_trip

    def spy(cam_name, near):  # type: ignore[no-untyped-def]
        caught.append([b.mask for b in near if b.mask is not None])
        return orig(cam_name, near)

    monkeypatch.setattr(il, "_person_trip", spy)

    def on_person(d, img, hit, memory, cam) -> bool:  # type: ignore[no-untyped-def]
        caught.clear()
        trip = _s1_check(d, img, memory, cam)
        return trip is not None and any((m & hit).any() for m in caught[-1])

    return on_person


def _limbs_across_cam1s_top_border(cam, temp_K, T_gc):  # type: ignore[no-untyped-def]
    """Painted limbs (r 3-8 cm, 1.6 m) lying across cam1's top border, every 8 px along the half
    holding the recorded dosed weed (u 7-45) and every 24 px along the other, at 7 yaws, the inner
    end stepped from 4 cm beyond the border to 8 cm inside: (image, hit, xy, r, key, step)."""
    c = T_gc[:3, 3]
    for r in (0.03, 0.05, 0.08):
        for u in [*range(4, 84, 8), *range(92, 157, 24)]:
            g = _ground_point(cam, T_gc, u, 0)
            away = (g - c[:2]) / np.linalg.norm(g - c[:2])
            for yaw in np.linspace(0, np.pi, 7, endpoint=False):
                w = np.array([np.cos(yaw), np.sin(yaw)])
                for step in range(-4, 10, 2):
                    xy = g - 0.01 * step * away + 0.8 * w
                    img, hit = _paint_lying(temp_K, cam, T_gc, xy, yaw, r)
                    if hit.any() and il._touches_border(hit):
                        yield img, hit, xy, r, (r, u, round(float(yaw), 2)), step


@pytest.mark.slow  # ~36 s + 17 s: the file runs among the first (tests/conftest.py)
@pytest.mark.parametrize("kind", ["standing", "lying"])
def test_persons_across_cam1s_top_border_by_the_dosed_weed_are_still_seen(
    kind: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Standing legs (r 3-10 cm, foot crossing the border in 1 cm steps) and lying limbs (r 3-8 cm)
    across cam1's top border, all along it and over the recorded dosed weed, that tripped without
    the doses trip with them, but for those whose whole in-view part lies on the dosed weed (the
    rule's stated cost). Measured: standing legs 7 of 559 given up (1.3 %: a 3 cm leg 4-6 cm
    beyond the border and a 5 cm leg 1-4 cm inside it, over w14; each trips 1 cm further), lying
    limbs 15 of 803 (1.9 %: each one whose part in view, beside the burner head, lies on w14, or
    one thin limb's end on it), all on w14's dosed 0.12 m; nothing elsewhere on the border."""
    cam, d = _s1_arming()
    temp_K, T_gc = d["temp_K"][0], d["T_ground_cam"][0]
    with_doses, without = _s1_memory(d), _s1_memory(d, doses=())
    cases = (
        (
            (img, hit, xy, r, path, step)
            for img, hit, xy, r, path, step in _top_border_legs(cam, T_gc, temp_K)
        )
        if kind == "standing"
        else _limbs_across_cam1s_top_border(cam, temp_K, T_gc)
    )
    w14 = np.array([6.17541411, -0.20205925])
    on_person = _tripping_on(monkeypatch)
    seen: dict[tuple, dict[int, bool]] = {}
    for img, hit, _xy, _r, path, step in cases:
        if not any(
            b.range_m <= S.person_max_distance_m
            and b.mask is not None
            and (b.mask & hit).sum() >= 0.5 * b.area_px
            for b in il.warm_blobs(img, cam, S, d["ignore"][0], T_gc)
        ):
            continue  # no candidate mostly on the person (what shows of it: only the dosed
            # weed's blob grown by a leg's tip, or nothing warm enough and wide enough)
        if not on_person(d, img, hit, without, cam):
            continue  # not seen without the doses either
        ok = on_person(d, img, hit, with_doses, cam)
        seen.setdefault(path, {})[step] = ok
        if not ok:  # given up: what is in view of it lies on the dosed weed
            shown = hit & (img >= S.person_temp_min_K) & (img <= S.person_temp_max_K)
            g = il._ground_points(cam, T_gc, shown)
            assert g is not None and np.hypot(*(g - w14).T).min() < il.DOSE_RADIUS_M, path
    n = sum(len(v) for v in seen.values())
    given_up = [(p, st) for p, v in seen.items() for st, ok in v.items() if not ok]
    assert n >= (500 if kind == "standing" else 800)
    assert len(given_up) <= 0.025 * n, given_up
    if kind == "standing":  # ... and the same leg a few cm further trips
        for path, step in given_up:
            assert any(seen[path].get(step + k) for k in (-4, -3, -2, -1, 1, 2, 3, 4)), path


def test_the_controller_notes_each_aimed_burn_as_a_dose(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An arming with the mission's flame ground point is a dose once the flame is confirmed,
    lasting while it burns; the interlock gets that point to keep earlier doses off this burn's
    ground. Failed before the fix (no doses were noted)."""
    from safety_fakes import sim_config_file

    from flamectl.config import load_config
    from flamectl.hardware.registry import open_robot
    from flamectl.io.events import EventLog
    from flamectl.safety import TorchController

    cfg = load_config(sim_config_file(tmp_path))
    robot = open_robot(cfg, seed=2)  # its igniter lights at the first attempt
    robot.arm.move_joints(np.array([0.04112, 2.5266, -1.205, -0.18197, -0.06919, 0.14916]))
    passed: list[object] = []
    orig = il.PersonInterlock.check

    def spy(self, cam, *args, **kw):  # type: ignore[no-untyped-def]
        passed.append(kw.get("flame_xy", args[9] if len(args) > 9 else None))
        return orig(self, cam, *args, **kw)

    monkeypatch.setattr(il.PersonInterlock, "check", spy)
    memory = il.burnt_ground_of(robot)
    with TorchController.from_config(robot, cfg, EventLog(None, robot.clock.now)) as controller:
        T = robot.arm.forward_kinematics()
        axis = controller._person.nozzle_ground_point(robot.base.T_odom_body(), T)
        assert axis is not None
        aim = axis + np.array([0.05, 0.0])
        controller.arm(T, aim)
        assert memory.doses(robot.clock.now()) == []  # not before the flame is confirmed
        controller.ignite()
        for _ in range(8):
            controller.tick()
        controller.shutdown("done")
    (dose,) = memory.doses(robot.clock.now())
    assert np.allclose(dose.xy, aim) and dose.end_s > dose.start_s + 0.3
    assert passed and all(p is not None and np.allclose(p, aim) for p in passed)
