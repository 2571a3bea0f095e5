"""Lepton backend: counts → Kelvin, Y16 setup order, FFC stall detection, with a fake capture."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from flamectl.errors import HardwareError
from flamectl.geometry.camera import PinholeCamera
from flamectl.hardware.interfaces import ThermalCamera
from flamectl.hardware.real import lepton

pytestmark = pytest.mark.timeout(60)

K = np.array([[147.3, 0, 79.5], [0, 147.3, 59.5], [0, 0, 1.0]])
INTR = PinholeCamera(K, np.zeros(5), 160, 120, "cam0")


def _frame(value: int, rng: np.random.Generator | None = None) -> np.ndarray:
    f = np.full((120, 160), value, dtype=np.uint16)
    if rng is not None:
        f += rng.integers(0, 20, f.shape, dtype=np.uint16)
    return f


class FakeCapture:
    """cv2.VideoCapture-like: ``read()`` returns scripted frames at a fixed period.

    As OpenCV's V4L2 backend does, ``read()`` blocks the calling thread without holding the GIL
    (``cv2_util.hpp`` ``ERRWRAP2``/``PyAllowThreads``; here ``Event.wait``/``time.sleep``) and
    returns ``(False, None)`` when no frame comes.
    """

    def __init__(
        self, frames: list[np.ndarray | None], period_s: float = 0.02, gap_s: float = 0.6
    ) -> None:
        self.frames = list(frames)
        self.period_s = period_s
        self.gap_s = gap_s
        self.props: list[tuple[int, float]] = []
        self.released = threading.Event()
        self.delivered = 0

    def set(self, prop: int, value: float) -> bool:
        self.props.append((prop, value))
        return True

    def read(self):
        if self.released.wait(self.period_s):
            return False, None
        if not self.frames:  # the stream stopped ("fail": and the device went away)
            return False, None
        f = self.frames.pop(0)
        if f is None:  # a gap: no frame for a while (a read blocked in the driver)
            time.sleep(self.gap_s)
            return self.read()
        self.delivered += 1
        return True, f

    def release(self) -> None:
        self.released.set()


def test_counts_to_kelvin_high_and_low_gain() -> None:
    counts = np.array([[29315, 30000], [0, 65535]], dtype=np.uint16)
    k = lepton.counts_to_kelvin(counts)
    assert k.dtype == np.float32
    assert np.allclose(k, [[293.15, 300.0], [0.0, 655.35]], atol=1e-3)
    low = lepton.counts_to_kelvin(np.array([2931, 10000], dtype=np.uint16), low_gain=True)
    assert np.allclose(low, [293.1, 1000.0], atol=1e-3)


def test_y16_requested_before_rgb_conversion_is_turned_off() -> None:
    cap = FakeCapture([])
    lepton.configure_y16(cap)
    assert cap.props == [
        (cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*"Y16 ")),
        (cv2.CAP_PROP_CONVERT_RGB, 0),
    ]
    cap.release()


def test_frame_buffers_are_reinterpreted_as_y16() -> None:
    f = (np.arange(120 * 160, dtype=np.uint32) % 65536).astype(np.uint16).reshape(120, 160)
    raw = np.frombuffer(f.astype("<u2").tobytes(), dtype=np.uint8).reshape(1, -1)
    assert np.array_equal(lepton.as_y16(raw), f)
    assert np.array_equal(lepton.as_y16(f.reshape(-1)), f)
    with pytest.raises(HardwareError, match="8-bit colour"):
        lepton.as_y16(np.zeros((120, 160, 3), np.uint8))
    with pytest.raises(HardwareError, match="Y16 frame has"):
        lepton.as_y16(np.zeros((60, 80), np.uint16))


def test_stall_detector_on_virtual_time() -> None:
    det = lepton.StallDetector(stall_s=0.5)
    a, b = _frame(30000), _frame(30001)
    t = 0.0
    assert det.update(a, t) is False
    flags = []
    for _ in range(9):  # ~1 s frozen at 9 Hz
        t += 1 / 9
        flags.append(det.update(a, t))
    assert flags[:4] == [False] * 4  # < 0.5 s: could be a duplicate frame
    assert all(flags[5:])  # > 0.5 s frozen: FFC
    assert det.update(b, t + 0.1) is False  # the stream moves again
    det.forced_until = t + 1.0  # after run_ffc, identical frames are flagged at once
    assert det.update(b, t + 0.2) is True


def test_camera_reads_converts_and_flags_the_ffc_stall(rng: np.random.Generator) -> None:
    moving = [_frame(29315, rng) for _ in range(8)]
    frozen = [moving[-1].copy() for _ in range(30)]  # 0.6 s at 20 ms
    after = [_frame(30000, rng) for _ in range(5)]
    cap = FakeCapture(moving + frozen + after)
    cam = lepton.LeptonCamera("cam0", cap, INTR, device="fake", ffc_stall_s=0.3)
    assert isinstance(cam, ThermalCamera)
    frames = []
    try:
        while cap.frames or len(frames) < 5:
            frames.append(cam.read(timeout_s=1.0))
            if len(frames) > 200:
                break
    finally:
        cam.close()
    assert cam.intrinsics is INTR
    assert frames[0].temp_K.shape == (120, 160)
    assert 293.1 < float(frames[0].temp_K.mean()) < 293.4
    seqs = [f.seq for f in frames]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert not frames[0].ffc_in_progress
    for f in frames:  # only copies of the frozen image are ever flagged
        if f.ffc_in_progress:
            assert np.array_equal(np.rint(f.temp_K / 0.01).astype(np.uint16), moving[-1])
    assert any(f.ffc_in_progress for f in frames)  # the frozen stretch was flagged
    last = frames[-1]
    assert not last.ffc_in_progress and float(last.temp_K.mean()) > 299.9


def test_read_timeout_during_a_stall_is_reported() -> None:
    cap = FakeCapture([_frame(30000), None, _frame(30002)], gap_s=1.5)
    cam = lepton.LeptonCamera("cam1", cap, INTR, device="fake")
    try:
        assert cam.read(timeout_s=1.0).temp_K[0, 0] == pytest.approx(300.0)
        with pytest.raises(HardwareError, match="no new frame for .* FFC stalls the Lepton"):
            cam.read(timeout_s=0.2)
        assert cam.read(timeout_s=3.0).temp_K[0, 0] == pytest.approx(300.02)  # and it recovers
    finally:
        cam.close()


def test_telemetry_ffc_states_and_frame_counter() -> None:
    def with_footer(value: int, ffc_state: int, counter: int) -> np.ndarray:
        f = np.zeros((122, 160), np.uint16)
        f[:120] = value
        f[120, 3] = (ffc_state << 4) | 0x0008
        f[120, 20], f[120, 21] = counter & 0xFFFF, counter >> 16
        return f

    frames = [
        with_footer(30000, 1, 70000),
        with_footer(30001, 2, 70001),
        with_footer(30002, 3, 70002),
    ]
    cam = lepton.LeptonCamera("cam0", FakeCapture(frames), INTR, telemetry="footer")
    try:
        got = [cam.read(timeout_s=1.0) for _ in range(3)]
    finally:
        cam.close()
    assert [(f.ffc_imminent, f.ffc_in_progress) for f in got] == [
        (True, False),
        (False, True),
        (False, False),
    ]
    assert [f.seq for f in got] == [70000, 70001, 70002]
    assert got[0].temp_K.shape == (120, 160)


def test_run_ffc_sends_sys_run_ffc_to_the_extension_unit(tmp_path: Path) -> None:
    calls = []
    cam = lepton.LeptonCamera(
        "cam0",
        FakeCapture([]),
        INTR,
        device="/dev/video9",
        run_command=lambda d, c: calls.append((d, c)),
    )
    cam.run_ffc()
    cam.close()
    assert calls == [("/dev/video9", 0x0242)]

    seen = {}

    def fake_ioctl(fd: int, request: int, query) -> int:
        seen.update(
            request=request,
            unit=query.unit,
            selector=query.selector,
            query=query.query,
            size=query.size,
            data=query.data[0],
        )
        return 0

    dev = tmp_path / "video9"
    dev.write_bytes(b"")
    lepton.lepton_run_command(str(dev), lepton.LEP_CID_SYS_RUN_FFC, ioctl=fake_ioctl)
    assert seen == {
        "request": 0xC0107521,
        "unit": 6,
        "selector": 17,
        "query": 0x01,
        "size": 1,
        "data": 17,
    }


def test_vanished_camera_is_reported(tmp_path: Path) -> None:
    dev = tmp_path / "video0"
    dev.write_bytes(b"")
    cap = FakeCapture([_frame(30000)])
    cam = lepton.LeptonCamera("cam0", cap, INTR, device=str(dev))
    cam.device = "/dev/flamectl-test-video-gone"  # the node disappeared
    try:
        cam.read(timeout_s=1.0)
        with pytest.raises(HardwareError, match="vanished"):
            cam.read(timeout_s=1.0)
    finally:
        cam.close()


def test_missing_device_is_one_line_before_opencv_is_touched(tmp_path: Path) -> None:
    section = SimpleNamespace(
        device="/dev/video_nope", calibration=tmp_path / "none.yaml", low_gain=False
    )
    t0 = time.monotonic()
    with pytest.raises(HardwareError, match=r"^Lepton /dev/video_nope \(cam0\) not found"):
        lepton.open_thermal(section, SimpleNamespace(name="cam0"))
    assert time.monotonic() - t0 < 0.5
    with pytest.raises(HardwareError, match="needs 'device'"):
        lepton.open_thermal(SimpleNamespace(device=None), SimpleNamespace(name="cam1"))


# -- TLinear over the RAD extension unit --------------------------------------------------------


class FakePureThermal:
    """The PureThermal firmware's RAD extension unit behind Linux's ``UVCIOC_CTRL_QUERY`` ioctl.

    As ``purethermal1-firmware`` ``Src/usbd_uvc_lepton_xu.c`` does: control selector ``cs`` of unit
    5 (RAD) is SDK command ``RAD base + ((cs - 1) << 2)``; unit 5 + 0x10 starts
    ``WINDOWS_MAX_CONTROLS`` (31) controls later; TLinear attributes are 4-byte little-endian enums
    (``getAttributeLen_RAD``). ``unit5_controls``: how many controls unit 5 declares (47 or 48 in
    the firmware's descriptors — so TLinear, at cs 49-51, is reachable only through the second unit
    there, and a driver refuses the first with ENOENT).
    """

    def __init__(self, enabled: int = 1, resolution: int = 1, auto: int = 0, unit5_controls=48):
        self.attrs = {0xC0: enabled, 0xC4: resolution, 0xC8: auto}
        self.unit5_controls = unit5_controls
        self.log: list[tuple[int, int, int]] = []

    def __call__(self, fd: int, request: int, query) -> int:
        import errno

        assert request == lepton.UVCIOC_CTRL_QUERY
        self.log.append((query.unit, query.selector, query.query))
        if query.unit == 5 and query.selector <= self.unit5_controls:
            offset = (query.selector - 1) << 2
        elif query.unit == 5 + 0x10:
            offset = (query.selector - 1 + 31) << 2
        else:
            raise OSError(errno.ENOENT, "No such file or directory")
        if offset not in self.attrs or query.size != 4:
            raise OSError(errno.EINVAL, "Invalid argument")
        if query.query == lepton.UVC_GET_CUR:
            for i, b in enumerate(self.attrs[offset].to_bytes(4, "little")):
                query.data[i] = b
        elif query.query == lepton.UVC_SET_CUR:
            self.attrs[offset] = int.from_bytes(bytes(query.data[i] for i in range(4)), "little")
        else:
            raise OSError(errno.EINVAL, "Invalid argument")
        return 0


@pytest.fixture
def device_node(tmp_path: Path) -> str:
    dev = tmp_path / "video0"
    dev.write_bytes(b"")
    return str(dev)


def test_tlinear_is_read_over_the_rad_unit(device_node: str) -> None:
    fake = FakePureThermal(resolution=0)
    st = lepton.read_tlinear(device_node, ioctl=fake)
    assert st == lepton.TLinearState(enabled=True, resolution_K=0.1, auto_resolution=False)
    # the first unit knows 48 controls: TLinear came through the second unit (0x15, cs 18-20)
    assert (0x15, 18, lepton.UVC_GET_CUR) in fake.log and (5, 49, lepton.UVC_GET_CUR) in fake.log
    wide = FakePureThermal(unit5_controls=64)
    assert lepton.read_tlinear(device_node, ioctl=wide).resolution_K == 0.01
    assert all(unit == 5 for unit, _, _ in wide.log)


def test_tlinear_set_writes_then_reads_back(device_node: str) -> None:
    fake = FakePureThermal(enabled=0, resolution=0, auto=1)
    st = lepton.set_tlinear(device_node, 0.01, ioctl=fake)
    assert st == lepton.TLinearState(enabled=True, resolution_K=0.01, auto_resolution=False)
    assert fake.attrs == {0xC0: 1, 0xC4: 1, 0xC8: 0}


def _open_with(
    monkeypatch: pytest.MonkeyPatch, device_node: str, fake: FakePureThermal, **section
) -> lepton.LeptonCamera:
    import fcntl

    repo = Path(__file__).resolve().parents[3]
    monkeypatch.setattr(fcntl, "ioctl", fake)
    monkeypatch.setattr(lepton, "open_v4l2_y16", lambda device: FakeCapture([_frame(3000)] * 50))
    fields = {
        "device": device_node,
        "calibration": repo / "calib" / "sim" / "cam0.yaml",
        "low_gain": False,
        "frame_timeout_s": 1.0,
    }
    fields.update(section)
    return lepton.open_thermal(SimpleNamespace(**fields), SimpleNamespace(name="cam0"))


def test_a_camera_at_another_scale_than_the_config_is_refused(
    monkeypatch: pytest.MonkeyPatch, device_node: str
) -> None:
    """0.1 K per count read as 0.01 K would be a silent 10x temperature error (issue #18)."""
    with pytest.raises(HardwareError, match=r"0\.1 K per count .* 0\.01 K .*10x") as exc:
        _open_with(monkeypatch, device_node, FakePureThermal(resolution=0))
    assert "\n" not in str(exc.value) and "cameras.cam0" in str(exc.value)
    with pytest.raises(HardwareError, match="TLinear is off"):
        _open_with(monkeypatch, device_node, FakePureThermal(enabled=0))
    with pytest.raises(HardwareError, match="auto-resolution is on"):
        _open_with(monkeypatch, device_node, FakePureThermal(auto=1))


def test_tlinear_set_from_the_config_and_counts_use_the_camera_scale(
    monkeypatch: pytest.MonkeyPatch, device_node: str
) -> None:
    fake = FakePureThermal(resolution=1)
    cam = _open_with(monkeypatch, device_node, fake, low_gain=True, tlinear="set")
    try:
        assert fake.attrs[0xC4] == lepton.LEP_RAD_RESOLUTION_0_1
        assert cam.scale_K == 0.1
        assert float(cam.read(1.0).temp_K.mean()) == pytest.approx(300.0)  # 3000 counts x 0.1 K
    finally:
        cam.close()
    cam = _open_with(monkeypatch, device_node, FakePureThermal())
    try:
        assert float(cam.read(1.0).temp_K.mean()) == pytest.approx(30.0)  # 3000 x 0.01 K
    finally:
        cam.close()
