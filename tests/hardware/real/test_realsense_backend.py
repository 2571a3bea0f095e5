"""RealSense backend against a fake ``pyrealsense2`` module with the real API surface.

The fake follows librealsense's Python wrapper: ``wait_for_frames(timeout_ms)`` blocks the calling
thread with the GIL released (``wrappers/python/pyrs_pipeline.cpp``, ``gil_scoped_release``) and
raises RuntimeError "Frame didn't arrive within N" on timeout; frames carry ``get_timestamp()`` in
ms and ``get_frame_timestamp_domain()`` (``rs_frame.h``: global time = host ``system_clock`` ms once
a sensor's ``global_time_enabled`` option is on, else the camera's ``hardware_clock``).
"""

from __future__ import annotations

import enum
import sys
import threading
import time
import types
from types import SimpleNamespace
from typing import ClassVar

import numpy as np
import pytest

from flamectl.errors import HardwareError
from flamectl.hardware.interfaces import RgbdCamera
from flamectl.hardware.real import realsense

pytestmark = pytest.mark.timeout(30)


class stream(enum.Enum):  # noqa: N801 - pyrealsense2 spells it so
    depth = 1
    color = 2


class format(enum.Enum):  # noqa: N801
    z16 = 1
    bgr8 = 6


class distortion(enum.Enum):  # noqa: N801
    none = 0
    modified_brown_conrady = 1
    inverse_brown_conrady = 2
    ftheta = 3
    brown_conrady = 4
    kannala_brandt4 = 5


class camera_info(enum.Enum):  # noqa: N801
    serial_number = 1


class timestamp_domain(enum.Enum):  # noqa: N801
    hardware_clock = 0
    system_time = 1
    global_time = 2


class option(enum.Enum):  # noqa: N801
    global_time_enabled = 76


class Sensor:
    """A sensor with librealsense's options API; global time starts off here (old firmware default)."""

    def __init__(self, has_global_time: bool = True) -> None:
        self.options = {option.global_time_enabled: 0.0} if has_global_time else {}

    def supports(self, opt) -> bool:
        return opt in self.options

    def set_option(self, opt, value: float) -> None:
        if opt not in self.options:
            raise RuntimeError("option not supported")
        self.options[opt] = value

    def get_depth_scale(self) -> float:
        return 0.001


class Intrinsics:
    def __init__(
        self, w: int, h: int, model=distortion.inverse_brown_conrady, coeffs=(0, 0, 0, 0, 0)
    ) -> None:
        self.width, self.height = w, h
        self.fx, self.fy, self.ppx, self.ppy = 615.0, 615.5, w / 2 - 0.5, h / 2 + 1.0
        self.model, self.coeffs = model, list(coeffs)


class Frame:
    def __init__(self, data: np.ndarray, intr: Intrinsics, ts_ms: float = 0.0, domain=None) -> None:
        self._data, self._intr = data, intr
        self._ts_ms, self._domain = ts_ms, domain or timestamp_domain.global_time

    def get_timestamp(self) -> float:
        return self._ts_ms

    def get_frame_timestamp_domain(self):
        return self._domain

    def __bool__(self) -> bool:
        return True

    def get_data(self) -> memoryview:
        return memoryview(self._data)

    def get_profile(self):
        return SimpleNamespace(
            as_video_stream_profile=lambda: SimpleNamespace(get_intrinsics=lambda: self._intr)
        )


class FrameSet:
    def __init__(self, color: Frame, depth: Frame, aligned: bool = False) -> None:
        self.color, self.depth, self.aligned = color, depth, aligned

    def get_color_frame(self) -> Frame:
        return self.color

    def get_depth_frame(self) -> Frame:
        return self.depth


class align:  # noqa: N801
    targets: ClassVar[list[stream]] = []

    def __init__(self, target: stream) -> None:
        align.targets.append(target)
        self.target = target

    def process(self, frames: FrameSet) -> FrameSet:
        # resample depth onto the colour grid (nearest), as rs.align does
        c = np.asarray(frames.color._data)
        d = np.asarray(frames.depth._data)
        rows = np.arange(c.shape[0]) * d.shape[0] // c.shape[0]
        cols = np.arange(c.shape[1]) * d.shape[1] // c.shape[1]
        c_f = frames.color
        depth = Frame(np.ascontiguousarray(d[rows][:, cols]), c_f._intr, c_f._ts_ms, c_f._domain)
        return FrameSet(c_f, depth, True)


class config:  # noqa: N801
    def __init__(self) -> None:
        self.streams: list[tuple] = []
        self.device: str | None = None

    def enable_device(self, serial: str) -> None:
        self.device = serial

    def enable_stream(self, s, w, h, fmt, fps) -> None:
        self.streams.append((s, w, h, fmt, fps))


class pipeline:  # noqa: N801
    instances: ClassVar[list[pipeline]] = []
    timeout = False
    #: frames were exposed this long before wait_for_frames hands them over (s)
    latency_s = 0.0
    #: wait_for_frames blocks this long before answering (a hung USB camera), GIL released
    hang_s = 0.0
    has_global_time = True

    def __init__(self) -> None:
        self.config: config | None = None
        self.stopped = False
        self.sensors = [Sensor(pipeline.has_global_time), Sensor(pipeline.has_global_time)]
        pipeline.instances.append(self)

    def start(self, cfg: config):
        self.config = cfg
        device = SimpleNamespace(
            first_depth_sensor=lambda: self.sensors[0], query_sensors=lambda: list(self.sensors)
        )
        return SimpleNamespace(get_device=lambda: device)

    def wait_for_frames(self, timeout_ms: int = 5000) -> FrameSet:
        if pipeline.hang_s:
            threading.Event().wait(pipeline.hang_s)  # blocks without the GIL, as the SDK does
        if pipeline.timeout:
            raise RuntimeError(f"Frame didn't arrive within {timeout_ms}")
        (_, w, h, _, _) = next(s for s in self.config.streams if s[0] == stream.color)
        color = np.zeros((h, w, 3), np.uint8)
        color[..., 2] = 200
        depth = np.full((h // 2, w // 2), 1234, np.uint16)  # the depth sensor's own (coarser) grid
        depth[0, 0] = 0
        if all(s.options.get(option.global_time_enabled) == 1.0 for s in self.sensors):
            ts, domain = (time.time() - pipeline.latency_s) * 1000.0, timestamp_domain.global_time
        else:
            ts, domain = 123456.0, timestamp_domain.hardware_clock  # the camera's own clock
        return FrameSet(
            Frame(color, Intrinsics(w, h), ts, domain),
            Frame(depth, Intrinsics(w // 2, h // 2), ts, domain),
        )

    def stop(self) -> None:
        self.stopped = True


class Device:
    def __init__(self, serial: str) -> None:
        self.serial = serial

    def get_info(self, info) -> str:
        return self.serial


@pytest.fixture
def rs(monkeypatch: pytest.MonkeyPatch) -> types.ModuleType:
    mod = types.ModuleType("pyrealsense2")
    mod.stream, mod.format, mod.distortion, mod.camera_info = (
        stream,
        format,
        distortion,
        camera_info,
    )
    mod.timestamp_domain, mod.option = timestamp_domain, option
    mod.align, mod.config, mod.pipeline, mod.intrinsics = align, config, pipeline, Intrinsics
    mod.devices = [Device("f1230450")]
    mod.context = lambda: SimpleNamespace(query_devices=lambda: list(mod.devices))
    monkeypatch.setitem(sys.modules, "pyrealsense2", mod)
    pipeline.instances.clear()
    pipeline.timeout = False
    pipeline.latency_s = pipeline.hang_s = 0.0
    pipeline.has_global_time = True
    align.targets.clear()
    return mod


def _section(**kw) -> SimpleNamespace:
    d = {"serial": None, "width": 640, "height": 480, "fps": 30}
    d.update(kw)
    return SimpleNamespace(**d)


def test_aligned_colour_depth_and_intrinsics(rs) -> None:
    cam = realsense.open_rgbd(_section(), SimpleNamespace(name="rgbd"))
    assert isinstance(cam, RgbdCamera)
    try:
        (p,) = pipeline.instances
        assert p.config.streams == [
            (stream.depth, 640, 480, format.z16, 30),
            (stream.color, 640, 480, format.bgr8, 30),
        ]
        assert align.targets == [stream.color]
        f = cam.read(timeout_s=1.0)
        assert f.color_bgr.shape == (480, 640, 3) and f.color_bgr.dtype == np.uint8
        assert f.depth_m.shape == (480, 640) and f.depth_m.dtype == np.float32
        assert f.depth_m[0, 0] == 0.0  # no depth stays 0
        assert f.depth_m[100, 100] == pytest.approx(1.234)  # mm counts → metres
        assert f.intrinsics.K[0, 0] == pytest.approx(615.0)
        assert f.intrinsics.K[1, 2] == pytest.approx(241.0)
        assert (f.intrinsics.width, f.intrinsics.height) == (640, 480)
        assert f.intrinsics.dist.size == 0
    finally:
        cam.close()
    assert p.stopped


def test_serial_selection_and_errors(rs) -> None:
    cam = realsense.open_rgbd(_section(serial="f1230450"), None)
    assert pipeline.instances[-1].config.device == "f1230450"
    cam.close()
    with pytest.raises(HardwareError, match="serial 999 not connected"):
        realsense.open_rgbd(_section(serial="999"), None)
    rs.devices = []
    with pytest.raises(HardwareError, match="no camera connected"):
        realsense.open_rgbd(_section(), None)


def test_frame_timeout_is_a_hardware_error(rs) -> None:
    cam = realsense.open_rgbd(_section(), None)
    pipeline.timeout = True
    with pytest.raises(HardwareError, match="no RealSense frame within 0.5 s"):
        cam.read(timeout_s=0.5)
    cam.close()


def test_distortion_models() -> None:
    i = Intrinsics(640, 480, distortion.brown_conrady, (0.1, -0.05, 0.001, 0.002, 0.01))
    cam = realsense.camera_from_intrinsics(i)
    assert np.allclose(cam.dist, [0.1, -0.05, 0.001, 0.002, 0.01])
    with pytest.raises(HardwareError, match="kannala_brandt4 is not supported"):
        realsense.camera_from_intrinsics(
            Intrinsics(640, 480, distortion.kannala_brandt4, (0.1, 0, 0, 0, 0))
        )


def test_missing_pyrealsense2_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    with pytest.raises(
        HardwareError, match=r"^the RealSense backend needs pyrealsense2.*flamectl\[realsense\]"
    ):
        realsense.open_rgbd(_section(), None)


def test_frames_carry_their_own_global_timestamp(rs) -> None:
    """Stamped with the frame's capture time, not the host's receipt (issue #18)."""
    pipeline.latency_s = 0.25  # exposed 250 ms before the host got it
    cam = realsense.open_rgbd(_section(), None)
    try:
        p = pipeline.instances[-1]
        assert all(s.options[option.global_time_enabled] == 1.0 for s in p.sensors)
        f = cam.read(timeout_s=1.0)
        received = time.monotonic()
        assert received - f.t == pytest.approx(0.25, abs=0.05)
    finally:
        cam.close()


def test_frames_without_global_time_are_refused(rs) -> None:
    pipeline.has_global_time = False
    with pytest.raises(HardwareError, match="hardware clock, not global time"):
        realsense.open_rgbd(_section(), None)


def test_a_hung_wait_for_frames_cannot_stall_the_caller(rs) -> None:
    """wait_for_frames blocked in the driver: read() gives up within its timeout + margin while
    other threads (the safety loop) keep running."""
    cam = realsense.open_rgbd(_section(), None)
    ticks: list[float] = []
    stop = threading.Event()

    def loop() -> None:
        while not stop.is_set():
            ticks.append(time.monotonic())
            time.sleep(0.01)

    ticker = threading.Thread(target=loop, daemon=True)
    ticker.start()
    try:
        pipeline.hang_s = 3.0
        t0 = time.monotonic()
        with pytest.raises(HardwareError, match=r"within 0.3 s .*abandoned"):
            cam.read(timeout_s=0.3)
        took = time.monotonic() - t0
        assert took < 0.3 + realsense.WAIT_MARGIN_S + 0.3
        with pytest.raises(HardwareError, match="still blocked"):
            cam.read(timeout_s=0.3)  # the stuck wait is not stacked on
        gaps = np.diff([t for t in ticks if t >= t0])
        assert gaps.size > 10 and gaps.max() < 0.2  # nobody else was stalled
    finally:
        stop.set()
        pipeline.hang_s = 0.0
        cam.close()
