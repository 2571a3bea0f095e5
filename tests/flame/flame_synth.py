"""Synthetic two-view flames rendered with flamectl's own tube renderer (for tests and benchmarks)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flamectl.flame.curves import CURVES
from flamectl.flame.model import FlameModel
from flamectl.flame.width import interpolant
from flamectl.geometry.camera import PinholeCamera

Array = NDArray[np.float64]

# Lepton-3.5-like intrinsics (as in the shared sample)
K0 = np.array([[147.0, 0.0, 80.5], [0.0, 146.4, 61.1], [0.0, 0.0, 1.0]])
K1 = np.array([[148.5, 0.0, 79.6], [0.0, 149.6, 59.6], [0.0, 0.0, 1.0]])
DIST0 = np.array([-0.053, 0.0024, 0.0, 0.0004, 0.0])
DIST1 = np.array([-0.12, 0.032, -0.0006, 0.0002, 0.0])
FLAME_K = 640.0
AMBIENT_K = 295.0
THRESHOLD_K = 373.15


def look_at(eye: Array, target: Array, up: Array) -> Array:
    """T_cam_nozzle of an OpenCV camera at ``eye`` looking at ``target`` (both in {H})."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([1.0, 0.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.vstack([x, y, z])  # rows: camera axes in {H}
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ eye
    return T


def cameras() -> dict[str, PinholeCamera]:
    return {
        "cam0": PinholeCamera(K0, DIST0, 160, 120, "cam0"),
        "cam1": PinholeCamera(K1, DIST1, 160, 120, "cam1"),
    }


def poses(side_distance_m: float = 0.6, azimuth_rad: float = 0.3) -> dict[str, Array]:
    """cam0 looks at the flame's middle from the side; cam1 sits behind the nozzle, looking along it."""
    tgt = np.array([0.0, 0.0, 0.18])
    eye0 = tgt + side_distance_m * np.array([np.cos(azimuth_rad), np.sin(azimuth_rad), 0.0])
    eye1 = np.array([-0.025, -0.045, -0.045])
    return {
        "cam0": look_at(eye0, tgt, np.array([0.0, 0.0, -1.0])),
        "cam1": look_at(eye1, np.array([0.02, 0.04, 0.25]), np.array([1.0, 0.0, 0.0])),
    }


@dataclass(frozen=True, eq=False)
class SynthFlame:
    model: FlameModel
    X_M: Array
    u_knots: Array
    w_knots: Array
    images: dict[str, NDArray[np.float32]]
    cameras: dict[str, PinholeCamera]
    T_cam_nozzle: dict[str, Array]


def synth_flame(
    X_M: Array,
    w_knots: Array,
    family: str = "arc",
    side_distance_m: float = 0.6,
    azimuth_rad: float = 0.3,
    n_samples: int = 32,
) -> SynthFlame:
    """A flame of known centre curve and widths, and its two noiseless thermal images (Kelvin)."""
    curve = CURVES[family].from_params(np.asarray(X_M, dtype=np.float64))
    u = np.linspace(0.0, 1.0, len(w_knots))
    width = interpolant(u, w_knots, 1.25, 0.015)
    fm = FlameModel.from_curve(curve, width, n_samples, family)
    cams = cameras()
    Ts = poses(side_distance_m, azimuth_rad)
    images = {}
    for n, cam in cams.items():
        sil = fm.silhouette(cam, Ts[n], scale=4)
        images[n] = np.where(sil, FLAME_K, AMBIENT_K).astype(np.float32)
    return SynthFlame(
        fm, np.asarray(X_M, dtype=np.float64), u, np.asarray(w_knots), images, cams, Ts
    )
