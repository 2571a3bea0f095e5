"""Intel RealSense D435 through pyrealsense2 (extra ``realsense``: ``pip install 'flamectl[realsense]'``).

Colour (BGR8) and depth (Z16) streams at ``width``×``height``@``fps``; each frame set is aligned to the
colour camera with ``rs.align(rs.stream.color)``, so ``depth_m[v, u]`` is the depth of colour pixel
(u, v). Depth units come from the device (``first_depth_sensor().get_depth_scale()``, 1 mm on a
D435); 0 means no depth. Intrinsics are the colour stream's, as reported by the device.

Time stamps: every sensor's ``rs.option.global_time_enabled`` is switched on at open, so a frame's
``get_timestamp()`` (ms) is in the global time domain — the camera's hardware clock mapped onto the
host's ``system_clock`` (librealsense ``include/librealsense2/h/rs_frame.h``
``RS2_TIMESTAMP_DOMAIN_GLOBAL_TIME``; ``src/global_timestamp_reader.cpp``). ``RgbdFrame.t`` is that
capture instant on flamectl's clock (``clock() - (time.time() - timestamp)``), not the moment the
host received the frame set. A frame in the camera's own ``hardware_clock`` domain cannot be placed
on the host's time line and is refused; ``system_time`` (host arrival) is used with a warning.

Blocking waits: ``pipeline.wait_for_frames`` runs in a worker thread, and :meth:`RealSenseCamera.read`
waits for it at most ``timeout_s`` (+ a small margin): a wait that never returns is abandoned with a
HardwareError instead of stalling the caller (the torch controller). pyrealsense2 releases the GIL
in ``wait_for_frames`` and ``stop`` (``wrappers/python/pyrs_pipeline.cpp``:
``py::call_guard<py::gil_scoped_release>()``), so the stuck worker does not stop other threads.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flamectl.errors import HardwareError
from flamectl.geometry.camera import PinholeCamera
from flamectl.hardware.interfaces import RgbdFrame

log = logging.getLogger(__name__)

REALSENSE_EXTRA = "pip install 'flamectl[realsense]'"
# rs.distortion models whose five coefficients are OpenCV's (k1, k2, p1, p2, k3)
_BROWN_CONRADY = ("brown_conrady", "modified_brown_conrady", "inverse_brown_conrady")
#: extra wait beyond the SDK's own timeout before a blocked wait_for_frames is abandoned (s)
WAIT_MARGIN_S = 0.25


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


@dataclass
class _Job:
    fn: Callable[[], Any]
    done: threading.Event = field(default_factory=threading.Event)
    result: Any = None
    error: BaseException | None = None


class _Worker:
    """One daemon thread running blocking SDK calls; a caller waits a bounded time for each."""

    def __init__(self, name: str) -> None:
        self._jobs: list[_Job] = []
        self._cond = threading.Condition()
        self._closed = False
        self.busy: _Job | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._jobs and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                job = self._jobs.pop(0)
                self.busy = job
            try:
                job.result = job.fn()
            except BaseException as err:  # handed to the caller
                job.error = err
            finally:
                with self._cond:
                    self.busy = None
                job.done.set()

    def call(self, fn: Callable[[], Any], timeout_s: float) -> tuple[bool, Any]:
        """(finished, result) of ``fn`` run on the worker; (False, None) if it took too long."""
        job = _Job(fn)
        with self._cond:
            self._jobs.append(job)
            self._cond.notify()
        if not job.done.wait(timeout_s):
            with self._cond:
                if job in self._jobs:
                    self._jobs.remove(job)
            return False, None
        if job.error is not None:
            raise job.error
        return True, job.result

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._jobs.clear()
            self._cond.notify_all()


class RealSenseCamera:
    """The :class:`~flamectl.hardware.interfaces.RgbdCamera` on a RealSense pipeline."""

    def __init__(
        self,
        name: str,
        rs: Any,
        pipeline: Any,
        depth_scale_m: float,
        clock: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self.name = name
        self.rs = rs
        self.pipeline = pipeline
        self.depth_scale_m = float(depth_scale_m)
        self.align = rs.align(rs.stream.color)
        self._now = clock
        self._wall = wall
        self._intrinsics: PinholeCamera | None = None
        self._closed = False
        self._warned_domain = False
        self._worker = _Worker(f"realsense-{name}")

    def read(self, timeout_s: float = 1.0) -> RgbdFrame:
        """The next aligned frame set; HardwareError within ``timeout_s`` + a margin if none."""
        if self._worker.busy is not None:
            msg = f"{self.name}: a RealSense wait is still blocked in the driver (camera hung?)"
            raise HardwareError(msg)
        timeout_ms = max(1, int(timeout_s * 1000))
        try:
            finished, got = self._worker.call(
                lambda: self._grab(timeout_ms), timeout_s + WAIT_MARGIN_S
            )
        except RuntimeError as err:
            msg = f"{self.name}: no RealSense frame within {timeout_s:g} s ({err})"
            raise HardwareError(msg) from err
        if not finished:
            msg = (
                f"{self.name}: no RealSense frame within {timeout_s:g} s (wait_for_frames did not "
                "return; abandoned)"
            )
            raise HardwareError(msg)
        color_bgr, depth_raw, ts_ms, domain = got
        depth_m = (depth_raw.astype(np.float32) * np.float32(self.depth_scale_m)).astype(np.float32)
        if depth_m.shape != color_bgr.shape[:2]:
            msg = f"{self.name}: aligned depth {depth_m.shape} does not match colour {color_bgr.shape[:2]}"
            raise HardwareError(msg)
        assert self._intrinsics is not None
        t = self._frame_time(ts_ms, domain)
        return RgbdFrame(color_bgr=color_bgr, depth_m=depth_m, intrinsics=self._intrinsics, t=t)

    def _grab(self, timeout_ms: int) -> tuple[Any, Any, float, Any]:
        """On the worker: wait, align, copy out (frames must not outlive their frame set)."""
        frames = self.pipeline.wait_for_frames(timeout_ms)
        aligned = self.align.process(frames)
        color = aligned.get_color_frame()
        depth = aligned.get_depth_frame()
        if not color or not depth:
            msg = f"{self.name}: RealSense frame set without colour or depth"
            raise HardwareError(msg)
        if self._intrinsics is None:
            intr = color.get_profile().as_video_stream_profile().get_intrinsics()
            self._intrinsics = camera_from_intrinsics(intr, self.name)
        color_bgr = np.array(np.asanyarray(color.get_data()), dtype=np.uint8, copy=True)
        depth_raw = np.array(np.asanyarray(depth.get_data()), copy=True)
        return (
            color_bgr,
            depth_raw,
            float(color.get_timestamp()),
            color.get_frame_timestamp_domain(),
        )

    def _frame_time(self, ts_ms: float, domain: Any) -> float:
        """The frame's capture time on flamectl's clock, from its own time stamp."""
        td = self.rs.timestamp_domain
        if domain == td.hardware_clock:
            msg = (
                f"{self.name}: RealSense frames are stamped in the camera's hardware clock, not "
                "global time (global_time_enabled refused: firmware or librealsense too old?)"
            )
            raise HardwareError(msg)
        if domain != td.global_time and not self._warned_domain:
            self._warned_domain = True
            log.warning(
                "%s: RealSense frames in the %s time domain, not global time", self.name, domain
            )
        age_s = self._wall() - ts_ms / 1000.0
        return self._now() - age_s

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.pipeline.stop()
        except RuntimeError:
            log.debug("%s: pipeline.stop failed", self.name, exc_info=True)
        self._worker.close()


def enable_global_time(rs: Any, device: Any) -> int:
    """Switch ``global_time_enabled`` on for every sensor that has it; how many were set."""
    n = 0
    for sensor in device.query_sensors():
        if sensor.supports(rs.option.global_time_enabled):
            sensor.set_option(rs.option.global_time_enabled, 1.0)
            n += 1
    return n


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
        device = profile.get_device()
        if not enable_global_time(rs, device):
            log.warning("RealSense (%s): no sensor offers global_time_enabled", name)
        scale = device.first_depth_sensor().get_depth_scale()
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
