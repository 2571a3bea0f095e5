"""RealSense backend against a fake ``pyrealsense2`` module with the real API surface."""

from __future__ import annotations

import enum
import sys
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


class Intrinsics:
    def __init__(
        self, w: int, h: int, model=distortion.inverse_brown_conrady, coeffs=(0, 0, 0, 0, 0)
    ) -> None:
        self.width, self.height = w, h
        self.fx, self.fy, self.ppx, self.ppy = 615.0, 615.5, w / 2 - 0.5, h / 2 + 1.0
        self.model, self.coeffs = model, list(coeffs)


class Frame:
    def __init__(self, data: np.ndarray, intr: Intrinsics) -> None:
        self._data, self._intr = data, intr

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
        return FrameSet(
            frames.color, Frame(np.ascontiguousarray(d[rows][:, cols]), frames.color._intr), True
        )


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

    def __init__(self) -> None:
        self.config: config | None = None
        self.stopped = False
        pipeline.instances.append(self)

    def start(self, cfg: config):
        self.config = cfg
        sensor = SimpleNamespace(get_depth_scale=lambda: 0.001)
        return SimpleNamespace(
            get_device=lambda: SimpleNamespace(first_depth_sensor=lambda: sensor)
        )

    def wait_for_frames(self, timeout_ms: int = 5000) -> FrameSet:
        if pipeline.timeout:
            raise RuntimeError(f"Frame didn't arrive within {timeout_ms}")
        (_, w, h, _, _) = next(s for s in self.config.streams if s[0] == stream.color)
        color = np.zeros((h, w, 3), np.uint8)
        color[..., 2] = 200
        depth = np.full((h // 2, w // 2), 1234, np.uint16)  # the depth sensor's own (coarser) grid
        depth[0, 0] = 0
        return FrameSet(Frame(color, Intrinsics(w, h)), Frame(depth, Intrinsics(w // 2, h // 2)))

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
    mod.align, mod.config, mod.pipeline, mod.intrinsics = align, config, pipeline, Intrinsics
    mod.devices = [Device("f1230450")]
    mod.context = lambda: SimpleNamespace(query_devices=lambda: list(mod.devices))
    monkeypatch.setitem(sys.modules, "pyrealsense2", mod)
    pipeline.instances.clear()
    pipeline.timeout = False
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
