"""Config sections of the devices: ``cameras``, ``base`` (Spot), ``arm`` (Z1), ``torch``."""

from __future__ import annotations

from typing import Literal

from pydantic import (
    Field,
    model_validator,
)

from flamectl.config.section import CalibFile, ResolvedPath, Section


class ThermalCameraConfig(Section):
    """A FLIR Lepton 3.5. ``mount``: ``body`` (calibration holds ``T_body_cam``) or ``ee``
    (calibration holds ``T_ee_cam``)."""

    backend: Literal["sim", "lepton"] = "sim"
    mount: Literal["body", "ee"]
    calibration: CalibFile
    device: str | None = Field(default=None, description="V4L2 device, e.g. /dev/video0 (lepton)")
    low_gain: bool = Field(default=False, description="Lepton low-gain mode: 0.1 K per count")
    frame_timeout_s: float = Field(default=1.0, gt=0)
    # lepton backend (flamectl/hardware/real/lepton.py)
    telemetry: Literal["off", "header", "footer"] = Field(
        default="off", description="Lepton telemetry rows enabled in the PureThermal firmware"
    )
    ffc_stall_s: float = Field(
        default=0.5, gt=0, le=2.0, description="identical frames for this long = FFC in progress"
    )
    tlinear: Literal["check", "set"] = Field(
        default="check",
        description="check: refuse a camera whose TLinear scale is not low_gain's; set: write it",
    )

    @property
    def scale_K(self) -> float:
        """Kelvin per TLinear count: 0.1 in low gain, else 0.01 (Lepton 3.5 RAD module)."""
        return 0.1 if self.low_gain else 0.01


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

    @property
    def recording_scale_K(self) -> float:
        """The one ``thermal_scale_K`` a capture session of both thermal cameras records at.

        A session has a single scale (capture-format.md), so a low-gain camera's flame (up to
        ~720 K) must not be clipped at the high-gain scale's 655.35 K ceiling: the coarser wins.
        """
        return max(self.cam0.scale_K, self.cam1.scale_K)


class BaseConfig(Section):
    """The mobile base. Spot credentials never live here: they come from the SDK's environment
    variables BOSDYN_CLIENT_USERNAME / BOSDYN_CLIENT_PASSWORD or an owner-only ``credentials_file``."""

    backend: Literal["sim", "spot"] = "sim"
    hostname: str | None = None
    credentials_file: ResolvedPath | None = None
    walk_timeout_s: float = Field(default=30.0, gt=0)
    max_speed_mps: float = Field(default=0.5, gt=0, le=1.6)
    # spot backend (flamectl/hardware/real/spot.py)
    estop: Literal["operator", "own"] = Field(
        default="operator",
        description="operator: require the tablet's (or a dedicated) E-stop, never touch the "
        "robot's E-stop configuration; own: add flamectl's endpoint to it",
    )
    estop_timeout_s: float = Field(
        default=5.0,
        ge=1.0,
        le=60,
        description="own endpoint: check-in timeout (vendor default 5 s)",
    )
    estop_checkin_interval_s: float = Field(
        default=0.5, gt=0, le=5, description="own endpoint: check-in period"
    )
    port: int | None = Field(
        default=None, ge=1, le=65535, description="robot API port (the emulator's; Spot: 443)"
    )
    certificate: ResolvedPath | None = Field(
        default=None, description="CA certificate the robot's is signed by (the emulator's ca.pem)"
    )
    read_only: bool = Field(
        default=False, description="open without lease, E-stop or power (hw check without --full)"
    )
    arrival_tolerance_m: float = Field(default=0.10, gt=0, le=1.0)
    arrival_tolerance_rad: float = Field(default=0.10, gt=0, le=1.0)
    connect_timeout_s: float = Field(
        default=4.0, gt=0, le=60, description="reach / login / time sync"
    )
    rpc_timeout_s: float = Field(default=2.0, gt=0, le=30)
    max_yaw_rate_rad_s: float = Field(default=1.0, gt=0, le=2.0)
    take_lease: bool = Field(
        default=False, description="take the lease from another holder (tablet)"
    )
    lease_interval_s: float = Field(
        default=0.5, gt=0, le=10, description="RetainLease period: a lost lease is seen within it"
    )
    power_off_on_close: bool = Field(default=True, description="sit and cut motor power on close")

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
    # z1 backend (flamectl/hardware/real/z1.py)
    sdk_lib_dir: ResolvedPath | None = Field(
        default=None, description="folder holding the built unitree_arm_interface*.so (z1_sdk/lib)"
    )
    has_gripper: bool = Field(default=False, description="a Unitree gripper is fitted (nozzle: no)")
    pose_motion: Literal["movej", "movel"] = Field(default="movej", description="path of move_pose")
    max_linear_speed_mps: float = Field(default=0.2, gt=0, le=1.0, description="MoveL speed")
    tcp_offset_m: tuple[float, float, float] = Field(
        default=(0.0, 0.0, 0.0), description="flange -> the tool point z1_ctrl's postures refer to"
    )
    connect_timeout_s: float = Field(default=2.0, gt=0, le=30, description="z1_ctrl must answer")
    joint_tolerance_rad: float = Field(default=0.01, gt=0, le=0.2)
    position_tolerance_m: float = Field(default=0.005, gt=0, le=0.1)
    rotation_tolerance_rad: float = Field(default=0.02, gt=0, le=0.5)
    home_on_close: bool = Field(default=True, description="backToStart when the arm is closed")
    max_joint_accel_rad_s2: float = Field(
        default=4.0, gt=0, le=30.0, description="peak joint acceleration of move_joints' profile"
    )
    start_q_rad: tuple[float, float, float, float, float, float] | None = Field(
        default=None,
        description="the controller's startFlat joints, where backToStart ends (z1_controller "
        "config/savedArmStates.csv); default: the shipped row",
    )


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
    # the TCU accepts a dead-man timeout of 100..1000 ms (flamectl/safety/tcu.py TIMEOUT); <= EN 298 1 s
    unit_timeout_s: float = Field(default=0.3, ge=0.1, le=1.0)
    # relay backend (flamectl/hardware/real/relay.py); channels are 1-based on every board
    relay_channels: int = Field(default=2, ge=1, le=16, description="channels on the relay board")
    serial_timeout_s: float = Field(default=0.5, gt=0, le=5.0, description="write / answer timeout")

    @model_validator(mode="after")
    def _checks(self) -> TorchConfig:
        if self.backend in ("relay", "tcu") and not self.port:
            msg = f"backend {self.backend!r} needs 'port' (e.g. /dev/ttyUSB0)"
            raise ValueError(msg)
        if self.gas_channel == self.igniter_channel:
            msg = "gas_channel and igniter_channel must differ"
            raise ValueError(msg)
        if (
            self.backend == "relay"
            and max(self.gas_channel, self.igniter_channel) > self.relay_channels
        ):
            msg = f"gas_channel and igniter_channel must be within relay_channels ({self.relay_channels})"
            raise ValueError(msg)
        if self.heartbeat_period_s >= self.unit_timeout_s:
            msg = "heartbeat_period_s must be shorter than unit_timeout_s"
            raise ValueError(msg)
        return self
