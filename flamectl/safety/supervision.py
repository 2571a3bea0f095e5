"""Flame supervision: is there a flame at the nozzle, and is the supervision itself alive?

Flame evidence, per tick (one frame per thermal camera):

- with a dedicated flame sensor reported by the torch (``Torch.flame_sensor()`` not None) and
  ``safety.prefer_flame_sensor``, the sensor alone decides;
- otherwise the thermal views do: a cone about the nozzle axis from ``flame_probe_start_m`` to
  ``flame_probe_end_m`` ahead of the tip (radius ``flame_probe_radius_m`` widening by
  ``flame_probe_cone_deg``, so a wind-bent root still counts) is projected into each view (forward
  kinematics + calibration), minus the silhouette of the burner head (``nozzle_head_radius_m`` ×
  ``nozzle_head_length_m`` behind the tip, grown by ``nozzle_head_margin_px``); a view *sees the
  flame* when at least ``flame_min_hot_px`` of those pixels exceed ``flame_threshold_K``.
  ``flame_views`` says whether ``any`` (default) or ``all`` of the views with the probe in their
  image must see it. ``any`` because a crosswind blows the flame out of the end-effector camera's
  view for seconds while the side view (cam0) keeps it; what makes ``any`` safe is that hot metal
  cannot pass for a flame: the head is masked with a margin and the probe starts 4 cm ahead of the
  tip (tested: flame-out detected with the head 300 K above ambient, which a 1-px margin misses).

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

from flamectl.config.schema import SafetyConfig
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


def hot_pixels(temp_K: NDArray[np.floating], mask: NDArray[np.bool_], safety: SafetyConfig) -> int:
    """Pixels in ``mask`` hotter than ``flame_threshold_K``."""
    img = np.asarray(temp_K)
    if img.shape != mask.shape:
        return 0
    with np.errstate(invalid="ignore"):
        return int(np.count_nonzero((img > safety.flame_threshold_K) & mask))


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

    def start(self, now: float) -> None:
        """Begin supervising (gas about to open): frames count as fresh from now."""
        self.last_valid = dict.fromkeys(self.cameras, now)
        self.last_flame_t = None
        self.flameless = 0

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
    ) -> Evidence:
        """This tick's flame evidence (the sensor if present and preferred, else the views)."""
        if sensor is not None and self.safety.prefer_flame_sensor:
            return Evidence(bool(sensor), "sensor", {})
        hot: dict[str, int] = {}
        seen: list[bool] = []
        for cam in self.cameras:
            f, m = frames.get(cam), masks.get(cam)
            if f is None or m is None:
                continue
            hot[cam] = hot_pixels(f.temp_K, m, self.safety)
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
