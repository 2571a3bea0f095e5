"""FLIR Lepton 3.5 on a PureThermal UVC board, through OpenCV's V4L2 backend.

Capture: ``cv2.VideoCapture(device, cv2.CAP_V4L2)``, then **first** request the ``Y16`` pixel format
(``CAP_PROP_FOURCC``) and **then** turn OpenCV's RGB conversion off (``CAP_PROP_CONVERT_RGB = 0``) —
in the other order OpenCV converts to 8-bit BGR and the radiometric counts are lost. Frames are then
(120, 160) uint16 (or a flat byte buffer, which is reinterpreted).

Counts → Kelvin: TLinear radiometric output at the resolution the camera itself reports. TLinear
enable, resolution (0.1 or 0.01 K per count) and auto-resolution are RAD-module settings separate
from the gain mode, so at open flamectl reads them over the PureThermal RAD extension unit (and, with
``cameras.camN.tlinear: set``, writes TLinear on, auto-resolution off and the resolution the config
implies — 0.1 K with ``low_gain``, else 0.01 K — then reads them back). It refuses to open a camera
whose TLinear is off, auto-ranging, or at a scale that disagrees with the config's (a silent 10×
temperature error otherwise): one line naming the camera and the setting.

The Lepton SDK command ids are ``LEPTON_RAD.h``'s (``LEP_CID_RAD_TLINEAR_ENABLE_STATE`` = RAD base +
0xC0, ``..._RESOLUTION`` + 0xC4, ``..._AUTO_RESOLUTION`` + 0xC8; ``LEP_RAD_RESOLUTION_0_1`` = 0,
``LEP_RAD_RESOLUTION_0_01`` = 1; 32-bit enums). The PureThermal firmware maps a UVC extension unit
per SDK module (``purethermal1-firmware`` ``Inc/usbd_uvc.h`` ``VC_TERMINAL_ID``: AGC 3, OEM 4, RAD 5,
SYS 6, VID 7; controls above 31 also on unit + 0x10, ``WINDOWS_MAX_CONTROLS``) and a control selector
``cs`` to the SDK command ``module base + ((cs - 1) << 2)`` (``Src/usbd_uvc_if.c`` /
``Src/usbd_uvc_lepton_xu.c`` ``VC_LEP_GetAttribute``; GetThermal computes ``cs`` the same way).

Blocking reads: ``cv2.VideoCapture.read`` runs in the grabber thread only. OpenCV's Python binding
releases the GIL around every wrapped call (``modules/python/src2/cv2_util.hpp``: ``ERRWRAP2`` holds
a ``PyAllowThreads``), so a read stuck in the V4L2 driver stalls that thread alone: :meth:`read`
waits on a condition with its timeout and raises; :meth:`close` abandons a grabber that does not
return.

Flat-field correction: the Lepton's shutter closes for an automatic FFC roughly every 3 minutes and
the stream freezes (identical frames) or stops for about a second. A grabber thread reads frames
continuously; a frame bit-identical to its predecessor for longer than ``ffc_stall_s`` (default
0.5 s), or right after :meth:`LeptonCamera.run_ffc`, is flagged ``ffc_in_progress``; a read that
times out while the stream is stalled says so in its HardwareError. With the telemetry rows enabled
(``telemetry: header|footer``) the camera's own FFC state (imminent / in progress) is used as well.

:meth:`LeptonCamera.run_ffc` sends the Lepton SDK command ``SYS RUN FFC`` (0x0242) to the PureThermal
firmware's SYS extension unit (id 6, control 17) through the Linux ``UVCIOC_CTRL_QUERY`` ioctl.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import logging
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import HardwareError
from flamectl.hardware.interfaces import ThermalFrame
from flamectl.io.calibfile import load_calibration

log = logging.getLogger(__name__)

WIDTH, HEIGHT = 160, 120
K_PER_COUNT_HIGH_GAIN = 0.01
K_PER_COUNT_LOW_GAIN = 0.1

# Lepton telemetry row A (16-bit words): status bits at words 3-4 (LSW first), FFC state in bits 4-5;
# frame counter at words 20-21 (LSW first).
FFC_STATE_IMMINENT = 1
FFC_STATE_IN_PROGRESS = 2

# PureThermal UVC extension units per Lepton SDK module; run commands write one byte.
PT_XU_RAD = 5
PT_XU_SYS = 6
PT_XU_SECOND_OFFSET = 0x10  # the same module's controls above WINDOWS_MAX_CONTROLS
WINDOWS_MAX_CONTROLS = 31
LEP_CID_SYS_RUN_FFC = 0x0242
LEP_RAD_MODULE_BASE = 0x4E00  # 0x0E00 with the SDK's OEM bit
LEP_CID_RAD_TLINEAR_ENABLE_STATE = LEP_RAD_MODULE_BASE + 0x00C0
LEP_CID_RAD_TLINEAR_RESOLUTION = LEP_RAD_MODULE_BASE + 0x00C4
LEP_CID_RAD_TLINEAR_AUTO_RESOLUTION = LEP_RAD_MODULE_BASE + 0x00C8
LEP_RAD_RESOLUTION_0_1 = 0
LEP_RAD_RESOLUTION_0_01 = 1
RESOLUTION_K = {LEP_RAD_RESOLUTION_0_1: 0.1, LEP_RAD_RESOLUTION_0_01: 0.01}
UVC_SET_CUR = 0x01
UVC_GET_CUR = 0x81


def expected_scale_K(low_gain: bool) -> float:
    """The Kelvin per count the config implies: 0.1 in low gain, else 0.01."""
    return K_PER_COUNT_LOW_GAIN if low_gain else K_PER_COUNT_HIGH_GAIN


def counts_to_kelvin(
    counts: NDArray[np.uint16], low_gain: bool = False, scale_K: float | None = None
) -> NDArray[np.float32]:
    """TLinear counts → Kelvin at ``scale_K`` per count (default: the gain mode's usual one)."""
    scale = expected_scale_K(low_gain) if scale_K is None else scale_K
    return (np.asarray(counts, dtype=np.float32) * np.float32(scale)).astype(np.float32)


def as_y16(
    frame: Any, width: int = WIDTH, height: int = HEIGHT, telemetry_rows: int = 0
) -> NDArray[np.uint16]:
    """A captured frame as (height + telemetry_rows, width) uint16, whatever buffer shape V4L2 gave."""
    a = np.asarray(frame)
    rows = height + telemetry_rows
    if a.dtype == np.uint16:
        if a.size != rows * width:
            msg = f"Y16 frame has {a.size} pixels, expected {rows}x{width} (is the camera in Y16 mode?)"
            raise HardwareError(msg)
        return a.reshape(rows, width)
    if a.dtype == np.uint8 and a.size == 2 * rows * width:
        return np.frombuffer(np.ascontiguousarray(a).tobytes(), dtype="<u2").reshape(rows, width)
    if a.ndim == 3 and a.shape[2] == 3:
        msg = "Lepton delivered 8-bit colour, not Y16 (the format must be set before CONVERT_RGB is turned off)"
        raise HardwareError(msg)
    msg = f"unexpected Lepton frame: dtype {a.dtype}, shape {a.shape}"
    raise HardwareError(msg)


def split_telemetry(
    raw: NDArray[np.uint16], telemetry: str
) -> tuple[NDArray[np.uint16], NDArray[np.uint16] | None]:
    """(image, telemetry row A or None) of a frame with 0 or 2 telemetry rows."""
    if telemetry == "header":
        return raw[2:], raw[0]
    if telemetry == "footer":
        return raw[:-2], raw[-2]
    return raw, None


def telemetry_ffc_state(row_a: NDArray[np.uint16]) -> int:
    """The FFC state (0 never, 1 imminent, 2 in progress, 3 complete) in telemetry row A."""
    status = int(row_a[3]) | (int(row_a[4]) << 16)
    return (status >> 4) & 0x3


def telemetry_frame_counter(row_a: NDArray[np.uint16]) -> int:
    return int(row_a[20]) | (int(row_a[21]) << 16)


class StallDetector:
    """Flags a frozen stream: frames bit-identical to their predecessor for longer than ``stall_s``."""

    def __init__(self, stall_s: float = 0.5) -> None:
        self.stall_s = stall_s
        self._last: NDArray[np.uint16] | None = None
        self.last_change_t: float | None = None
        self.forced_until = -np.inf  # after run_ffc: flag identical frames at once

    def update(self, counts: NDArray[np.uint16], t: float) -> bool:
        """Feed a frame captured at ``t``; True if it belongs to a stall (FFC)."""
        same = self._last is not None and np.array_equal(counts, self._last)
        if not same or self.last_change_t is None:
            self._last = counts.copy()
            self.last_change_t = t
            return False
        frozen_for = t - self.last_change_t
        return frozen_for > self.stall_s or t < self.forced_until

    def frozen_for(self, now: float) -> float:
        return 0.0 if self.last_change_t is None else max(0.0, now - self.last_change_t)


class _UvcXuControlQuery(ctypes.Structure):
    _fields_ = [
        ("unit", ctypes.c_uint8),
        ("selector", ctypes.c_uint8),
        ("query", ctypes.c_uint8),
        ("size", ctypes.c_uint16),
        ("data", ctypes.POINTER(ctypes.c_uint8)),
    ]


def _iowr(type_char: str, nr: int, size: int) -> int:
    return (3 << 30) | (size << 16) | (ord(type_char) << 8) | nr


UVCIOC_CTRL_QUERY = _iowr("u", 0x21, ctypes.sizeof(_UvcXuControlQuery))


def lepton_run_command(
    device: str, command_id: int, unit: int = PT_XU_SYS, ioctl: Callable[..., Any] | None = None
) -> None:
    """Run a Lepton SDK command through the PureThermal extension unit (as GetThermal does)."""
    selector = ((command_id & 0x00FF) >> 2) + 1
    buf = (ctypes.c_uint8 * 1)(selector)
    query = _UvcXuControlQuery(
        unit, selector, UVC_SET_CUR, 1, ctypes.cast(buf, ctypes.POINTER(ctypes.c_uint8))
    )
    with _control_fd(device) as fd:
        try:
            (ioctl or fcntl.ioctl)(fd, UVCIOC_CTRL_QUERY, query)
        except OSError as err:
            msg = f"Lepton {device}: command 0x{command_id:04x} refused ({err.strerror}; PureThermal firmware?)"
            raise HardwareError(msg) from err


@contextlib.contextmanager
def _control_fd(device: str) -> Any:
    try:
        fd = os.open(device, os.O_RDWR)
    except OSError as err:
        msg = f"Lepton {device}: cannot open for control: {err.strerror}"
        raise HardwareError(msg) from err
    try:
        yield fd
    finally:
        os.close(fd)


def _xu_addresses(command_id: int, unit: int) -> list[tuple[int, int]]:
    """(unit, selector) pairs that reach an SDK attribute: the module's unit, then its second one."""
    selector = ((command_id & 0x00FF) >> 2) + 1
    out = [(unit, selector)]
    if selector > WINDOWS_MAX_CONTROLS:
        out.append((unit + PT_XU_SECOND_OFFSET, selector - WINDOWS_MAX_CONTROLS))
    return out


def _xu_attribute(
    device: str,
    command_id: int,
    unit: int,
    query_code: int,
    value: int | None = None,
    ioctl: Callable[..., Any] | None = None,
) -> int:
    """GET_CUR (``value`` None) or SET_CUR of a 32-bit Lepton SDK attribute; returns its value."""
    buf = (ctypes.c_uint8 * 4)(*(int(value or 0) & 0xFFFFFFFF).to_bytes(4, "little"))
    errors: list[str] = []
    with _control_fd(device) as fd:
        for xu, selector in _xu_addresses(command_id, unit):
            query = _UvcXuControlQuery(
                xu, selector, query_code, 4, ctypes.cast(buf, ctypes.POINTER(ctypes.c_uint8))
            )
            try:
                (ioctl or fcntl.ioctl)(fd, UVCIOC_CTRL_QUERY, query)
            except OSError as err:
                errors.append(f"unit {xu} control {selector}: {err.strerror}")
                continue
            return int.from_bytes(bytes(buf), "little")
    what = "read" if query_code == UVC_GET_CUR else "write"
    msg = (
        f"Lepton {device}: cannot {what} SDK attribute 0x{command_id:04x} "
        f"({'; '.join(errors)}; PureThermal firmware with the RAD extension unit?)"
    )
    raise HardwareError(msg)


@dataclass(frozen=True)
class TLinearState:
    """The RAD module's TLinear settings as the camera reports them."""

    enabled: bool
    resolution_K: float  # Kelvin per count
    auto_resolution: bool


def read_tlinear(device: str, ioctl: Callable[..., Any] | None = None) -> TLinearState:
    """TLinear enable, resolution and auto-resolution, read over the RAD extension unit."""

    def get(cid: int) -> int:
        return _xu_attribute(device, cid, PT_XU_RAD, UVC_GET_CUR, ioctl=ioctl)

    res = get(LEP_CID_RAD_TLINEAR_RESOLUTION)
    if res not in RESOLUTION_K:
        msg = f"Lepton {device}: unknown TLinear resolution code {res}"
        raise HardwareError(msg)
    return TLinearState(
        enabled=get(LEP_CID_RAD_TLINEAR_ENABLE_STATE) == 1,
        resolution_K=RESOLUTION_K[res],
        auto_resolution=get(LEP_CID_RAD_TLINEAR_AUTO_RESOLUTION) == 1,
    )


def set_tlinear(
    device: str, resolution_K: float, ioctl: Callable[..., Any] | None = None
) -> TLinearState:
    """TLinear on, auto-resolution off, ``resolution_K`` per count; returns what the camera reads back."""
    code = {v: k for k, v in RESOLUTION_K.items()}.get(resolution_K)
    if code is None:
        msg = f"Lepton {device}: TLinear resolution must be 0.1 or 0.01 K, not {resolution_K:g}"
        raise HardwareError(msg)
    for cid, value in (
        (LEP_CID_RAD_TLINEAR_ENABLE_STATE, 1),
        (LEP_CID_RAD_TLINEAR_AUTO_RESOLUTION, 0),
        (LEP_CID_RAD_TLINEAR_RESOLUTION, code),
    ):
        _xu_attribute(device, cid, PT_XU_RAD, UVC_SET_CUR, value, ioctl=ioctl)
    return read_tlinear(device, ioctl)


def check_tlinear(state: TLinearState, expected_K: float, where: str, setting: str) -> None:
    """HardwareError (one line) unless the camera's counts are Kelvin at ``expected_K`` per count."""
    fix = f"set {setting}.tlinear: set, or configure the camera"
    if not state.enabled:
        msg = f"{where}: TLinear is off, the counts are not Kelvin ({fix})"
        raise HardwareError(msg)
    if state.auto_resolution:
        msg = f"{where}: TLinear auto-resolution is on, the scale could change mid-stream ({fix})"
        raise HardwareError(msg)
    if not math.isclose(state.resolution_K, expected_K):
        msg = (
            f"{where}: the camera's TLinear resolution is {state.resolution_K:g} K per count but "
            f"the config's scale is {expected_K:g} K ({setting}.low_gain): refusing to record "
            f"{state.resolution_K / expected_K:g}x wrong temperatures ({fix})"
        )
        raise HardwareError(msg)


def open_v4l2_y16(device: str) -> Any:
    """OpenCV capture of ``device`` in Y16 with RGB conversion off (in that order)."""
    import cv2

    cap = cv2.VideoCapture(device, cv2.CAP_V4L2)
    if not cap.isOpened():
        cap.release()
        msg = f"Lepton {device}: V4L2 could not open it (busy, or not a capture device?)"
        raise HardwareError(msg)
    configure_y16(cap)
    # a stalled camera must not block the grabber (and close()) for V4L2's default 10 s
    if hasattr(cv2, "CAP_PROP_READ_TIMEOUT_MSEC"):
        cap.set(cv2.CAP_PROP_READ_TIMEOUT_MSEC, 1000)
    return cap


def configure_y16(cap: Any) -> None:
    """Request Y16, then turn RGB conversion off: the order matters."""
    import cv2

    if not cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*"Y16 ")):
        log.warning("Lepton: the driver did not accept FOURCC Y16")
    if not cap.set(cv2.CAP_PROP_CONVERT_RGB, 0):
        log.warning("Lepton: the driver did not accept CONVERT_RGB=0")


class LeptonCamera:
    """The :class:`~flamectl.hardware.interfaces.ThermalCamera` on a PureThermal/Lepton 3.5.

    ``capture`` is anything with OpenCV's ``read() -> (ok, frame)`` and ``release()``: a
    ``cv2.VideoCapture`` in production, a fake in the tests.
    """

    def __init__(
        self,
        name: str,
        capture: Any,
        intrinsics: Any,
        *,
        device: str = "",
        low_gain: bool = False,
        scale_K: float | None = None,
        telemetry: str = "off",
        ffc_stall_s: float = 0.5,
        ffc_duration_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        run_command: Callable[[str, int], None] = lepton_run_command,
    ) -> None:
        self.name = name
        self.device = device
        self._cap = capture
        self._intrinsics = intrinsics
        self.low_gain = low_gain
        #: Kelvin per count: the camera's TLinear resolution (read at open), else the gain's usual
        self.scale_K = expected_scale_K(low_gain) if scale_K is None else float(scale_K)
        self.telemetry = telemetry
        self.ffc_duration_s = ffc_duration_s
        self._now = clock
        self._run_command = run_command
        self._stall = StallDetector(ffc_stall_s)
        self._cond = threading.Condition()
        self._latest: ThermalFrame | None = None
        self._seq = 0
        self._last_read_seq = -1
        self._last_frame_t: float | None = None
        self._error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._grab, name=f"lepton-{name}", daemon=True)
        self._thread.start()

    @property
    def intrinsics(self) -> Any:
        return self._intrinsics

    # -- grabber thread ---------------------------------------------------------------------
    def _grab(self) -> None:
        rows = 2 if self.telemetry in ("header", "footer") else 0
        while not self._stop.is_set():
            try:
                ok, frame = self._cap.read()
            except Exception as err:
                self._fail(err)
                return
            if self._stop.is_set():
                return
            if not ok or frame is None:
                if self._cap_gone():
                    self._fail(HardwareError(f"Lepton {self.name} ({self.device}) vanished"))
                    return
                time.sleep(0.01)
                continue
            try:
                self._publish(as_y16(frame, telemetry_rows=rows))
            except HardwareError as err:
                self._fail(err)
                return

    def _cap_gone(self) -> bool:
        return (
            bool(self.device)
            and self.device.startswith("/dev/")
            and not os.path.exists(self.device)
        )

    def _fail(self, err: BaseException) -> None:
        with self._cond:
            self._error = err
            self._cond.notify_all()

    def _publish(self, raw: NDArray[np.uint16]) -> None:
        t = self._now()
        counts, row_a = split_telemetry(raw, self.telemetry)
        stalled = self._stall.update(counts, t)
        imminent = False
        if row_a is not None:
            state = telemetry_ffc_state(row_a)
            stalled = stalled or state == FFC_STATE_IN_PROGRESS
            imminent = state == FFC_STATE_IMMINENT
        with self._cond:
            self._seq += 1
            seq = telemetry_frame_counter(row_a) if row_a is not None else self._seq
            self._latest = ThermalFrame(
                temp_K=counts_to_kelvin(counts, scale_K=self.scale_K),
                t=t,
                seq=seq,
                ffc_in_progress=bool(stalled),
                ffc_imminent=imminent,
            )
            self._last_frame_t = t
            self._cond.notify_all()

    # -- the ThermalCamera interface -----------------------------------------------------------
    def read(self, timeout_s: float = 1.0) -> ThermalFrame:
        """The next new frame; HardwareError if none within ``timeout_s`` (an FFC stall is named)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                if self._error is not None:
                    err = self._error
                    if isinstance(err, HardwareError):
                        raise err
                    msg = f"Lepton {self.name} ({self.device}): capture failed: {err}"
                    raise HardwareError(msg) from err
                if self._latest is not None and self._seq != self._last_read_seq:
                    self._last_read_seq = self._seq
                    return self._latest
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(left)
            last_t = self._last_frame_t
        now = self._now()
        if last_t is None:
            msg = f"Lepton {self.name} ({self.device}): no frame within {timeout_s:g} s"
        else:
            frozen = self._stall.frozen_for(now)
            msg = (
                f"Lepton {self.name} ({self.device}): no new frame for {now - last_t:.1f} s "
                f"(image frozen {frozen:.1f} s; an automatic FFC stalls the Lepton ~1 s)"
            )
        log.warning("%s", msg)
        raise HardwareError(msg)

    def run_ffc(self) -> None:
        """Trigger a flat-field correction now; frames frozen in the next ~1 s are flagged."""
        self._stall.forced_until = self._now() + self.ffc_duration_s
        self._run_command(self.device, LEP_CID_SYS_RUN_FFC)

    def close(self) -> None:
        """Stop the grabber, then release the capture (never while a read is in progress)."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self._thread.is_alive():
            log.warning("Lepton %s: grabber still blocked in read(); releasing anyway", self.name)
        with contextlib.suppress(Exception):
            self._cap.release()


def open_thermal(section: Any, ctx: Any) -> LeptonCamera:
    """Registry factory for ``cameras.camN.backend: lepton`` (section: :class:`ThermalCameraConfig`)."""
    name = getattr(ctx, "name", "lepton")
    device = section.device
    if not device:
        msg = f"Lepton {name}: backend 'lepton' needs 'device' (e.g. /dev/video0)"
        raise HardwareError(msg)
    if device.startswith("/dev/") and not os.path.exists(device):
        msg = f"Lepton {device} ({name}) not found (is the PureThermal board plugged in?)"
        raise HardwareError(msg)
    if device.startswith("/dev/") and not os.access(device, os.R_OK | os.W_OK):
        msg = f"Lepton {device} ({name}): permission denied (add your user to the 'video' group)"
        raise HardwareError(msg)
    calib = load_calibration(section.calibration, name)
    if calib.camera is None:
        msg = f"Lepton {name}: {section.calibration} has no camera block (K, dist, width, height)"
        raise HardwareError(msg)
    expected = expected_scale_K(bool(section.low_gain))
    if getattr(section, "tlinear", "check") == "set":
        state = set_tlinear(device, expected)
    else:
        state = read_tlinear(device)
    check_tlinear(state, expected, f"Lepton {name} ({device})", f"cameras.{name}")
    cap = open_v4l2_y16(device)
    clock = getattr(getattr(ctx, "clock", None), "now", time.monotonic)
    cam = LeptonCamera(
        name,
        cap,
        calib.camera,
        device=device,
        low_gain=section.low_gain,
        scale_K=state.resolution_K,
        telemetry=getattr(section, "telemetry", "off"),
        ffc_stall_s=getattr(section, "ffc_stall_s", 0.5),
        clock=clock,
    )
    try:
        cam.read(timeout_s=max(section.frame_timeout_s, 2.0))
    except HardwareError:
        cam.close()
        raise
    return cam
