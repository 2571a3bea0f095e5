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
- ``person``: no warm blob that could be a standing person (``person_temp_min_K``..
  ``person_temp_max_K``, 28-38 °C apparent) in a view within ``person_max_distance_m``. The warm
  fringe of hotter objects (the flame's halo, burnt ground) is cut away (``person_hot_margin_px``,
  then an opening of ``person_min_width_px``), so a person next to the flame in the image is still
  seen; blobs less than ``person_min_contrast_K`` warmer (on average) than the background are
  sun-warmed ground; blobs without a sharp outline (``person_edge_K``: the step from the blob's rim
  to just outside it) are warm gas — the flame's plume — or ground gradients; and a blob bordering
  the hot zone that cools with distance from it is what is left of a hot object's fringe (burnt
  ground after a burn), while a person beside the flame is about as warm throughout and stays.
  With the camera's pose over the ground (:class:`PersonInterlock`, or ``T_ground_cam``), a blob is
  projected onto the ground: its range is where it meets the ground (where a person's feet are),
  and a blob seen whole that rises less than :data:`PERSON_MIN_HEIGHT_M` from there and covers
  less than :data:`PERSON_MIN_EXTENT_M` is a warm patch of ground, not a person standing,
  crouching or lying there; :class:`PersonInterlock` also wants the outline to
  persist over consecutive frames, and remembers where its flame met the ground: a low sliver cut
  by the image border, narrower there than an ankle and lying wholly on ground burnt within
  :data:`OWN_HEAT_MEMORY_S`, is the torch's own heat (:func:`is_own_heat`; in a bottom corner,
  where the verticals leave along the side border, a longer one whose verticals all run into cool
  ground and that holds no lying limb's width). While the flame burns, a blob wholly in a view's
  flame probe zone that warms towards the nozzle axis is the flame's own thin edge
  (:func:`is_flame_edge`). A low blob lying wholly on a weed an earlier aimed burn dosed, no
  warmer than that dose can have left, is that weed cooling (:func:`is_dosed_heat`). Without the
  pose the
  range comes from the blob's size
  (assuming it shows ``person_area_m2`` of a person). In doubt — a blob that could be a person —
  it trips. (A thermal camera cannot see a person against ground as warm as the person: on such
  days the person interlock is blind, which the operator must know.)

Everything here is pure (no device I/O): :class:`RobotModel` is built from the calibrated extrinsics.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field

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

FRINGE_MIN_CONTACT = 0.2
"""A blob whose outline borders the hot zone along at least this fraction may be a hot fringe."""
FRINGE_MAX_CORR = -0.5
"""...and is one when its temperature falls with distance from the hot zone at least this
strongly (Pearson r of temperature against distance from the hot zone)."""
PERSON_MIN_HEIGHT_M = 0.8
"""With the camera pose known, a blob seen whole (off the image border) that rises less than this
from the ground at its foot point, and ..."""
PERSON_MIN_EXTENT_M = 0.5
"""... covers less than this on the ground (its longest extent) is a warm patch on the ground: not
a person standing, crouching or lying there."""
PERSON_MIN_STANDOFF_M = 0.3
"""A standing person's feet are at least this far (horizontally) from a camera on the robot; a blob
reaching the ground closer than that (under a downward-looking camera) is not ranged by the
ground: its size decides, as without a pose."""
CAMERA_HEIGHT_RANGE_M = (0.2, 2.5)
"""The ground pose is trusted only with the camera this high above it (otherwise the base pose or
the ground plane is wrong, and the blob's size decides, as without a pose)."""
OWN_HEAT_RADIUS_M = 0.3
"""Ground within this of where the nozzle axis met the ground during a burn is heated by the torch
itself: the flame's footprint on the weed and the burnt ring around it, pushed by the wind (the
nozzle is 0.35-0.45 m above the ground; its flame spreads over about its own height)."""
OWN_HEAT_MEMORY_S = 120.0
"""...and stays warm enough to enter the person band for this long after the burn (flamed plants
and soil cool over minutes: the simulator's field cools with a 45 s time constant, so a spot
heated 60 K above the ground around it is still 4 K warmer after two minutes)."""
PERSON_MIN_PART_M = 0.06
"""The narrowest part of a person that crosses an image border warm and whole: an ankle or a
wrist. A blob narrower than that where it crosses is at most the tip of something poking in."""
FLAME_EDGE_MIN_RISE_K = 1.0
"""The flame's edge warms towards the nozzle axis by at least this across a blob's interior
(10th to 90th percentile): 20 times a Lepton's NETD (< 50 mK); a body's interior, as warm
throughout, shows no ordered rise that large."""
DOSE_RADIUS_M = 0.12
"""A dose (an aimed burn on a weed) heats the ground within this of its footprint centre (the
mission's flame ground point): the canopy of the largest plot weed (0.09 m radius,
``hardware/sim/plot_field.py``) and a ring of soil heated around it (issue 14: w14's 0.061 m
canopy, seen 87 s after its dwell, was warm out to 0.10 m from the footprint centre)."""
DOSE_MAX_EXCESS_K = 95.0
"""A dosed surface is at most this much warmer than the soil around it when the gas closes:
leaves and soil surface cap out as their moisture boils off (the simulator's
``Field.heat_cap_K``, ``hardware/sim/field.py``)."""
DOSE_COOL_TAU_S = 45.0
"""... and that excess decays exponentially with this time constant (the simulator's
``Field.cool_tau_s``, ``hardware/sim/field.py``). On the robot it must be measured: real
flamed leaves (a fraction of a millimetre thick) cool in seconds, soil in minutes, and a decay
slower than the real one lets a dose explain a warmer blob than the dosed weed can still be."""
PERSIST_DILATE_PX = 4
"""A candidate persists when it overlaps the previous frame's candidates grown by this much (a
walking person moves a few pixels between frames; a flicker of the plume does not come back)."""


@dataclass(frozen=True)
class WarmBlob:
    """A warm blob: pixel area, centroid (u, v), estimated range (metres), mean and background (K).

    ``range_from`` says how the range was found: ``"ground"`` — horizontal distance from the
    camera to the blob's nearest ground point, where a standing person's feet are (camera pose
    known); ``"size"`` — from its pixel area, assuming it shows ``person_area_m2``."""

    area_px: int
    centroid: tuple[float, float]
    range_m: float
    mean_K: float = 0.0
    background_K: float = 0.0
    range_from: str = "size"
    mask: NDArray[np.bool_] | None = field(default=None, compare=False, repr=False)


def _edge_step(
    img: NDArray[np.float32], blob: NDArray[np.bool_], unseen: NDArray[np.bool_]
) -> float:
    """How sharply a blob stands out: the median of its inner rim where it faces the ground
    around it, minus the lower quartile of the ring just outside it there. ``unseen`` (the hot
    zone with its margin, the robot's own pixels) is left out of the ring, and so is the rim
    facing it: a band bordering the hot zone is warmest on that side, and its step there is to
    nothing measured (which made a smooth fringe look sharp: the run-plot false stops). A solid
    body has a sharp outline; warm gas and sun-warmed ground fade out smoothly."""
    k = np.ones((3, 3), np.uint8)
    b8 = blob.astype(np.uint8)
    rim = blob & ~cv2.erode(b8, k).astype(bool)
    outer = cv2.dilate(b8, k, iterations=3).astype(bool) & ~cv2.dilate(b8, k).astype(bool)
    outer &= ~unseen
    rim &= cv2.dilate(outer.astype(np.uint8), k, iterations=3).astype(bool)
    if not rim.any() or not outer.any():
        return float("inf")  # no outline facing the ground: nothing says it is not a body
    return float(np.median(img[rim]) - np.percentile(img[outer], 25))


def is_hot_fringe(
    img: NDArray[np.float32],
    blob: NDArray[np.bool_],
    hot_zone: NDArray[np.bool_],
    dist_from_hot_px: NDArray[np.float32],
    band: NDArray[np.bool_] | None = None,
) -> bool:
    """Whether a blob is the warm band around something hotter (burnt ground, the flame's halo).

    Such a band borders the hot zone along much of its outline (>= :data:`FRINGE_MIN_CONTACT`)
    and cools with distance from it (r <= :data:`FRINGE_MAX_CORR`). A person next to the flame
    borders it too but is about as warm throughout, so r stays near 0 and the person stays.

    ``band`` is the blob's warm region as found in the temperature band, before the opening: the
    contact is measured on its outline, because the opening cuts away the thin parts of a fringe,
    which are the ones hugging the hot zone (a fringe cut by the image border was left with too
    little contact to be recognised: issue 16). The cooling is judged on the blob itself."""
    region = blob if band is None else (band | blob)
    grown = cv2.dilate(region.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=2)
    ring = grown.astype(bool) & ~region
    if not ring.any() or float(np.mean(hot_zone[ring])) < FRINGE_MIN_CONTACT:
        return False
    t = img[blob].astype(np.float64)
    d = dist_from_hot_px[blob].astype(np.float64)
    if np.ptp(t) <= 0 or np.ptp(d) <= 0:
        return False
    return float(np.corrcoef(d, t)[0, 1]) <= FRINGE_MAX_CORR


@dataclass(frozen=True)
class GroundFit:
    """A blob against the ground plane: ``foot_range_m`` (horizontal distance from the camera to
    its nearest ground point, inf if no pixel looks below the horizon), ``rise_m`` (how high it
    reaches, as a vertical object standing there) and ``extent_m`` (the diagonal of its ground
    points' bounding box: its size if it lies on the ground)."""

    foot_range_m: float
    rise_m: float
    extent_m: float


def ground_fit(camera: PinholeCamera, T_ground_cam: Array, blob: NDArray[np.bool_]) -> GroundFit:
    """Project a blob onto the ground (z = 0 of the frame ``T_ground_cam`` maps the camera into,
    z up): the foot point is the nearest ground point of its pixels; every pixel's ray is then
    met at that horizontal distance, and the highest such point is how far the blob rises."""
    T = np.asarray(T_ground_cam, dtype=np.float64)
    d = camera.pixel_rays[blob] @ T[:3, :3].T  # unit rays, ground frame
    c = T[:3, 3]
    horiz = np.hypot(d[:, 0], d[:, 1])
    below = d[:, 2] < -1e-9
    if not below.any():
        return GroundFit(float("inf"), float("inf"), float("inf"))
    reach = -c[2] / d[below, 2]  # ray length to the ground
    foot = float(np.min(reach * horiz[below]))
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(horiz > 1e-9, c[2] + foot * d[:, 2] / horiz, np.inf)
    if not below.all():
        return GroundFit(foot, float("inf"), float("inf"))
    g = c[:2] + reach[:, None] * d[below, :2]
    extent = float(np.hypot(*(g.max(axis=0) - g.min(axis=0))))
    return GroundFit(foot, float(np.max(z)), extent)


def _trusted_ground(T_ground_cam: Array) -> bool:
    lo, hi = CAMERA_HEIGHT_RANGE_M
    return bool(lo <= float(np.asarray(T_ground_cam)[2, 3]) <= hi)


def _touches_border(blob: NDArray[np.bool_]) -> bool:
    return bool(blob[0].any() or blob[-1].any() or blob[:, 0].any() or blob[:, -1].any())


def warm_blobs(
    temp_K: NDArray[np.floating],
    camera: PinholeCamera,
    safety: SafetyConfig,
    ignore: NDArray[np.bool_] | None = None,
    T_ground_cam: Array | None = None,
) -> list[WarmBlob]:
    """Warm blobs that could be a person (see the module docstring).

    Steps: the band ``person_temp_min_K``..``person_temp_max_K``, minus ``ignore`` (the robot's own
    burner head) and minus a ``person_hot_margin_px`` strip around anything hotter than the band
    (the flame's warm fringe); a morphological opening removes what is thinner than
    ``person_min_width_px`` (what is left of fringes, noise); blobs of at least
    ``person_min_blob_px`` whose mean is ``person_min_contrast_K`` above the background (the median
    of the pixels cooler than the band), with a sharp outline, and which are not the cooling band
    around a hotter zone (:func:`is_hot_fringe`) remain. With the camera pose (``T_ground_cam``:
    the camera in a frame whose z = 0 plane is the ground, z up) a blob's range is where it stands
    on the ground, and a blob seen whole that rises less than :data:`PERSON_MIN_HEIGHT_M` and
    covers less than :data:`PERSON_MIN_EXTENT_M` of ground is a warm patch (a person lying down
    still counts); without it the range comes from the blob's size.
    """
    img = np.asarray(temp_K, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        warm = (img >= safety.person_temp_min_K) & (img <= safety.person_temp_max_K)
        hot = (img > safety.person_temp_max_K) | ~np.isfinite(img)
        cool = img < safety.person_temp_min_K
    ignored = np.zeros(warm.shape, bool)
    if ignore is not None and ignore.shape == warm.shape:
        ignored = np.asarray(ignore, dtype=bool)
        warm &= ~ignore
    m = safety.person_hot_margin_px
    hot_zone = hot
    if m > 0 and hot.any():
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * m + 1, 2 * m + 1))
        hot_zone = cv2.dilate(hot.astype(np.uint8), k).astype(bool)
        warm &= ~hot_zone
    w = safety.person_min_width_px
    u8 = warm.astype(np.uint8)
    if w > 1:
        u8 = cv2.morphologyEx(
            u8, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (w, w))
        )
    if not u8.any():
        return []
    n, labels, stats, cents = cv2.connectedComponentsWithStats(u8, connectivity=8)
    band_labels: NDArray[np.int32] | None = None  # the band before the opening, for the fringes
    if cool.sum() >= 0.05 * img.size:
        background = float(np.median(img[cool]))
    else:
        background = float(
            safety.person_temp_min_K
        )  # hardly any background: assume the band's edge
    dist_from_hot: NDArray[np.float32] | None = None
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
        unseen = hot_zone | ignored
        if safety.person_edge_K > 0 and _edge_step(img, blob, unseen) < safety.person_edge_K:
            continue  # no sharp outline: warm gas (the flame's plume) or a ground gradient
        if hot.any():
            if dist_from_hot is None:
                dist_from_hot = cv2.distanceTransform((~hot).astype(np.uint8), cv2.DIST_L2, 5)
            if band_labels is None:
                cc = cv2.connectedComponents(warm.astype(np.uint8), connectivity=8)[1]
                band_labels = np.asarray(cc, dtype=np.int32)
            bl = band_labels
            band = np.isin(bl, np.unique(bl[blob & warm])) & warm
            if is_hot_fringe(img, blob, hot_zone, dist_from_hot, band):
                continue  # the cooling band around burnt ground or the flame, not a body
        # a blob showing area A m² at range d covers ≈ A f² / d² pixels
        rng = f * float(np.sqrt(safety.person_area_m2 / area))
        source = "size"
        if T_ground_cam is not None and _trusted_ground(T_ground_cam):
            fit = ground_fit(camera, T_ground_cam, blob)
            if np.isfinite(fit.foot_range_m):
                flat = fit.rise_m < PERSON_MIN_HEIGHT_M and fit.extent_m < PERSON_MIN_EXTENT_M
                if flat and not _touches_border(blob):
                    continue  # seen whole, low and small on the ground: no person
                if fit.foot_range_m >= PERSON_MIN_STANDOFF_M:
                    rng, source = fit.foot_range_m, "ground"
        c = (float(cents[i, 0]), float(cents[i, 1]))
        out.append(WarmBlob(area, c, rng, mean, background, source, blob))
    return out


def _person_trip(cam: str, near: list[WarmBlob]) -> Trip:
    b = min(near, key=lambda x: x.range_m)
    how = "" if b.range_from == "size" else " (where it meets the ground)"
    return Trip(
        "person",
        f"a person-sized warm object in {cam} at about {b.range_m:.1f} m{how} "
        f"({b.area_px} px at ({b.centroid[0]:.0f}, {b.centroid[1]:.0f}))",
    )


def check_person(
    cam: str,
    temp_K: NDArray[np.floating],
    camera: PinholeCamera,
    safety: SafetyConfig,
    ignore: NDArray[np.bool_] | None = None,
    T_ground_cam: Array | None = None,
) -> Trip | None:
    """No person-sized warm blob within ``person_max_distance_m`` in this view (one frame)."""
    if not safety.person_check:
        return None
    blobs = warm_blobs(temp_K, camera, safety, ignore, T_ground_cam)
    near = [b for b in blobs if b.range_m <= safety.person_max_distance_m]
    return _person_trip(cam, near) if near else None


def _ground_points(
    camera: PinholeCamera, T_ground_cam: Array, blob: NDArray[np.bool_]
) -> Array | None:
    """Where the blob's pixels meet the ground (ground frame xy, metres); None if any of them
    looks above the horizon."""
    T = np.asarray(T_ground_cam, dtype=np.float64)
    d = camera.pixel_rays[blob] @ T[:3, :3].T
    if not np.all(d[:, 2] < -1e-9):
        return None
    c = T[:3, 3]
    out: Array = c[:2] + (-c[2] / d[:, 2])[:, None] * d[:, :2]
    return out


def _up_the_verticals(
    camera: PinholeCamera, T_ground_cam: Array, blob: NDArray[np.bool_]
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]] | None:
    """The pixels above each blob pixel along the image of the vertical through it, up to the
    image border: (rows, cols, which walk). Verticals meet in the image of the nadir (the camera
    looks down: it lies below the image centre); up a vertical is away from it. None if the
    camera does not look below the horizon."""
    R = np.asarray(T_ground_cam, dtype=np.float64)[:3, :3]
    down = R.T @ np.array([0.0, 0.0, -1.0])  # the nadir in camera coordinates
    if down[2] <= 1e-6:
        return None
    vp = np.array(
        [camera.fx * down[0] / down[2] + camera.cx, camera.fy * down[1] / down[2] + camera.cy]
    )
    vs, us = np.nonzero(blob)
    p = np.column_stack([us, vs]).astype(np.float64)
    step = p - vp
    step /= np.maximum(np.linalg.norm(step, axis=1, keepdims=True), 1e-9)
    h, w = blob.shape
    s = np.arange(1, h + w, dtype=np.float64)
    q = p[:, None, :] + s[None, :, None] * step[:, None, :]  # (pixels, steps, uv)
    col, row = np.rint(q[..., 0]).astype(np.intp), np.rint(q[..., 1]).astype(np.intp)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    walk = np.broadcast_to(np.arange(len(p))[:, None], inside.shape)
    return row[inside], col[inside], walk[inside]


def stands_up_the_verticals(
    img: NDArray[np.float32],
    camera: PinholeCamera,
    T_ground_cam: Array,
    blob: NDArray[np.bool_],
    safety: SafetyConfig,
) -> bool:
    """Whether the blob could be the part in view of something standing. A leg is warm all the
    way up the verticals from its pixels to the image border (a 1.75 m person close to a camera
    0.5 m up leaves the view before their top), so its part in view reaches up its verticals to
    the border: from most of its pixels they leave the view within it, and any that leaves it
    inside the view runs on over warm ground. A blob is not standing when, from most of its
    pixels, the vertical leaves it inside the view, and every one that does runs into ground
    cooler than a person before the border (in cam0's bottom corners the verticals leave through
    the side border, nearly along it, and a leg's edge there is a narrow strip along the border
    reaching up to where its verticals leave; the recorded sliver stops 16 px short of that)."""
    up = _up_the_verticals(camera, T_ground_cam, blob)
    if up is None:
        return True
    rows, cols, walk = up
    n = int(blob.sum())
    outside = ~blob[rows, cols]
    with np.errstate(invalid="ignore"):
        cool = img[rows, cols] < safety.person_temp_min_K  # NaN or hotter: not cool
    leaves = np.zeros(n, bool)
    meets_cool = np.zeros(n, bool)
    np.logical_or.at(leaves, walk[outside], True)
    np.logical_or.at(meets_cool, walk[outside], cool[outside])
    if not leaves.sum() > 0.5 * n:
        return True
    return bool(np.any(leaves & ~meets_cool))


def _verticals_leave_through_the_top(
    camera: PinholeCamera, T_ground_cam: Array, blob: NDArray[np.bool_]
) -> bool:
    """Whether most of the blob's verticals leave the view through its top border (there a leg
    crossing the border shows its whole width, across the verticals)."""
    up = _up_the_verticals(camera, T_ground_cam, blob)
    if up is None:
        return False
    rows, _, walk = up
    if len(walk) == 0:
        return bool(blob[0].any())
    start_rows, _ = np.nonzero(blob)
    last_row = start_rows.copy()  # a walk that leaves at once starts on the border
    ends = np.r_[np.nonzero(np.diff(walk))[0], len(walk) - 1]  # walks come in order
    last_row[walk[ends]] = rows[ends]
    return bool(np.mean(last_row <= 0) > 0.5)


def _holds_a_lying_part(
    camera: PinholeCamera, T_ground_cam: Array, blob: NDArray[np.bool_]
) -> bool:
    """Whether the blob's part in view is wide enough on the ground for a limb lying there: it
    holds a disc of :data:`PERSON_MIN_PART_M` on the ground (an ellipse in the image, narrowed
    vertically by the view's slant), at its farthest point. A limb lying across the border shows
    its width there and beyond; only its tip or edge is narrower."""
    g = _ground_points(camera, T_ground_cam, blob)
    if g is None:
        return True
    T = np.asarray(T_ground_cam, dtype=np.float64)
    horiz = np.hypot(g[:, 0] - T[0, 3], g[:, 1] - T[1, 3])
    far = float(np.max(horiz))
    slant = float(np.hypot(far, T[2, 3]))
    w_px = float(np.sqrt(camera.fx * camera.fy)) * PERSON_MIN_PART_M / slant
    h_px = w_px * T[2, 3] / slant  # foreshortened by the sine of the view's depression
    k = cv2.getStructuringElement(
        cv2.MORPH_ELLIPSE, (max(1, int(np.floor(w_px))), max(1, int(np.floor(h_px))))
    )
    core = cv2.erode(blob.astype(np.uint8), k, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return bool(core.any())


def is_own_heat(
    camera: PinholeCamera,
    T_ground_cam: Array,
    blob: NDArray[np.bool_],
    burnt_xy: Array,
    img: NDArray[np.float32] | None = None,
    safety: SafetyConfig | None = None,
) -> bool:
    """Whether a low blob cut by the image border lies wholly on ground the torch itself heated.

    Such a sliver (a flamed weed or the burnt ground around it, cooling through the person band
    after the burn, seen at the border from the next pose) shows the same as the lowest
    centimetres of someone standing just beyond the border, so its shape cannot tell (issue 14:
    a leg barely entering the view makes the same 33-44 px, 8 px wide at the border). The torch
    knows where it burnt: ``burnt_xy`` (ground frame, metres) are the points where the nozzle
    axis met the ground while it burnt, within :data:`OWN_HEAT_MEMORY_S`. Every pixel of the blob
    must meet the ground within :data:`OWN_HEAT_RADIUS_M` of one of them, the blob must rise less
    than :data:`PERSON_MIN_HEIGHT_M` where it meets the ground, and it must cover fewer pixels of
    the border than an ankle (:data:`PERSON_MIN_PART_M`) would at its farthest ground point: a
    leg crossing the border shows its whole width there, only its tip poking in is narrower.
    Where the verticals leave the view through a side border (cam0's bottom corners: issue 14,
    the 11 px along the right border were a leg's length there, not its width, and a leg's edge
    is just such a strip), a sliver longer on the border than that is still the torch's heat
    when no standing leg can show so — its verticals run into cooler ground before they leave
    the view (:func:`stands_up_the_verticals`, needs ``img`` and ``safety``) — and no limb lying
    there either: it holds no :data:`PERSON_MIN_PART_M` disc on the ground
    (:func:`_holds_a_lying_part`)."""
    if len(burnt_xy) == 0 or not _touches_border(blob):
        return False
    g = _ground_points(camera, T_ground_cam, blob)
    if g is None:
        return False
    fit = ground_fit(camera, T_ground_cam, blob)
    if not fit.rise_m < PERSON_MIN_HEIGHT_M:
        return False
    d2 = ((g[:, None, :] - np.asarray(burnt_xy)[None, :, :2]) ** 2).sum(axis=2)
    if not np.all(d2.min(axis=1) <= OWN_HEAT_RADIUS_M**2):
        return False
    # someone moving in shows more than the tip a frame later
    T = np.asarray(T_ground_cam, dtype=np.float64)
    far_m = float(np.max(np.hypot(g[:, 0] - T[0, 3], g[:, 1] - T[1, 3]) ** 2 + T[2, 3] ** 2)) ** 0.5
    min_part_px = float(np.sqrt(camera.fx * camera.fy)) * PERSON_MIN_PART_M / far_m
    if _border_chord_px(blob) < min_part_px:
        return True
    # where the verticals leave through a side border (cam0's bottom corners) a leg's edge is
    # a narrow strip along it: there a leg is ruled out by its verticals, a lying limb by width
    if img is None or safety is None or _verticals_leave_through_the_top(camera, T, blob):
        return False
    if _holds_a_lying_part(camera, T, blob):
        return False
    return not stands_up_the_verticals(img, camera, T, blob, safety)


def _border_chord_px(blob: NDArray[np.bool_]) -> int:
    """How many pixels of the image border the blob covers, on the border it covers most."""
    return int(max(blob[0].sum(), blob[-1].sum(), blob[:, 0].sum(), blob[:, -1].sum()))


@dataclass(frozen=True)
class Dose:
    """An aimed burn: its flame footprint centre ``xy`` (odom, metres), the flame confirmed at
    ``start_s`` and last seen burning at ``end_s`` (backend clock)."""

    xy: tuple[float, float]
    start_s: float
    end_s: float

    def max_excess_K(self, t_s: float) -> float:
        """The most the dosed ground can be above the soil around it at ``t_s``."""
        return DOSE_MAX_EXCESS_K * float(np.exp(-max(0.0, t_s - self.end_s) / DOSE_COOL_TAU_S))


def is_dosed_heat(
    camera: PinholeCamera,
    T_ground_cam: Array,
    blob: NDArray[np.bool_],
    img: NDArray[np.float32],
    background_K: float,
    doses: list[Dose],
    t_s: float,
) -> bool:
    """Whether a low blob is a weed an earlier burn dosed, still cooling (issue 14, plot seed 1:
    w14's canopy, seen 87 s after its dwell at cam1's top border from w13's arming pose, 336 px,
    holding a lying limb's width, so neither :func:`is_own_heat` rule could give it up).

    The torch knows what it heated and when: every ground point of the blob lies within
    :data:`DOSE_RADIUS_M` of one dose's footprint centre, the blob rises less than
    :data:`PERSON_MIN_HEIGHT_M` where it meets the ground, and its warmest pixel is no more above
    ``background_K`` than that dose can have left by ``t_s`` (:meth:`Dose.max_excess_K`). What it
    gives up: a person whose in-view part lies wholly on such a dosed weed within the two minutes
    the excess stays above the person band (a foot or hand on it, just beyond the border); a
    part reaching past the weed's 0.12 m, or a body warmer than the dose's remaining heat, trips.
    ``doses`` are the earlier burns' only: the ground the current burn is aimed at is judged
    afresh (the caller leaves out doses near it)."""
    if not doses:
        return False
    g = _ground_points(camera, T_ground_cam, blob)
    if g is None or not ground_fit(camera, T_ground_cam, blob).rise_m < PERSON_MIN_HEIGHT_M:
        return False
    excess_K = float(np.max(img[blob])) - background_K
    for dose in doses:
        inside = np.hypot(g[:, 0] - dose.xy[0], g[:, 1] - dose.xy[1]) <= DOSE_RADIUS_M
        if inside.all() and excess_K <= dose.max_excess_K(t_s):
            return True
    return False


def is_flame_edge(
    img: NDArray[np.float32],
    camera: PinholeCamera,
    T_cam_nozzle: Array,
    blob: NDArray[np.bool_],
    flame_px: NDArray[np.bool_],
    safety: SafetyConfig,
) -> bool:
    """Whether a blob is the thin edge of the lit flame, whose core is out of view or hidden.

    Issue 14's cam0 bottom-right corner slivers (35-67 px in four plots, during dwells) lie wholly
    in the flame's probe zone (``flame_px``: where the flame root shows,
    :func:`~flamectl.safety.supervision.probe_mask`), their lines of sight 3.6-5.2 cm from the
    nozzle axis 8-15 cm below the tip, over ground the simulator had not heated at all: the
    flame's own warm gas, warming towards its axis just beyond the corner (r = -0.58..-0.90 of
    temperature against the distance from the axis's image). The same test as the fringe of a hot
    zone in view (:func:`is_hot_fringe`, :data:`FRINGE_MAX_CORR`), with the flame placed by the
    nozzle pose: a blob wholly in the zone that cools with distance from the axis is the flame's
    edge; a person seen there through the gas is about as warm throughout and stays."""
    if blob.shape != flame_px.shape or not np.all(flame_px[blob]):
        return False
    z = np.linspace(0.0, safety.flame_probe_end_m, 64)
    axis_px = camera.project_from(T_cam_nozzle, np.column_stack([0 * z, 0 * z, z]))
    axis_px = axis_px[np.all(np.isfinite(axis_px), axis=1)]
    if len(axis_px) < 2:
        return False
    # judged inside the outline: the optics blur a body's rim, which alone cools outwards
    inner = cv2.erode(blob.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    if inner.sum() < 3:
        return False
    vs, us = np.nonzero(inner)
    d = np.min(
        np.hypot(us[:, None] - axis_px[None, :, 0], vs[:, None] - axis_px[None, :, 1]), axis=1
    )
    t = img[inner].astype(np.float64)
    if np.ptp(t) <= 0 or np.ptp(d) <= 0:
        return False
    # an ordering of differences the imager cannot resolve says nothing (a body's interior is
    # isothermal to within that); the gas warms by kelvins across the blob
    rise_K = float(np.percentile(t, 90) - np.percentile(t, 10))
    return float(np.corrcoef(d, t)[0, 1]) <= FRINGE_MAX_CORR and rise_K >= FLAME_EDGE_MIN_RISE_K


DOSE_FRAME_GAP_S = 0.6
"""A burning frame this soon after a dose's last one continues it (frames arrive every 0.115 s;
the gas stays closed for more than a second between two burns)."""


class BurntGround:
    """Where the flame met the ground and when: ``(t_s, x, y)`` in the odom frame (metres), the
    last :data:`OWN_HEAT_MEMORY_S` of it, and the aimed burns (:class:`Dose`)."""

    def __init__(self) -> None:
        self._points: list[tuple[float, float, float]] = []
        self._doses: list[Dose] = []

    def note(self, t_s: float, xy: Array) -> None:
        """Remember that the flame met the ground at ``xy`` at time ``t_s`` (the flame burning
        then: a dose confirmed just before, burning on, lasts until ``t_s``)."""
        last = self._points[-1] if self._points else None
        x, y = float(xy[0]), float(xy[1])
        if last is None or np.hypot(x - last[1], y - last[2]) > 0.01 or t_s - last[0] > 1.0:
            self._points.append((float(t_s), x, y))  # a held burn adds a point a second
        if self._doses:
            d = self._doses[-1]  # frames come at 8.7 Hz while burning: a gap is another burn
            if d.end_s <= t_s <= d.end_s + DOSE_FRAME_GAP_S:
                self._doses[-1] = Dose(d.xy, d.start_s, float(t_s))

    def note_dose(self, t_s: float, xy: Array) -> None:
        """Remember an aimed burn confirmed at ``t_s`` whose flame footprint is centred at ``xy``
        (odom, metres: the mission's flame ground point); :meth:`note` while it burns extends it."""
        self._doses.append(Dose((float(xy[0]), float(xy[1])), float(t_s), float(t_s)))

    def doses(self, t_s: float) -> list[Dose]:
        """The doses that ended within :data:`OWN_HEAT_MEMORY_S` before ``t_s``."""
        self._doses = [d for d in self._doses if t_s - d.end_s <= OWN_HEAT_MEMORY_S]
        return list(self._doses)

    def points(self, t_s: float) -> Array:
        """The ground points burnt within :data:`OWN_HEAT_MEMORY_S` before ``t_s``, shape (N, 2)."""
        # only the old go: the cameras' frames arrive a few ms apart, not in time order
        self._points = [b for b in self._points if t_s - b[0] <= OWN_HEAT_MEMORY_S]
        return np.array([b[1:] for b in self._points], dtype=np.float64).reshape(-1, 2)


_BURNT_BY_ROBOT: dict[int, tuple[weakref.ref[object], BurntGround]] = {}


def burnt_ground_of(robot: object) -> BurntGround:
    """The burnt-ground memory of one robot, shared by all its torch controllers: a plot runs one
    controller per weed, and the ground burnt for the last weed is still warm at the next."""
    for key, (ref, _) in list(_BURNT_BY_ROBOT.items()):
        if ref() is None:
            del _BURNT_BY_ROBOT[key]
    entry = _BURNT_BY_ROBOT.get(id(robot))
    if entry is None or entry[0]() is not robot:
        entry = (weakref.ref(robot), BurntGround())
        _BURNT_BY_ROBOT[id(robot)] = entry
    return entry[1]


class PersonInterlock:
    """The person interlock over the frame stream of each camera, with the cameras' poses.

    Per frame it finds candidates as :func:`check_person` does, with each camera's ground pose
    from the robot model (``T_odom_body``, the measured ``T_arm_ee``; the ground is odom z = 0).
    A near candidate trips when its outline persists: it overlaps a near candidate of the same
    camera's previous frame (grown by :data:`PERSIST_DILATE_PX`), which a flicker of the plume does
    not, and a person walking in does one frame (~0.12 s at 8.7 Hz) after appearing. On the first
    frame after :meth:`reset` (the interlock check before arming and igniting) there is nothing to
    persist from, and any near candidate trips at once. ``persist_frames = 1`` never waits.

    While the flame burns (``burning``) it remembers where the nozzle axis meets the ground; a low
    candidate cut by the image border lying wholly on ground burnt within
    :data:`OWN_HEAT_MEMORY_S` is the torch's own heat (:func:`is_own_heat`), not a person. That
    memory outlives :meth:`reset` (each arming), is shared by the robot's controllers when
    passed in (``burnt``), and needs the frame times (``t_s``).
    """

    def __init__(self, model: RobotModel, safety: SafetyConfig, persist_frames: int = 2) -> None:
        self.model = model
        self.safety = safety
        self.persist_frames = max(1, int(persist_frames))
        self._history: dict[str, list[NDArray[np.bool_]]] = {}
        self._burnt = BurntGround()  # used when check() is not given the robot's
        self._armed_t: float | None = None  # the first frame's time since reset()

    def reset(self) -> None:
        self._history.clear()
        self._armed_t = None

    def _earlier_doses(self, memory: BurntGround, t_s: float, aim_xy: list[Array]) -> list[Dose]:
        """The doses of earlier armings whose heated ground is clear of the ground this burn heats
        (within ``flame_heat_radius_m`` of the nozzle axis's or the mission's flame ground point,
        ``aim_xy``): ground about to be flamed is judged without the memory. None without a
        ground point of this burn, or before a frame time."""
        if not aim_xy or self._armed_t is None:
            return []
        clear = DOSE_RADIUS_M + self.safety.flame_heat_radius_m
        return [
            d
            for d in memory.doses(t_s)
            if d.start_s < self._armed_t
            and all(float(np.hypot(d.xy[0] - a[0], d.xy[1] - a[1])) > clear for a in aim_xy)
        ]

    def T_ground_cam(self, cam: str, T_odom_body: Array, T_arm_ee: Array) -> Array:
        """Camera ``cam`` in the odom frame (z = 0 the ground) for these base and flange poses."""
        frame, T_mount_cam = self.model.camera_mounts[cam]
        T_body_mount = self.model.T_body_ee(T_arm_ee) if frame == "ee" else np.eye(4)
        return np.asarray(T_odom_body, dtype=np.float64) @ T_body_mount @ T_mount_cam

    def nozzle_ground_point(self, T_odom_body: Array, T_arm_ee: Array) -> Array | None:
        """Where the nozzle axis meets the ground (odom xy, metres), if it does within
        ``keep_out_reach_m`` (the flame's reach)."""
        T = np.asarray(T_odom_body, dtype=np.float64) @ self.model.T_body_nozzle(T_arm_ee)
        p, a = T[:3, 3], T[:3, 2] / np.linalg.norm(T[:3, 2])
        if a[2] >= -1e-6 or p[2] <= 0:
            return None
        t = -p[2] / a[2]
        if t > self.safety.keep_out_reach_m:
            return None
        out: Array = (p + t * a)[:2]
        return out

    def note_burnt_ground(self, t_s: float, xy: Array) -> None:
        """Remember that the flame met the ground at ``xy`` (odom, metres) at time ``t_s``."""
        self._burnt.note(t_s, xy)

    def _burnt_xy(self, t_s: float) -> Array:
        return self._burnt.points(t_s)

    def check(
        self,
        cam: str,
        temp_K: NDArray[np.floating],
        camera: PinholeCamera,
        ignore: NDArray[np.bool_] | None = None,
        T_odom_body: Array | None = None,
        T_arm_ee: Array | None = None,
        t_s: float | None = None,
        burning: bool = False,
        burnt: BurntGround | None = None,
        flame_px: NDArray[np.bool_] | None = None,
        flame_xy: Array | None = None,
    ) -> Trip | None:
        """Judge one frame of ``cam`` taken at ``t_s`` (backend clock), ``burning`` when the
        flame is confirmed lit; without ``t_s`` and the poses no burn is remembered or used.
        ``burnt`` is the robot's memory of burnt ground (:func:`burnt_ground_of`), else this
        interlock's own. ``flame_px``: the view's flame probe zone (where the flame root shows,
        :func:`~flamectl.safety.supervision.probe_mask`); while ``burning`` a candidate wholly in
        it that warms towards the nozzle axis is the flame's own edge (:func:`is_flame_edge`).
        ``flame_xy``: where the mission predicts this arming's flame meets the ground (odom,
        metres); with the nozzle axis's ground point it keeps the doses of earlier burns
        (:func:`is_dosed_heat`) off the ground this burn heats."""
        if not self.safety.person_check:
            return None
        if t_s is not None and (self._armed_t is None or t_s < self._armed_t):
            self._armed_t = t_s  # this arming's first frames (the cameras' arrive ms apart)
        T_gc = None
        if T_odom_body is not None and T_arm_ee is not None and cam in self.model.camera_mounts:
            T_gc = self.T_ground_cam(cam, T_odom_body, T_arm_ee)
        blobs = warm_blobs(temp_K, camera, self.safety, ignore, T_gc)
        near = [b for b in blobs if b.range_m <= self.safety.person_max_distance_m]
        if burning and flame_px is not None and T_arm_ee is not None:
            img = np.asarray(temp_K, dtype=np.float32)
            T_cn = self.model.T_cam_nozzle(cam, T_arm_ee)
            near = [
                b
                for b in near
                if b.mask is None
                or not is_flame_edge(img, camera, T_cn, b.mask, flame_px, self.safety)
            ]
        if T_gc is not None and t_s is not None:
            assert T_odom_body is not None and T_arm_ee is not None
            memory = self._burnt if burnt is None else burnt
            g = self.nozzle_ground_point(T_odom_body, T_arm_ee) if burning else None
            if g is not None:
                memory.note(t_s, g)
            burnt_xy = memory.points(t_s)
            aim_xy = [
                p
                for p in (self.nozzle_ground_point(T_odom_body, T_arm_ee), flame_xy)
                if p is not None and np.all(np.isfinite(p))
            ]
            doses = self._earlier_doses(memory, t_s, aim_xy)
            if (len(burnt_xy) or doses) and _trusted_ground(T_gc):
                img = np.asarray(temp_K, dtype=np.float32)
                near = [
                    b
                    for b in near
                    if not (
                        b.range_from == "ground"
                        and b.mask is not None
                        and (
                            is_own_heat(camera, T_gc, b.mask, burnt_xy, img, self.safety)
                            or is_dosed_heat(camera, T_gc, b.mask, img, b.background_K, doses, t_s)
                        )
                    )
                ]
        masks = [b.mask for b in near if b.mask is not None]
        history = self._history.setdefault(cam, [])
        history.append(np.logical_or.reduce(masks) if masks else np.zeros(np.shape(temp_K), bool))
        del history[: -self.persist_frames]
        if not near:
            return None
        if self.persist_frames > 1 and len(history) > 1:  # the first frame (arming) trips at once
            if len(history) < self.persist_frames:
                return None
            k = cv2.getStructuringElement(
                cv2.MORPH_ELLIPSE, (2 * PERSIST_DILATE_PX + 1, 2 * PERSIST_DILATE_PX + 1)
            )
            grown = [cv2.dilate(h.astype(np.uint8), k).astype(bool) for h in history[:-1]]
            near = [
                b for b in near if b.mask is not None and all((b.mask & g).any() for g in grown)
            ]
            if not near:
                return None
        return _person_trip(cam, near)
