"""Intel RealSense D435 through pyrealsense2 (extra ``realsense``: ``pip install 'flamectl[realsense]'``).

Colour (BGR8) and depth (Z16) streams at ``width``×``height``@``fps``; each frame set is aligned to the
colour camera with ``rs.align(rs.stream.color)``, so ``depth_m[v, u]`` is the depth of colour pixel
(u, v). Depth units come from the device (``first_depth_sensor().get_depth_scale()``, 1 mm on a
D435); 0 means no depth. Intrinsics are the colour stream's, as reported by the device.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from flamectl.errors import HardwareError
from flamectl.geometry.camera import PinholeCamera
from flamectl.hardware.interfaces import RgbdFrame

log = logging.getLogger(__name__)

REALSENSE_EXTRA = "pip install 'flamectl[realsense]'"
# rs.distortion models whose five coefficients are OpenCV's (k1, k2, p1, p2, k3)
_BROWN_CONRADY = ("brown_conrady", "modified_brown_conrady", "inverse_brown_conrady")


def import_pyrealsense2() -> Any:
    try:
        import pyrealsense2 as rs
    except ImportError as err:
        msg = (
            "the RealSense backend needs pyrealsense2, which is not installed: install the "
            f"'realsense' extra ({REALSENSE_EXTRA})"
        )
        raise HardwareError(msg) from err
    return rs


def camera_from_intrinsics(intr: Any, name: str = "rgbd") -> PinholeCamera:
    """A :class:`PinholeCamera` from ``rs.intrinsics`` (fx, fy, ppx, ppy, model, coeffs)."""
    K = np.array([[intr.fx, 0.0, intr.ppx], [0.0, intr.fy, intr.ppy], [0.0, 0.0, 1.0]])
    coeffs = np.asarray(list(intr.coeffs), dtype=np.float64)
    model = str(getattr(intr.model, "name", intr.model)).rsplit(".", 1)[-1]
    if not np.any(coeffs):
        dist = np.zeros(0)
    elif model in _BROWN_CONRADY:
        dist = coeffs[:5]
    else:
        msg = (
            f"{name}: RealSense distortion model {model} is not supported (expected Brown-Conrady)"
        )
        raise HardwareError(msg)
    return PinholeCamera(K, dist, int(intr.width), int(intr.height), name)


class RealSenseCamera:
    """The :class:`~flamectl.hardware.interfaces.RgbdCamera` on a RealSense pipeline."""

    def __init__(
        self,
        name: str,
        rs: Any,
        pipeline: Any,
        depth_scale_m: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.name = name
        self.rs = rs
        self.pipeline = pipeline
        self.depth_scale_m = float(depth_scale_m)
        self.align = rs.align(rs.stream.color)
        self._now = clock
        self._intrinsics: PinholeCamera | None = None
        self._closed = False

    def read(self, timeout_s: float = 1.0) -> RgbdFrame:
        try:
            frames = self.pipeline.wait_for_frames(int(timeout_s * 1000))
        except RuntimeError as err:
            msg = f"{self.name}: no RealSense frame within {timeout_s:g} s ({err})"
            raise HardwareError(msg) from err
        t = self._now()
        aligned = self.align.process(frames)
        color = aligned.get_color_frame()
        depth = aligned.get_depth_frame()
        if not color or not depth:
            msg = f"{self.name}: RealSense frame set without colour or depth"
            raise HardwareError(msg)
        if self._intrinsics is None:
            intr = color.get_profile().as_video_stream_profile().get_intrinsics()
            self._intrinsics = camera_from_intrinsics(intr, self.name)
        color_bgr = np.ascontiguousarray(np.asanyarray(color.get_data()), dtype=np.uint8)
        depth_raw = np.asanyarray(depth.get_data())
        depth_m = (depth_raw.astype(np.float32) * np.float32(self.depth_scale_m)).astype(np.float32)
        if depth_m.shape != color_bgr.shape[:2]:
            msg = f"{self.name}: aligned depth {depth_m.shape} does not match colour {color_bgr.shape[:2]}"
            raise HardwareError(msg)
        return RgbdFrame(color_bgr=color_bgr, depth_m=depth_m, intrinsics=self._intrinsics, t=t)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.pipeline.stop()
        except RuntimeError:
            log.debug("%s: pipeline.stop failed", self.name, exc_info=True)


def open_rgbd(section: Any, ctx: Any) -> RealSenseCamera:
    """Registry factory for ``cameras.rgbd.backend: realsense`` (section: :class:`RgbdCameraConfig`)."""
    name = getattr(ctx, "name", "rgbd")
    rs = import_pyrealsense2()
    try:
        devices = list(rs.context().query_devices())
    except RuntimeError as err:
        msg = f"RealSense ({name}): enumeration failed: {err}"
        raise HardwareError(msg) from err
    serials = [d.get_info(rs.camera_info.serial_number) for d in devices]
    if not devices:
        msg = f"RealSense ({name}): no camera connected (USB 3 cable? udev rules, see docs/hardware.md)"
        raise HardwareError(msg)
    if section.serial and section.serial not in serials:
        msg = f"RealSense ({name}): serial {section.serial} not connected (found {', '.join(serials)})"
        raise HardwareError(msg)
    config = rs.config()
    if section.serial:
        config.enable_device(section.serial)
    w, h, fps = section.width, section.height, section.fps
    config.enable_stream(rs.stream.depth, w, h, rs.format.z16, fps)
    config.enable_stream(rs.stream.color, w, h, rs.format.bgr8, fps)
    pipeline = rs.pipeline()
    try:
        profile = pipeline.start(config)
    except RuntimeError as err:
        msg = f"RealSense ({name}): could not start {w}x{h}@{fps} colour+depth: {err}"
        raise HardwareError(msg) from err
    try:
        scale = profile.get_device().first_depth_sensor().get_depth_scale()
        clock = getattr(getattr(ctx, "clock", None), "now", time.monotonic)
        cam = RealSenseCamera(name, rs, pipeline, scale, clock)
        cam.read(timeout_s=5.0)  # first frames take a moment (auto-exposure)
    except BaseException:
        try:
            pipeline.stop()
        except RuntimeError:
            log.debug("pipeline.stop failed", exc_info=True)
        raise
    return cam
