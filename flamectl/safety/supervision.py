"""Flame supervision: is there a flame at the nozzle, and is the supervision itself alive?

Flame evidence, per tick (one frame per thermal camera):

- with a dedicated flame sensor reported by the torch (``Torch.flame_sensor()`` not None) and
  ``safety.prefer_flame_sensor``, the sensor alone decides;
- otherwise the thermal views do: a cone about the nozzle axis from ``flame_probe_start_m`` to
  ``flame_probe_end_m`` ahead of the tip (radius ``flame_probe_radius_m`` widening by
  ``flame_probe_cone_deg``, so a wind-bent root still counts) is projected into each view (forward
  kinematics + calibration), minus the silhouette of the burner head (``nozzle_head_radius_m`` ×
  ``nozzle_head_length_m`` behind the tip, grown by ``nozzle_head_margin_px``); a view *sees the
  flame* when at least ``flame_min_hot_px`` of those pixels are flame-hot (below).
  ``flame_views`` says whether ``any`` (default) or ``all`` of the views with the probe in their
  image must see it. ``any`` because a crosswind blows the flame out of the end-effector camera's
  view for seconds while the side view (cam0) keeps it; what makes ``any`` safe is that hot metal
  cannot pass for a flame: the head is masked with a margin and the probe starts 4 cm ahead of the
  tip (tested: flame-out detected with the head 300 K above ambient, which a 1-px margin misses).

Heated ground cannot pass for a flame either. A probe pixel sees the flame root in front of
whatever its line of sight ends on (or a heated canopy in front of it), and the torch heats what it
points at (the simulator caps flamed soil and plants ~95 K above the soil, water boiling off; dry
litter gets hotter). So:

- a probe pixel is *backed* when its line of sight passes within ``flame_heat_radius_m`` of
  torch-heated ground below ``flame_heat_height_m`` (the canopy): the nozzle axis's ground point,
  and every point the robot's flames met in the last 2 minutes
  (:func:`~flamectl.safety.interlocks.burnt_ground_of`, noted at each confirmation) —
  :func:`backed_mask`, computed at arming;
- a backed pixel is flame-hot above ``flame_backed_threshold_K`` (far above flamed ground, well
  below a low-gain Lepton's reading of the flame gas; a high-gain Lepton saturates below it and is
  warned about, :func:`gain_warnings`), any other above ``flame_threshold_K``;
- and every probe pixel must be ``flame_min_rise_K`` hotter than in the last frame before the gas
  opened (:meth:`Supervisor.start`), so heat nobody remembered (an earlier session's burn, a
  resumed plot) does not confirm an ignition either.

Without these, an 8 s dwell that was blown out kept its gas open to the end of the dwell: the weed
below stayed at ~380 K in the end-effector view (tests/safety/test_flame_over_hot_ground.py).

Supervision is lost (a :class:`Trip`) when a camera's last valid frame is older than
``frame_loss_timeout_s`` (``thermal_frames_lost``), when a camera reports a flat-field correction in
progress (``ffc_stall``: the Lepton's stream freezes for about a second, longer than the flame-loss
limit, so there is no point waiting), or when no view has the nozzle in its image. While burning,
``flame_loss_frames`` consecutive ticks without flame evidence, or ``flame_loss_timeout_s`` since the
last evidence, are a ``flame_lost`` trip.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from flamectl.config.schema import Config, SafetyConfig
from flamectl.geometry.camera import PinholeCamera
from flamectl.hardware.interfaces import ThermalFrame
from flamectl.safety.interlocks import Trip

Array = NDArray[np.float64]


def _ring(z: float, r: float, n: int = 16) -> Array:
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n, z)])


def solid_mask(
    camera: PinholeCamera, T_cam_nozzle: Array, z_m: Array, radius_m: Array
) -> NDArray[np.bool_]:
    """Pixels covered by the solid of revolution about the nozzle axis (+Z of {H}) through the
    circles of ``radius_m`` at ``z_m``: the union of the convex hulls of consecutive circles."""
    mask = np.zeros(camera.shape, dtype=np.uint8)
    rings = [
        camera.project_from(T_cam_nozzle, _ring(float(z), float(r)))
        for z, r in zip(z_m, radius_m, strict=True)
    ]
    for a, b in itertools.pairwise(rings):
        pts = np.vstack([a, b])
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts) < 3:
            continue
        pts = np.clip(np.round(pts), -1e5, 1e5).astype(np.int32)
        cv2.fillConvexPoly(mask, cv2.convexHull(pts), 1)
    return mask.astype(bool)


def head_mask(
    camera: PinholeCamera, T_cam_nozzle: Array, safety: SafetyConfig
) -> NDArray[np.bool_]:
    """Pixels of the burner head (a cylinder behind the tip, hot metal after a burn), dilated by
    ``nozzle_head_margin_px`` (calibration error, blur)."""
    if safety.nozzle_head_radius_m <= 0 or safety.nozzle_head_length_m <= 0:
        return np.zeros(camera.shape, dtype=bool)
    z = np.linspace(-safety.nozzle_head_length_m, 0.005, 8)
    m = solid_mask(camera, T_cam_nozzle, z, np.full(z.shape, safety.nozzle_head_radius_m))
    k = 2 * safety.nozzle_head_margin_px + 1
    return cv2.dilate(m.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)


def probe_mask(
    camera: PinholeCamera, T_cam_nozzle: Array, safety: SafetyConfig
) -> NDArray[np.bool_] | None:
    """Where the flame root must show: the cone ``flame_probe_start_m``..``flame_probe_end_m``
    ahead of the tip (radius ``flame_probe_radius_m`` widening by ``flame_probe_cone_deg``),
    minus the burner head's silhouette. Shape (height, width); None if not in the image."""
    z = np.linspace(safety.flame_probe_start_m, safety.flame_probe_end_m, 10)
    r = safety.flame_probe_radius_m + z * np.tan(np.radians(safety.flame_probe_cone_deg))
    mask = solid_mask(camera, T_cam_nozzle, z, r) & ~head_mask(camera, T_cam_nozzle, safety)
    return mask if mask.any() else None


def backed_mask(
    camera: PinholeCamera,
    T_ground_cam: Array,
    mask: NDArray[np.bool_],
    heat_xy: Array,
    safety: SafetyConfig,
) -> NDArray[np.bool_]:
    """The pixels of ``mask`` whose line of sight (from the camera to the ground, at most 3 m)
    passes within ``flame_heat_radius_m`` (horizontally) of a point of ``heat_xy`` (shape (K, 2),
    metres, the ground frame: z = 0 the ground) at a height of 0..``flame_heat_height_m``.

    Heat behind the flame root shows through it; heat in front of it (a camera looking through a
    heated canopy) shows instead of it: either way the pixel cannot tell flame from heated ground."""
    out = np.zeros(mask.shape, dtype=bool)
    heat = np.asarray(heat_xy, dtype=np.float64).reshape(-1, 2)
    if not mask.any() or len(heat) == 0:
        return out
    v, u = np.nonzero(mask)
    T_cam_ground = np.linalg.inv(np.asarray(T_ground_cam, dtype=np.float64))
    o, d = camera.rays_in(T_cam_ground, np.column_stack([u, v]).astype(np.float64))
    # the stretch of the ray at canopy height (0 <= z <= h), within 3 m of the camera
    h = safety.flame_heat_height_m
    dz = d[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s_a = np.where(np.abs(dz) > 1e-12, (0.0 - o[2]) / dz, -np.inf)
        s_b = np.where(np.abs(dz) > 1e-12, (h - o[2]) / dz, np.inf)
    level = np.abs(dz) <= 1e-12
    lo = np.where(level, np.where((o[2] >= 0) & (o[2] <= h), -np.inf, np.inf), np.minimum(s_a, s_b))
    hi = np.where(level, np.where((o[2] >= 0) & (o[2] <= h), np.inf, -np.inf), np.maximum(s_a, s_b))
    lo, hi = np.maximum(lo, 0.0), np.minimum(hi, 3.0)
    seg = lo <= hi
    A = o[:2] + lo[:, None] * d[:, :2]
    B = o[:2] + hi[:, None] * d[:, :2]
    AB = B - A
    L2 = np.einsum("ij,ij->i", AB, AB)
    near = np.zeros(len(u), dtype=bool)
    for q in heat:
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.where(L2 > 1e-18, np.einsum("ij,ij->i", q - A, AB) / L2, 0.0)
        f = np.clip(np.nan_to_num(f), 0.0, 1.0)
        dist = np.linalg.norm(A + f[:, None] * AB - q, axis=1)
        near |= seg & (dist < safety.flame_heat_radius_m)
    out[v[near], u[near]] = True
    return out


def hot_pixels(
    temp_K: NDArray[np.floating],
    mask: NDArray[np.bool_],
    safety: SafetyConfig,
    backed: NDArray[np.bool_] | None = None,
    before_K: NDArray[np.floating] | None = None,
) -> int:
    """Flame-hot pixels of ``mask``: above ``flame_backed_threshold_K`` where ``backed``, else above
    ``flame_threshold_K``; and, given the frame from before the gas opened (``before_K``), at least
    ``flame_min_rise_K`` hotter than in it."""
    img = np.asarray(temp_K)
    if img.shape != mask.shape:
        return 0
    thr: float | NDArray[np.float64] = safety.flame_threshold_K
    if backed is not None:
        # a backing of another shape than the frame: every pixel is taken as backed
        thr = (
            np.where(backed, safety.flame_backed_threshold_K, safety.flame_threshold_K)
            if backed.shape == img.shape
            else safety.flame_backed_threshold_K
        )
    with np.errstate(invalid="ignore"):
        hot = (img > thr) & mask
        if before_K is not None and safety.flame_min_rise_K > 0:
            if np.shape(before_K) != img.shape:
                return 0  # no reference to rise over: no evidence
            hot &= (img - np.asarray(before_K)) >= safety.flame_min_rise_K
        return int(np.count_nonzero(hot))


HIGH_GAIN_SATURATION_K = 413.15
"""A Lepton 3.5 in high gain reads scenes up to about 140 C (FLIR Lepton 3.5 datasheet)."""


def gain_warnings(config: Config) -> list[str]:
    """One line per real thermal camera that cannot read a flame above
    ``safety.flame_backed_threshold_K`` (a Lepton in high gain saturates below it)."""
    out = []
    for name, cam in (("cam0", config.cameras.cam0), ("cam1", config.cameras.cam1)):
        saturates = config.safety.flame_backed_threshold_K >= HIGH_GAIN_SATURATION_K
        if cam.backend == "lepton" and not cam.low_gain and saturates:
            out.append(
                f"cameras.{name} is in high gain: it saturates near {HIGH_GAIN_SATURATION_K:g} "
                f"K, below safety.flame_backed_threshold_K "
                f"({config.safety.flame_backed_threshold_K:g} K), so it cannot confirm a flame "
                "in front of ground the torch heated (pointing down at a weed, only the other "
                f"view's clear lines of sight can); set cameras.{name}.low_gain: true"
            )
    return out


@dataclass(frozen=True)
class Evidence:
    """One tick's flame evidence: ``flame``, from ``source`` (``sensor`` or ``thermal``), per view."""

    flame: bool
    source: str
    hot_px: dict[str, int]
    trip: Trip | None = None


class Supervisor:
    """Stateful supervision over consecutive ticks (times on the robot clock)."""

    def __init__(self, safety: SafetyConfig, cameras: list[str]) -> None:
        self.safety = safety
        self.cameras = list(cameras)
        self.last_valid: dict[str, float] = {}
        self.last_flame_t: float | None = None
        self.flameless = 0
        self.before_K: dict[str, NDArray[np.floating]] = {}

    def start(self, now: float, before: dict[str, ThermalFrame] | None = None) -> None:
        """Begin supervising (gas about to open): frames count as fresh from now; ``before`` are
        the views' last frames with the gas closed (the reference of ``flame_min_rise_K``)."""
        self.last_valid = dict.fromkeys(self.cameras, now)
        self.last_flame_t = None
        self.flameless = 0
        self.before_K = {n: np.asarray(f.temp_K) for n, f in (before or {}).items()}

    def frame_deadline(self, cam: str) -> float:
        """Robot-clock time by which ``cam`` must deliver a valid frame."""
        return self.last_valid.get(cam, -np.inf) + self.safety.frame_loss_timeout_s

    def frames_trip(self, frames: dict[str, ThermalFrame | None], now: float) -> Trip | None:
        """Update frame freshness; a Trip if a stream stalled, dropped out or is in FFC."""
        for cam in self.cameras:
            f = frames.get(cam)
            if f is not None and f.ffc_in_progress:
                return Trip("ffc_stall", f"{cam} is doing a flat-field correction (stream frozen)")
            if f is not None:
                self.last_valid[cam] = max(self.last_valid.get(cam, -np.inf), now)
        for cam in self.cameras:
            age = now - self.last_valid.get(cam, -np.inf)
            if age > self.safety.frame_loss_timeout_s + 1e-9:
                return Trip(
                    "thermal_frames_lost",
                    f"no valid frame from {cam} for {age:.2f} s "
                    f"(limit {self.safety.frame_loss_timeout_s:g} s)",
                )
        return None

    def evidence(
        self,
        frames: dict[str, ThermalFrame | None],
        masks: dict[str, NDArray[np.bool_] | None],
        sensor: bool | None,
        backed: dict[str, NDArray[np.bool_]] | None = None,
    ) -> Evidence:
        """This tick's flame evidence (the sensor if present and preferred, else the views);
        ``backed``: each view's probe pixels in front of torch-heated ground (:func:`backed_mask`)."""
        if sensor is not None and self.safety.prefer_flame_sensor:
            return Evidence(bool(sensor), "sensor", {})
        hot: dict[str, int] = {}
        seen: list[bool] = []
        for cam in self.cameras:
            f, m = frames.get(cam), masks.get(cam)
            if f is None or m is None:
                continue
            hot[cam] = hot_pixels(
                f.temp_K, m, self.safety, (backed or {}).get(cam), self.before_K.get(cam)
            )
            seen.append(hot[cam] >= self.safety.flame_min_hot_px)
        if not seen:
            trip = Trip("flame_unsupervisable", "the nozzle is in no thermal camera's view")
            return Evidence(False, "thermal", hot, trip)
        flame = any(seen) if self.safety.flame_views == "any" else all(seen)
        return Evidence(flame, "thermal", hot)

    def flame_trip(self, ev: Evidence, now: float) -> Trip | None:
        """While burning: a Trip once the flame has been missing too long."""
        if ev.flame:
            self.last_flame_t = now
            self.flameless = 0
            return None
        self.flameless += 1
        since = now - self.last_flame_t if self.last_flame_t is not None else np.inf
        if (
            self.flameless >= self.safety.flame_loss_frames
            or since >= self.safety.flame_loss_timeout_s
        ):
            return Trip(
                "flame_lost",
                f"no flame at the nozzle for {self.flameless} frame(s) ({ev.source})",
            )
        return None

    def confirmed(self, ev: Evidence, now: float) -> bool:
        if ev.flame:
            self.last_flame_t = now
            self.flameless = 0
        return ev.flame
