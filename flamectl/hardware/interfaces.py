"""The hardware interfaces every backend implements (simulated and real).

Narrow ``typing.Protocol``s listing only what mission, safety and calibration code use. Frames:
``odom`` (world-fixed odometry frame), ``body`` {B} (Spot body), ``arm`` {M} (Z1 base), ``ee`` {E}
(Z1 flange), ``nozzle`` {H}. ``T_a_b`` maps points in frame b into frame a. Units: metres, radians,
Kelvin, seconds (times come from the backend's :class:`Clock`).

Every method that talks to a device raises :class:`flamectl.errors.HardwareError` (with the device
named) when the device is unreachable or answers wrongly; none of them returns silently on failure.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import HardwareError
from flamectl.geometry.camera import PinholeCamera


@runtime_checkable
class Clock(Protocol):
    """Time source. The simulator's runs faster than real time, deterministically."""

    def now(self) -> float:
        """Seconds since an arbitrary epoch (monotonic)."""
        ...

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` pass (the simulator advances its world by that much)."""
        ...


@dataclass(frozen=True, eq=False)
class ThermalFrame:
    """One radiometric thermal image.

    Attributes
    ----------
    temp_K : ndarray, shape (height, width), float32
        Temperatures in Kelvin (saturated pixels hold the saturation temperature).
    t : float
        Capture time on the backend's clock, seconds.
    seq : int
        Frame counter of the camera (gaps mean dropped frames).
    ffc_in_progress : bool
        The camera is doing a flat-field correction (image frozen / invalid).
    ffc_imminent : bool
        The camera announced an automatic FFC within ~2 s (Lepton telemetry).
    """

    temp_K: NDArray[np.float32]
    t: float
    seq: int
    ffc_in_progress: bool = False
    ffc_imminent: bool = False


@runtime_checkable
class ThermalCamera(Protocol):
    """A radiometric thermal camera (FLIR Lepton 3.5: 160×120, < 9 Hz)."""

    name: str

    @property
    def intrinsics(self) -> PinholeCamera: ...

    def read(self, timeout_s: float = 1.0) -> ThermalFrame:
        """The next frame; HardwareError if none arrives within ``timeout_s``."""
        ...

    def run_ffc(self) -> None:
        """Trigger a flat-field correction now (so none falls inside a burn)."""
        ...

    def close(self) -> None: ...


@dataclass(frozen=True, eq=False)
class RgbdFrame:
    """Colour + aligned depth.

    ``color_bgr``: (H, W, 3) uint8; ``depth_m``: (H, W) float32 metres aligned to colour, 0 = no depth;
    ``intrinsics``: of the colour camera; ``t``: seconds.
    """

    color_bgr: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    intrinsics: PinholeCamera
    t: float


@runtime_checkable
class RgbdCamera(Protocol):
    name: str

    def read(self, timeout_s: float = 1.0) -> RgbdFrame: ...

    def close(self) -> None: ...


@runtime_checkable
class Arm(Protocol):
    """A 6-DoF arm (Unitree Z1). Poses are of the flange {E} in the arm base frame {M}."""

    @property
    def joint_lower_rad(self) -> NDArray[np.float64]: ...

    @property
    def joint_upper_rad(self) -> NDArray[np.float64]: ...

    def joint_positions(self) -> NDArray[np.float64]:
        """Measured joint angles, radians, shape (6,)."""
        ...

    def forward_kinematics(self, q: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """``T_arm_ee`` for joint angles ``q`` (default: the measured ones), shape (4, 4)."""
        ...

    def inverse_kinematics(
        self, T_arm_ee: NDArray[np.float64], q_seed: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64] | None:
        """Joint angles within limits reaching ``T_arm_ee``, or None if unreachable."""
        ...

    def move_joints(self, q: NDArray[np.float64], timeout_s: float = 10.0) -> None:
        """Move to joint angles and block until there (HardwareError on timeout/fault)."""
        ...

    def move_pose(self, T_arm_ee: NDArray[np.float64], timeout_s: float = 10.0) -> None:
        """Move the flange to a Cartesian pose and block until there (HardwareError if unreachable)."""
        ...

    def stop(self) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class Pose2D:
    """A planar pose in a named frame: x, y metres, yaw radians about +Z."""

    x: float
    y: float
    yaw: float
    frame: str = "odom"


@dataclass(frozen=True)
class BaseHealth:
    """What the torch interlocks need from the mobile base.

    ``estop_engaged``: the (software or hardware) E-stop is engaged; ``estop_keepalive_age_s``:
    seconds since the E-stop endpoint was last refreshed; ``lease_ok``: we still hold the lease;
    ``moving``: the base is not stationary.
    """

    estop_engaged: bool
    estop_keepalive_age_s: float
    lease_ok: bool
    moving: bool


@runtime_checkable
class Base(Protocol):
    """The mobile base (Spot)."""

    def pose(self) -> Pose2D:
        """Body pose in the odom frame."""
        ...

    def T_odom_body(self) -> NDArray[np.float64]:
        """Full 3-D body pose in odom (includes body height), shape (4, 4)."""
        ...

    def stand(self) -> None: ...

    def sit(self) -> None: ...

    def walk_to(self, goal: Pose2D, timeout_s: float = 30.0) -> None:
        """Walk to an SE(2) goal (in ``goal.frame``: odom or body) and block until there."""
        ...

    def health(self) -> BaseHealth: ...

    def stop(self) -> None: ...

    def close(self) -> None: ...


@runtime_checkable
class Relay(Protocol):
    """A relay board: numbered channels switched on/off."""

    channels: int

    def set(self, channel: int, on: bool) -> None: ...

    def get(self, channel: int) -> bool | None:
        """Read-back of a channel, or None if the board cannot report it."""
        ...

    def close(self) -> None: ...


@runtime_checkable
class Torch(Protocol):
    """Gas valve + igniter (+ optional flame sensor) of the propane torch.

    Only :mod:`flamectl.safety.controller` may call :meth:`open_gas`. ``close_gas`` must be
    idempotent and safe to call from any state, any thread, at any time.
    """

    @property
    def hardware_watchdog(self) -> bool:
        """True if the unit closes the gas by itself when :meth:`heartbeat` stops (flamectl-tcu)."""
        ...

    def open_gas(self) -> None: ...

    def close_gas(self) -> None: ...

    def set_igniter(self, on: bool) -> None: ...

    def gas_is_open(self) -> bool:
        """Read-back (or last commanded state if the hardware cannot report)."""
        ...

    def heartbeat(self) -> None:
        """Refresh the dead-man timer (no-op for plain relays)."""
        ...

    def flame_sensor(self) -> bool | None:
        """A dedicated flame sensor's reading, or None if there is none."""
        ...

    def close(self) -> None: ...


@dataclass
class Robot:
    """The opened set of devices, as the mission sees them.

    ``thermal`` maps camera names (``cam0`` body, ``cam1`` end effector) to cameras. ``extrinsics``
    holds the *believed* (calibrated) transforms: ``T_body_arm``, ``T_ee_nozzle``, ``T_body_cam0``,
    ``T_ee_cam1``, ``T_ee_rgbd``. ``sim`` is the simulator world when the backends are simulated (for
    fault injection and ground-truth scoring only; mission logic must not branch on it).
    """

    clock: Clock
    base: Base
    arm: Arm
    torch: Torch
    thermal: dict[str, ThermalCamera]
    rgbd: RgbdCamera | None
    extrinsics: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    sim: Any = None

    def close(self) -> None:
        """Close the gas first, then every device; errors in one do not stop the others.

        After a fault some devices are expected to be gone already: every one that could not be
        closed is collected into one :class:`DeviceCloseError` (a record per device, raised at the
        end) instead of the first exception, so the caller can report each in one line."""
        failures: list[CloseFailure] = []
        try:
            self.torch.close_gas()
        except Exception as err:
            failures.append(CloseFailure("torch", "close_gas", err, _gas_readback(self.torch)))
        for name, fn in (("arm", self.arm.stop), ("base", self.base.stop)):
            try:
                fn()
            except Exception as err:
                failures.append(CloseFailure(name, "stop", err))
        devices: list[tuple[str, Any]] = [
            ("torch", self.torch),
            *((f"thermal {n}", c) for n, c in self.thermal.items()),
            ("rgbd", self.rgbd),
            ("arm", self.arm),
            ("base", self.base),
        ]
        for name, dev in devices:
            if dev is None:
                continue
            try:
                dev.close()
            except Exception as err:
                failures.append(CloseFailure(name, "close", err))
        if failures:
            raise DeviceCloseError(tuple(failures))

    def __enter__(self) -> Robot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class CloseFailure:
    """One device that could not be closed: ``device`` (``torch``, ``arm``, ``base``,
    ``thermal cam0``, ``rgbd``), the ``step`` that failed (``close_gas``, ``stop``, ``close``) and
    the exception. For a failed ``close_gas``, ``gas_open_readback`` is the torch's own read-back
    taken right after (None if that failed too: the gas state is not known from the torch)."""

    device: str
    step: str
    error: BaseException
    gas_open_readback: bool | None = None

    @property
    def reason(self) -> str:
        """The exception in one line."""
        text = " ".join(str(self.error).split())
        return text or type(self.error).__name__


class DeviceCloseError(HardwareError):
    """Closing the robot failed for one or more devices (``failures``; each kept with its cause)."""

    def __init__(self, failures: tuple[CloseFailure, ...]) -> None:
        self.failures = failures
        super().__init__("; ".join(f"{f.device} {f.step}: {f.reason}" for f in failures))


def _gas_readback(torch: Torch) -> bool | None:
    """The torch's gas read-back, or None if it cannot be read (the device is gone)."""
    try:
        return bool(torch.gas_is_open())
    except Exception:
        return None
