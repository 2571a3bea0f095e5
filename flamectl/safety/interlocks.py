"""Torch interlocks: conditions that must hold before arming and all the time the gas is open.

Each check returns ``None`` when satisfied or a :class:`Trip` naming the interlock and why:

- ``estop`` / ``estop_keepalive`` / ``lease`` / ``base_moving``: from :class:`BaseHealth`;
- ``arm_pose``: the measured flange pose (forward kinematics of the measured joints) within
  ``arm_position_tol_m`` / ``arm_rotation_tol_deg`` of the commanded one;
- ``nozzle_horizon``: the nozzle axis (+Z of {H}) at least ``nozzle_min_below_horizon_deg`` below
  the horizon (gravity from the base's full 3-D pose ``T_odom_body``);
- ``keep_out``: the flame cone (nozzle axis, half-angle ``keep_out_cone_half_angle_deg``, reach
  ``keep_out_reach_m``) clear of every keep-out capsule of the kinematic model: the configured body,
  legs and gas tank, the thermal/RGB-D cameras and the arm base (positions from the calibration);
- ``person``: no person-sized warm blob (``person_temp_min_K``..``person_temp_max_K``) in a view
  within ``person_max_distance_m``; a blob's range is estimated from its size in pixels assuming it
  shows at least ``person_area_m2`` of a person. The warm fringe of hotter objects (the flame's
  halo, burnt ground) is cut away (``person_hot_margin_px``, then an opening of
  ``person_min_width_px``), so a person next to the flame in the image is still seen; blobs less
  than ``person_min_contrast_K`` warmer (on average) than the background are sun-warmed ground, and
  blobs without a sharp outline (``person_edge_K``: the step from the blob's rim to just outside it)
  are warm gas — the flame's plume — or ground gradients, not a solid body.
  (A thermal camera cannot see a person against ground as warm as the person: on such days the
  person interlock is blind, which the operator must know.)

Everything here is pure (no device I/O): :class:`RobotModel` is built from the calibrated extrinsics.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from flamectl.config.schema import SafetyConfig
from flamectl.errors import SafetyError
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import invert, rotation_angle_deg, translation_error_m
from flamectl.hardware.interfaces import BaseHealth

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Trip:
    """A failed interlock or supervision condition: ``name`` (machine-readable) and ``detail``."""

    name: str
    detail: str

    def __str__(self) -> str:
        return f"{self.name}: {self.detail}"


# --------------------------------------------------------------------------------------------
# kinematic model


@dataclass(frozen=True)
class Capsule:
    """A keep-out capsule in the body frame: segment ``a``–``b`` (metres) swept by ``radius``."""

    name: str
    a: Array
    b: Array
    radius: float


class RobotModel:
    """The believed geometry: arm mount, nozzle on the flange, camera mounts, keep-out zones.

    ``extrinsics`` is :attr:`Robot.extrinsics` (``T_body_arm``, ``T_ee_nozzle``, ``T_body_<cam>`` or
    ``T_ee_<cam>``); ``intrinsics`` maps camera names to their :class:`PinholeCamera`.
    """

    def __init__(
        self,
        extrinsics: dict[str, Array],
        intrinsics: dict[str, PinholeCamera],
        safety: SafetyConfig,
    ) -> None:
        for key in ("T_body_arm", "T_ee_nozzle"):
            if key not in extrinsics:
                msg = f"the robot model needs the calibrated {key} (missing from the extrinsics)"
                raise SafetyError(msg)
        self.T_body_arm = np.asarray(extrinsics["T_body_arm"], dtype=np.float64)
        self.T_ee_nozzle = np.asarray(extrinsics["T_ee_nozzle"], dtype=np.float64)
        self.intrinsics = dict(intrinsics)
        self.safety = safety
        self.camera_mounts: dict[str, tuple[str, Array]] = {}
        for key, T in extrinsics.items():
            for frame in ("body", "ee"):
                prefix = f"T_{frame}_"
                name = key[len(prefix) :]
                if key.startswith(prefix) and name not in ("arm", "nozzle"):
                    self.camera_mounts[name] = (frame, np.asarray(T, dtype=np.float64))
        for name in self.intrinsics:
            if name not in self.camera_mounts:
                msg = f"the robot model needs the calibrated mount of camera {name!r}"
                raise SafetyError(msg)

    def T_body_ee(self, T_arm_ee: Array) -> Array:
        return self.T_body_arm @ np.asarray(T_arm_ee, dtype=np.float64)

    def T_body_nozzle(self, T_arm_ee: Array) -> Array:
        return self.T_body_ee(T_arm_ee) @ self.T_ee_nozzle

    def T_cam_nozzle(self, cam: str, T_arm_ee: Array) -> Array:
        """That camera's pose relative to the nozzle (maps {H} points into the camera frame)."""
        frame, T_mount_cam = self.camera_mounts[cam]
        T_mount_nozzle = self.T_body_nozzle(T_arm_ee) if frame == "body" else self.T_ee_nozzle
        return invert(T_mount_cam) @ T_mount_nozzle

    def keep_out(self, T_arm_ee: Array) -> list[Capsule]:
        """Every keep-out capsule in the body frame, for the flange at ``T_arm_ee``."""
        T_body_ee = self.T_body_ee(T_arm_ee)
        frames = {"body": np.eye(4), "ee": T_body_ee}
        out: list[Capsule] = []
        for z in self.safety.keep_out:
            T = frames[z.frame]
            a = T[:3, :3] @ np.asarray(z.a_m, dtype=np.float64) + T[:3, 3]
            b_local = z.b_m if z.b_m is not None else z.a_m
            b = T[:3, :3] @ np.asarray(b_local, dtype=np.float64) + T[:3, 3]
            out.append(Capsule(z.name, a, b, z.radius_m))
        r_cam = self.safety.camera_keep_out_radius_m
        if r_cam > 0:
            for name, (frame, T_mount_cam) in self.camera_mounts.items():
                p = (frames[frame] @ T_mount_cam)[:3, 3]
                out.append(Capsule(f"camera_{name}", p, p, r_cam))
        r_arm = self.safety.arm_base_keep_out_radius_m
        if r_arm > 0:
            p = self.T_body_arm[:3, 3]
            out.append(Capsule("arm_base", p, p, r_arm))
        return out


# --------------------------------------------------------------------------------------------
# base and arm


def check_base(health: BaseHealth, safety: SafetyConfig) -> Trip | None:
    """E-stop, its keep-alive, the lease and a stationary base."""
    if health.estop_engaged:
        return Trip("estop", "the E-stop is engaged")
    age = float(health.estop_keepalive_age_s)
    if not np.isfinite(age) or age > safety.estop_keepalive_max_age_s:
        return Trip(
            "estop_keepalive",
            f"E-stop keep-alive is {age:.2f} s old (limit {safety.estop_keepalive_max_age_s:g} s)",
        )
    if not health.lease_ok:
        return Trip("lease", "the robot lease was lost")
    if health.moving:
        return Trip("base_moving", "the base is not stationary")
    return None


def check_arm_pose(T_measured: Array, T_commanded: Array, safety: SafetyConfig) -> Trip | None:
    """The flange is at its commanded pose within tolerance."""
    M = np.asarray(T_measured, dtype=np.float64)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        return Trip("arm_pose", "the arm reported no valid pose")
    dp, dr = translation_error_m(M, T_commanded), rotation_angle_deg(M, T_commanded)
    if not (dp <= safety.arm_position_tol_m and dr <= safety.arm_rotation_tol_deg):
        return Trip(
            "arm_pose",
            f"flange {dp * 100:.1f} cm / {dr:.1f}° from its commanded pose "
            f"(tolerance {safety.arm_position_tol_m * 100:g} cm / {safety.arm_rotation_tol_deg:g}°)",
        )
    return None


# --------------------------------------------------------------------------------------------
# nozzle direction and keep-out cone


def check_nozzle_horizon(
    T_odom_body: Array, T_body_nozzle: Array, safety: SafetyConfig
) -> Trip | None:
    """The nozzle axis points at least ``nozzle_min_below_horizon_deg`` below the horizon."""
    axis = np.asarray(T_odom_body, dtype=np.float64)[:3, :3] @ np.asarray(T_body_nozzle)[:3, 2]
    n = float(np.linalg.norm(axis))
    if not np.isfinite(n) or n < 1e-9:
        return Trip("nozzle_horizon", "the nozzle direction is undefined")
    below_deg = float(np.degrees(np.arcsin(np.clip(-axis[2] / n, -1.0, 1.0))))
    if below_deg < safety.nozzle_min_below_horizon_deg:
        return Trip(
            "nozzle_horizon",
            f"the nozzle points {below_deg:.1f}° below the horizon "
            f"(needs >= {safety.nozzle_min_below_horizon_deg:g}°)",
        )
    return None


def cone_hits_capsule(
    origin: Array, axis: Array, half_angle_rad: float, reach_m: float, cap: Capsule
) -> bool:
    """True if the cone (apex ``origin``, unit ``axis``) up to ``reach_m`` touches the capsule.

    The capsule is covered by balls along its segment (spacing <= radius / 4, each inflated by half
    the spacing, so the union contains the capsule); a ball of radius r at distance d is hit when the
    angle between the axis and the ball centre is within ``half_angle + asin(r / d)``, or the apex
    is inside the ball.
    """
    seg = cap.b - cap.a
    length = float(np.linalg.norm(seg))
    n = max(1, int(np.ceil(length / max(0.25 * cap.radius, 1e-3))))
    spacing = length / n
    r = cap.radius + spacing / 2
    for i in range(n + 1):
        c = cap.a + seg * (i / n)
        v = c - origin
        d = float(np.linalg.norm(v))
        if d <= r:
            return True
        if d - r > reach_m:
            continue
        ang = float(np.arccos(np.clip(float(v @ axis) / d, -1.0, 1.0)))
        if ang <= half_angle_rad + float(np.arcsin(min(1.0, r / d))):
            return True
    return False


def check_keep_out(model: RobotModel, T_arm_ee: Array, safety: SafetyConfig) -> Trip | None:
    """The nozzle's flame cone is clear of the robot's own body, cameras and gas tank."""
    T = model.T_body_nozzle(T_arm_ee)
    origin, axis = T[:3, 3], T[:3, 2] / np.linalg.norm(T[:3, 2])
    half = np.radians(safety.keep_out_cone_half_angle_deg)
    hits = [
        c.name
        for c in model.keep_out(T_arm_ee)
        if cone_hits_capsule(origin, axis, half, safety.keep_out_reach_m, c)
    ]
    if hits:
        return Trip("keep_out", f"the nozzle axis points at the robot's own {', '.join(hits)}")
    return None


# --------------------------------------------------------------------------------------------
# person detection


@dataclass(frozen=True)
class WarmBlob:
    """A warm blob: pixel area, centroid (u, v), estimated range (metres), mean and background (K)."""

    area_px: int
    centroid: tuple[float, float]
    range_m: float
    mean_K: float = 0.0
    background_K: float = 0.0


def _edge_step(img: NDArray[np.float32], blob: NDArray[np.bool_], hot: NDArray[np.bool_]) -> float:
    """How sharply a blob stands out: its inner rim's median minus the lower quartile of the
    ring just outside it (hot pixels left out). A solid body has a sharp outline; warm gas and
    sun-warmed ground fade out smoothly."""
    k = np.ones((3, 3), np.uint8)
    b8 = blob.astype(np.uint8)
    rim = blob & ~cv2.erode(b8, k).astype(bool)
    outer = cv2.dilate(b8, k, iterations=3).astype(bool) & ~cv2.dilate(b8, k).astype(bool) & ~hot
    if not rim.any() or not outer.any():
        return 0.0
    return float(np.median(img[rim]) - np.percentile(img[outer], 25))


def warm_blobs(
    temp_K: NDArray[np.floating],
    camera: PinholeCamera,
    safety: SafetyConfig,
    ignore: NDArray[np.bool_] | None = None,
) -> list[WarmBlob]:
    """Solid person-temperature blobs standing out of the background (see the module docstring).

    Steps: the band ``person_temp_min_K``..``person_temp_max_K``, minus ``ignore`` (the robot's own
    burner head) and minus a ``person_hot_margin_px`` strip around anything hotter than the band
    (the flame's warm fringe); a morphological opening removes what is thinner than
    ``person_min_width_px`` (what is left of fringes, noise); blobs of at least
    ``person_min_blob_px`` whose mean is ``person_min_contrast_K`` above the background (the median
    of the pixels cooler than the band) remain.
    """
    img = np.asarray(temp_K, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        warm = (img >= safety.person_temp_min_K) & (img <= safety.person_temp_max_K)
        hot = (img > safety.person_temp_max_K) | ~np.isfinite(img)
        cool = img < safety.person_temp_min_K
    if ignore is not None and ignore.shape == warm.shape:
        warm &= ~ignore
    m = safety.person_hot_margin_px
    if m > 0 and hot.any():
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * m + 1, 2 * m + 1))
        warm &= ~cv2.dilate(hot.astype(np.uint8), k).astype(bool)
    w = safety.person_min_width_px
    u8 = warm.astype(np.uint8)
    if w > 1:
        u8 = cv2.morphologyEx(
            u8, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (w, w))
        )
    if not u8.any():
        return []
    n, labels, stats, cents = cv2.connectedComponentsWithStats(u8, connectivity=8)
    if cool.sum() >= 0.05 * img.size:
        background = float(np.median(img[cool]))
    else:
        background = float(
            safety.person_temp_min_K
        )  # hardly any background: assume the band's edge
    f = float(np.sqrt(camera.fx * camera.fy))
    out: list[WarmBlob] = []
    for i in range(1, n):
        area = int(stats[i, cv2.CC_STAT_AREA])
        if area < safety.person_min_blob_px:
            continue
        blob = labels == i
        mean = float(img[blob].mean())
        if mean - background < safety.person_min_contrast_K:
            continue  # sun-warmed ground, not a warm body standing out of it
        if safety.person_edge_K > 0 and _edge_step(img, blob, hot) < safety.person_edge_K:
            continue  # no sharp outline: warm gas (the flame's plume) or a ground gradient
        # a blob showing area A m² at range d covers ≈ A f² / d² pixels
        rng = f * float(np.sqrt(safety.person_area_m2 / area))
        out.append(WarmBlob(area, (float(cents[i, 0]), float(cents[i, 1])), rng, mean, background))
    return out


def check_person(
    cam: str,
    temp_K: NDArray[np.floating],
    camera: PinholeCamera,
    safety: SafetyConfig,
    ignore: NDArray[np.bool_] | None = None,
) -> Trip | None:
    """No person-sized warm blob within ``person_max_distance_m`` in this view."""
    if not safety.person_check:
        return None
    blobs = warm_blobs(temp_K, camera, safety, ignore)
    near = [b for b in blobs if b.range_m <= safety.person_max_distance_m]
    if near:
        b = min(near, key=lambda x: x.range_m)
        return Trip(
            "person",
            f"a person-sized warm object in {cam} at about {b.range_m:.1f} m "
            f"({b.area_px} px at ({b.centroid[0]:.0f}, {b.centroid[1]:.0f}))",
        )
    return None
