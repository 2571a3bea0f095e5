"""Config schema: one pydantic model per section, unknown keys rejected.

Every path is resolved against the folder of the config file that names it (see ``loader.py``);
calibration files must exist. Units are in the field names (``_m``, ``_s``, ``_K``, ``_deg``).
Sections: ``cameras``, ``base``, ``arm``, ``torch``, ``flame_fit``, ``safety``, ``mission``, ``sim``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)


def _resolve(p: Path, info: ValidationInfo) -> Path:
    base = (info.context or {}).get("base_dir")
    p = Path(p).expanduser()
    if not p.is_absolute() and base is not None:
        p = Path(base) / p
    return Path(p.resolve()) if base is not None else p


def _existing_file(p: Path, info: ValidationInfo) -> Path:
    p = _resolve(p, info)
    if (info.context or {}).get("check_files", True) and not p.is_file():
        msg = f"file not found: {p}"
        raise ValueError(msg)
    return p


ResolvedPath = Annotated[Path, AfterValidator(_resolve)]
"""A path, resolved against the config file's folder."""

CalibFile = Annotated[Path, AfterValidator(_existing_file)]
"""A calibration file that must exist, resolved against the config file's folder."""


class Section(BaseModel):
    """Base of every config section: unknown keys are errors, values are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class ThermalCameraConfig(Section):
    """A FLIR Lepton 3.5. ``mount``: ``body`` (calibration holds ``T_body_cam``) or ``ee``
    (calibration holds ``T_ee_cam``)."""

    backend: Literal["sim", "lepton"] = "sim"
    mount: Literal["body", "ee"]
    calibration: CalibFile
    device: str | None = Field(default=None, description="V4L2 device, e.g. /dev/video0 (lepton)")
    low_gain: bool = Field(default=False, description="Lepton low-gain mode: 0.1 K per count")
    frame_timeout_s: float = Field(default=1.0, gt=0)


class RgbdCameraConfig(Section):
    """The RealSense D435 on the end effector; its calibration holds ``T_ee_cam``."""

    backend: Literal["sim", "realsense"] = "sim"
    calibration: CalibFile
    serial: str | None = None
    width: int = Field(default=640, gt=0)
    height: int = Field(default=480, gt=0)
    fps: int = Field(default=30, gt=0)


class CamerasConfig(Section):
    cam0: ThermalCameraConfig = Field(description="body-mounted thermal camera (side view)")
    cam1: ThermalCameraConfig = Field(description="end-effector thermal camera")
    rgbd: RgbdCameraConfig | None = None


class BaseConfig(Section):
    """The mobile base. Spot credentials never live here: they come from the SDK's environment
    variables BOSDYN_CLIENT_USERNAME / BOSDYN_CLIENT_PASSWORD or an owner-only ``credentials_file``."""

    backend: Literal["sim", "spot"] = "sim"
    hostname: str | None = None
    credentials_file: ResolvedPath | None = None
    walk_timeout_s: float = Field(default=30.0, gt=0)
    max_speed_mps: float = Field(default=0.5, gt=0, le=1.6)
    estop_timeout_s: float = Field(default=2.0, gt=0)

    @model_validator(mode="after")
    def _spot_needs_host(self) -> BaseConfig:
        if self.backend == "spot" and not self.hostname:
            msg = "backend 'spot' needs 'hostname' (the robot's IP or name)"
            raise ValueError(msg)
        return self


class ArmConfig(Section):
    """The Unitree Z1. ``calibration`` holds ``T_body_arm`` (arm base in the body frame) and
    ``T_ee_nozzle`` (nozzle head {H} in the flange frame)."""

    backend: Literal["sim", "z1"] = "sim"
    calibration: CalibFile
    max_joint_speed_rad_s: float = Field(default=1.0, gt=0, le=3.14)
    move_timeout_s: float = Field(default=15.0, gt=0)


class TorchConfig(Section):
    """Gas valve and igniter. ``relay``: a plain relay board (LCUS hex or Numato ASCII protocol);
    ``tcu``: the flamectl-tcu torch control unit with a dead-man heartbeat; ``sim``: simulated."""

    backend: Literal["sim", "relay", "tcu"] = "sim"
    port: str | None = None
    protocol: Literal["lcus", "numato"] = "lcus"
    baud: int = Field(default=9600, gt=0)
    gas_channel: int = Field(default=1, ge=1, le=16)
    igniter_channel: int = Field(default=2, ge=1, le=16)
    heartbeat_period_s: float = Field(default=0.1, gt=0)
    unit_timeout_s: float = Field(default=0.3, gt=0)

    @model_validator(mode="after")
    def _checks(self) -> TorchConfig:
        if self.backend in ("relay", "tcu") and not self.port:
            msg = f"backend {self.backend!r} needs 'port' (e.g. /dev/ttyUSB0)"
            raise ValueError(msg)
        if self.gas_channel == self.igniter_channel:
            msg = "gas_channel and igniter_channel must differ"
            raise ValueError(msg)
        if self.heartbeat_period_s >= self.unit_timeout_s:
            msg = "heartbeat_period_s must be shorter than unit_timeout_s"
            raise ValueError(msg)
        return self


class FlameFitConfig(Section):
    """Online flame estimation parameters (see :class:`flamectl.flame.FitParams` for meanings)."""

    model: Literal["arc", "line"] = "arc"
    threshold_K: float | None = Field(default=None, gt=0, description="None: the session's")


class SafetyConfig(Section):
    """Torch controller limits (EN 298 / EN 746-2 / NFPA 86 inspired)."""

    ignition_safety_time_s: float = Field(default=3.0, gt=0, le=5.0)
    flame_loss_timeout_s: float = Field(default=0.5, gt=0, le=1.0)
    max_burn_s: float = Field(default=10.0, gt=0)
    max_failed_ignitions: int = Field(default=2, ge=1, le=3)


class MissionConfig(Section):
    """The weed-flaming trial."""

    dwell_s: float = Field(default=3.0, gt=0)
    min_nozzle_height_m: float = Field(default=0.12, gt=0)
    flame_model: Literal["arc", "line"] = "arc"
    detector: Literal["exg", "onnx"] = "exg"
    onnx_model: ResolvedPath | None = None

    @field_validator("onnx_model")
    @classmethod
    def _onnx_exists(cls, v: Path | None, info: ValidationInfo) -> Path | None:
        if v is not None and (info.context or {}).get("check_files", True) and not v.is_file():
            msg = f"file not found: {v}"
            raise ValueError(msg)
        return v


class SimConfig(Section):
    """The built-in field simulator (used by every ``sim`` backend)."""

    seed: int = 0
    wind: Literal["light", "strong"] = "light"
    realtime: bool = Field(default=False, description="sleep in real time instead of simulated")


class Config(Section):
    """The whole flamectl config."""

    name: str = "flamectl"
    cameras: CamerasConfig
    base: BaseConfig = BaseConfig()
    arm: ArmConfig
    torch: TorchConfig = TorchConfig()
    flame_fit: FlameFitConfig = FlameFitConfig()
    safety: SafetyConfig = SafetyConfig()
    mission: MissionConfig = MissionConfig()
    sim: SimConfig = SimConfig()
    source: ResolvedPath | None = Field(default=None, description="set by the loader")

    def uses_simulator(self) -> bool:
        """True if any device is simulated (they then share one simulated world)."""
        backends = [self.cameras.cam0.backend, self.cameras.cam1.backend, self.base.backend]
        backends += [self.arm.backend, self.torch.backend]
        if self.cameras.rgbd is not None:
            backends.append(self.cameras.rgbd.backend)
        return "sim" in backends
