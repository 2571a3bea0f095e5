"""Config schema: one pydantic model per section, unknown keys rejected.

Every path is resolved against the folder of the config file that names it (see ``loader.py``);
calibration files must exist. Units are in the field names (``_m``, ``_s``, ``_K``, ``_deg``).
Sections: ``cameras``, ``base``, ``arm``, ``torch``, ``flame_fit``, ``safety``, ``mission``, ``sim``, ``plot``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)

if TYPE_CHECKING:
    from flamectl.flame.params import FitParams


def _resolve(p: Path, info: ValidationInfo) -> Path:
    base = (info.context or {}).get("base_dir")
    try:
        p = Path(p).expanduser()
    except RuntimeError as err:  # "~nosuchuser/..."
        msg = f"cannot expand {str(p)!r}: {err}"
        raise ValueError(msg) from err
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

    model_config = ConfigDict(
        extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False
    )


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
    # spot backend (flamectl/hardware/real/spot.py)
    connect_timeout_s: float = Field(
        default=4.0, gt=0, le=60, description="reach / login / time sync"
    )
    rpc_timeout_s: float = Field(default=2.0, gt=0, le=30)
    max_yaw_rate_rad_s: float = Field(default=1.0, gt=0, le=2.0)
    take_lease: bool = Field(
        default=False, description="take the lease from another holder (tablet)"
    )
    lease_interval_s: float = Field(default=1.0, gt=0, le=10)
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


class FlameFitConfig(Section):
    """Online flame estimation parameters (see :class:`flamectl.flame.FitParams` for meanings).

    Every field but ``model`` and ``threshold_K`` mirrors a FitParams field of the same name and
    default (a test keeps them equal).
    """

    model: Literal["arc", "line"] = "arc"
    threshold_K: float | None = Field(default=None, gt=0, description="None: the session's")
    d_m: float = Field(default=0.01, gt=0, le=0.1, description="two-view ray gap d")
    theta_deg: float = Field(default=10.0, ge=0, lt=90, description="two-view ray angle θ")
    gamma_deg: float = Field(default=45.0, ge=0, lt=90, description="single-view angle γ")
    burner_radius_m: float = Field(default=0.015, gt=0, le=0.2)
    burner_length_m: float = Field(default=0.10, ge=0, le=1.0)
    burner_margin_px: int = Field(default=1, ge=0, le=20)
    neck_gap_px: int = Field(default=4, ge=0, le=50)
    min_component_px: int = Field(default=3, ge=1)
    n_samples: int = Field(default=24, ge=2, le=200)
    n_search_samples: int = Field(default=6, ge=2, le=200)
    n_width_knots: int = Field(default=5, ge=2, le=20)
    max_boundary_points: int = Field(default=120, ge=10)
    max_gp_points: int = Field(default=120, ge=3)
    start_radius_m: float = Field(default=0.018, gt=0)
    gp_signal_std_m: float = Field(default=0.015, gt=0)
    gp_noise_std_m: float = Field(default=0.003, gt=0)
    gp_support: float = Field(default=1.25, ge=1)
    min_radius_m: float = Field(default=0.002, gt=0)
    max_radius_m: float = Field(default=0.15, gt=0)
    min_length_m: float = Field(default=0.03, gt=0)
    max_length_m: float = Field(default=1.5, gt=0)
    max_evals: int = Field(default=80, ge=0, description="refinement evaluation cap")
    tol_m: float = Field(default=0.002, gt=0)
    n_depth_starts: int = Field(default=5, ge=1)
    polish_evals: int = Field(default=20, ge=0)
    n_polish_samples: int = Field(default=14, ge=2)
    n_alternations: int = Field(default=1, ge=0)
    objective: str = "iou"

    def fit_params(self) -> FitParams:
        """The :class:`flamectl.flame.FitParams` these settings describe (ConfigError if invalid)."""
        import dataclasses

        from flamectl.flame.params import FitParams

        names = {f.name for f in dataclasses.fields(FitParams)}
        return FitParams(**{k: v for k, v in self.model_dump().items() if k in names})


class KeepOutZone(Section):
    """A part of the robot the flame must never point at: a capsule (segment ``a_m``–``b_m`` swept by
    ``radius_m``; ``b_m`` omitted = a sphere), in the ``frame`` it moves with (``body`` or ``ee``)."""

    name: str
    frame: Literal["body", "ee"] = "body"
    a_m: tuple[float, float, float]
    b_m: tuple[float, float, float] | None = None
    radius_m: float = Field(gt=0, le=2.0)

    @field_validator("a_m", "b_m")
    @classmethod
    def _finite(cls, v: tuple[float, float, float] | None) -> tuple[float, float, float] | None:
        if v is not None and not all(abs(x) < 100.0 for x in v):  # also rejects NaN
            msg = "expected three finite coordinates in metres"
            raise ValueError(msg)
        return v


def _spot_keep_out() -> tuple[KeepOutZone, ...]:
    """Spot's own body, legs and the propane tank (body frame {B}, metres; nominal CAD sizes)."""
    legs = [
        KeepOutZone(name=f"leg_{n}", a_m=(x, y, 0.0), b_m=(x, 1.4 * y, -0.52), radius_m=0.08)
        for n, x, y in (
            ("fl", 0.30, 0.11),
            ("fr", 0.30, -0.11),
            ("hl", -0.30, 0.11),
            ("hr", -0.30, -0.11),
        )
    ]
    return (
        KeepOutZone(name="body", a_m=(-0.42, 0.0, 0.0), b_m=(0.42, 0.0, 0.0), radius_m=0.17),
        *legs,
        KeepOutZone(
            name="gas_tank", a_m=(-0.28, -0.13, 0.17), b_m=(-0.28, 0.13, 0.17), radius_m=0.12
        ),
    )


class SafetyConfig(Section):
    """Torch controller limits (EN 298 / EN 746-2 / NFPA 86 inspired); see ``flamectl/safety``.

    Timing: ``ignition_safety_time_s`` is how long gas may flow before the flame is confirmed (hard
    cap 5 s); in operation, loss of flame closes the gas after ``flame_loss_frames`` consecutive frames
    without flame, and loss of thermal frames (or an FFC stall) after ``frame_loss_timeout_s``; both
    stay within ``flame_loss_timeout_s`` (<= 0.5 s, about 4 Lepton frames). ``watchdog_timeout_s`` is
    how long (wall time) the controller loop may stop ticking before the software watchdog closes the
    gas. Interlocks: E-stop keep-alive age, base stationary, arm at its commanded pose, nozzle below
    the horizon, nozzle axis clear of ``keep_out`` (plus the cameras and the arm base, taken from the
    calibration) by ``keep_out_cone_half_angle_deg``, and no person-sized warm blob in either view.
    """

    # ignition and supervision
    ignition_safety_time_s: float = Field(default=3.0, gt=0, le=5.0)
    max_failed_ignitions: int = Field(
        default=2, ge=1, le=3, description="consecutive, then lockout"
    )
    purge_s: float = Field(
        default=2.0, ge=0, le=60, description="wait after a failed ignition trial"
    )
    flame_loss_timeout_s: float = Field(default=0.5, gt=0, le=0.5)
    flame_loss_frames: int = Field(
        default=2, ge=1, le=4, description="consecutive frames without flame"
    )
    frame_loss_timeout_s: float = Field(default=0.35, gt=0, le=0.5)
    max_burn_s: float = Field(default=10.0, gt=0, le=60)
    flame_threshold_K: float = Field(default=373.15, gt=273.15, lt=2000)
    flame_probe_start_m: float = Field(default=0.04, ge=0, le=0.5)
    flame_probe_end_m: float = Field(default=0.20, gt=0, le=1.0)
    flame_probe_radius_m: float = Field(
        default=0.01, gt=0, le=0.2, description="probe radius at the tip"
    )
    flame_probe_cone_deg: float = Field(
        default=30.0, ge=0, le=60, description="probe widening (wind)"
    )
    nozzle_head_radius_m: float = Field(
        default=0.022, ge=0, le=0.2, description="burner head (hot metal): excluded from the probe"
    )
    nozzle_head_length_m: float = Field(default=0.17, ge=0, le=1.0, description="head + neck")
    nozzle_head_margin_px: int = Field(default=6, ge=0, le=20)
    flame_min_hot_px: int = Field(default=5, ge=1)
    flame_views: Literal["any", "all"] = Field(
        default="any",
        description="views (with the probe in the image) that must see the flame; 'all' is stricter "
        "but trips when a crosswind blows the flame out of the end-effector camera's view",
    )
    prefer_flame_sensor: bool = Field(
        default=True, description="use the TCU's flame sensor if present"
    )
    # heartbeat and watchdog
    watchdog_timeout_s: float = Field(default=0.5, gt=0, le=2.0)
    watchdog_period_s: float = Field(default=0.05, gt=0, le=0.5)
    # FFC (Lepton flat-field correction: ~1 s frozen stream, announced ~2 s ahead)
    ffc_at_arm: bool = Field(
        default=False, description="trigger an FFC on both cameras at every arm"
    )
    ffc_wait_s: float = Field(default=3.0, gt=0, le=10)
    # interlocks
    estop_keepalive_max_age_s: float = Field(default=1.0, gt=0, le=5.0)
    arm_position_tol_m: float = Field(default=0.01, gt=0, le=0.2)
    arm_rotation_tol_deg: float = Field(default=2.0, gt=0, le=30)
    arm_max_speed_mps: float = Field(
        default=0.02, gt=0, le=1.0, description="the held flange moving faster: the arm is failing"
    )
    nozzle_min_below_horizon_deg: float = Field(default=10.0, ge=0, le=90)
    keep_out_cone_half_angle_deg: float = Field(default=15.0, ge=0, le=60)
    keep_out_reach_m: float = Field(default=1.5, gt=0, le=10)
    keep_out: tuple[KeepOutZone, ...] = Field(default_factory=_spot_keep_out)
    camera_keep_out_radius_m: float = Field(default=0.05, ge=0, le=0.5)
    arm_base_keep_out_radius_m: float = Field(default=0.08, ge=0, le=0.5)
    # person detection in the thermal views
    person_check: bool = True
    person_temp_min_K: float = Field(default=303.15, gt=0)
    person_temp_max_K: float = Field(default=313.15, gt=0)
    person_min_blob_px: int = Field(default=30, ge=1)
    person_hot_margin_px: int = Field(
        default=4, ge=0, le=20, description="cut around hotter pixels"
    )
    person_min_width_px: int = Field(default=5, ge=1, le=31, description="thinner is not a person")
    person_min_contrast_K: float = Field(
        default=3.0, ge=0, le=30, description="a person is this much warmer than the background"
    )
    person_edge_K: float = Field(
        default=3.0, ge=0, le=30, description="a person's outline is this much warmer than outside"
    )
    person_area_m2: float = Field(
        default=0.6, gt=0, le=3, description="visible area of a person (for the range estimate)"
    )
    person_max_distance_m: float = Field(default=3.5, gt=0, le=100)

    @model_validator(mode="after")
    def _consistent(self) -> SafetyConfig:
        if self.frame_loss_timeout_s > self.flame_loss_timeout_s:
            msg = "frame_loss_timeout_s must not exceed flame_loss_timeout_s"
            raise ValueError(msg)
        if self.flame_probe_end_m <= self.flame_probe_start_m:
            msg = "flame_probe_end_m must be greater than flame_probe_start_m"
            raise ValueError(msg)
        if not self.person_temp_min_K < self.person_temp_max_K:
            msg = "expected person_temp_min_K < person_temp_max_K"
            raise ValueError(msg)
        if self.watchdog_period_s >= self.watchdog_timeout_s:
            msg = "watchdog_period_s must be shorter than watchdog_timeout_s"
            raise ValueError(msg)
        return self


class MissionConfig(Section):
    """The weed-flaming trial (``flamectl run-trial``; stages in ``flamectl/mission``).

    Detection: ``detector`` ``exg`` (excess green + Otsu, no weights: ``exg_min``, ``min_weed_area_px``)
    or ``onnx`` (a YOLO-style model file ``onnx_model``; ``onnx_input_size`` [width, height] if the
    model's input is dynamic; ``onnx_class_ids`` the classes that are weeds, all if unset).
    Flame: ``flame_model`` used for aiming (``arc`` the paper's, ``line`` the baseline);
    ``nominal_flame_length_m`` plans the base stand-off before the torch is lit; ``fit_frames``
    thermal pairs are fitted at the parking pose (~2 s of flame at 8.7 Hz: longer than the wind's
    ~1.5 s fluctuations, so the median flame is the mean wind's, which the dwell integrates over),
    ``update_frames`` more at the pre-aim pose. ``sighting_s``: a short burn at the flaming pose
    whose hot spot, measured as the verification does, corrects the flame estimate before the dwell
    (shifts beyond ``max_sighting_shift_m`` are not trusted).
    Aim: the nozzle stays ``min_nozzle_height_m`` .. ``max_nozzle_height_m`` above the ground and the
    flame ``neighbour_margin_m`` off other plants; it dwells ``dwell_s`` on the weed.
    Verification: hot = ``hotspot_delta_K`` above the post-flame image's median.
    """

    dwell_s: float = Field(default=3.0, gt=0, le=30)
    min_nozzle_height_m: float = Field(default=0.12, gt=0)
    max_nozzle_height_m: float = Field(default=0.55, gt=0)
    flame_model: Literal["arc", "line"] = "arc"
    detector: Literal["exg", "onnx"] = "exg"
    onnx_model: ResolvedPath | None = None
    onnx_input_size: tuple[int, int] | None = None
    onnx_conf_threshold: float = Field(default=0.25, gt=0, lt=1)
    onnx_class_ids: tuple[int, ...] | None = None
    exg_min: float = Field(default=0.12, ge=0, le=2)
    min_weed_area_px: int = Field(default=30, ge=1)
    min_target_radius_m: float = Field(
        default=0.025, gt=0, description="smaller detections are not flamed"
    )
    min_fit_iou: float = Field(
        default=0.45, ge=0, le=1, description="flame fits reproducing the views worse are not used"
    )
    max_target_height_m: float = Field(
        default=0.15,
        gt=0,
        description="taller plants are not flamed (crops; flaming works on young weeds)",
    )
    nominal_flame_length_m: float = Field(default=0.35, gt=0.02, le=1.5)
    fit_frames: int = Field(default=16, ge=1, le=50)
    update_frames: int = Field(default=2, ge=0, le=50)
    max_flame_length_m: float = Field(
        default=0.5,
        gt=0.05,
        le=3.0,
        description="longer flame fits are implausible for the torch (~0.4 m at full gas) and not used",
    )
    refit_before_aim: bool = Field(
        default=True, description="estimate the flame again at the flaming position"
    )
    neighbour_margin_m: float = Field(default=0.03, ge=0)
    aim_footprint: Literal["heat", "section"] = Field(
        default="heat",
        description="heat: the flame the ground stops spreads over it; section: the flame's cross-section",
    )
    flame_extension: float = Field(
        default=0.25,
        ge=0,
        le=2,
        description="hot gas reaches this fraction of the fitted flame's length beyond its tip",
    )
    min_penetration_m: float = Field(
        default=0.03,
        ge=0,
        le=0.5,
        description="the estimated flame (with its extension when tip-aiming) must reach this far past the weed",
    )
    max_tip_reach_m: float | None = Field(
        default=0.09,
        ge=0,
        le=0.5,
        description="aim the flame tip at the weed (the paper): the extended flame may reach at most this far past it; None: any height",
    )
    footprint_margin_m: float = Field(
        default=0.015,
        ge=0,
        le=0.2,
        description="keep the predicted footprint this far inside the weed's box",
    )
    aim_plane: Literal["plant", "ground"] = Field(
        default="plant", description="footprint plane: the weed's top (from depth) or the ground"
    )
    hotspot_delta_K: float = Field(default=15.0, gt=0)
    survey_range_m: float = Field(default=1.2, gt=0.2, le=5.0)
    max_explore_steps: int = Field(
        default=3, ge=0, le=20, description="walks ahead when no weed is in view"
    )
    explore_step_m: float = Field(default=1.0, gt=0.1, le=5.0)
    closeup_height_m: float = Field(default=0.38, gt=0.1, le=1.0)
    sighting_s: float = Field(
        default=1.0,
        ge=0,
        le=10,
        description="a sighting burn of this length at the flaming pose before the dwell; the flame "
        "estimate is corrected by where its heat landed (0: none)",
    )
    max_sighting_shift_m: float = Field(
        default=0.08,
        gt=0,
        le=0.5,
        description="a sighting miss larger than this is not trusted (no correction)",
    )
    max_sighting_hidden: float = Field(
        default=0.25,
        ge=0,
        le=1,
        description="no sighting correction when the torch hides more of the weed's close-up box",
    )
    clear_closeup: bool = Field(
        default=True,
        description="a close-up with the weed wholly in view and clear of the torch (in the lower middle of the image)",
    )
    verify_view: Literal["closeup", "thermal"] = Field(
        default="thermal",
        description="post-flame thermal image from the close-up pose, or from a pose where the "
        "end-effector thermal camera sees the weed and its surroundings clear of the burner head",
    )
    max_base_corrections: int = Field(default=2, ge=0, le=5)
    reach_tolerance_m: float = Field(default=0.06, gt=0)

    @field_validator("onnx_model")
    @classmethod
    def _onnx_exists(cls, v: Path | None, info: ValidationInfo) -> Path | None:
        if v is not None and (info.context or {}).get("check_files", True) and not v.is_file():
            msg = f"file not found: {v}"
            raise ValueError(msg)
        return v

    @model_validator(mode="after")
    def _heights(self) -> MissionConfig:
        if self.max_nozzle_height_m <= self.min_nozzle_height_m:
            msg = "max_nozzle_height_m must be greater than min_nozzle_height_m"
            raise ValueError(msg)
        if self.detector == "onnx" and self.onnx_model is None:
            msg = "detector 'onnx' needs 'onnx_model' (the model file)"
            raise ValueError(msg)
        return self


class SimConfig(Section):
    """The built-in field simulator (used by every ``sim`` backend; see ``flamectl.hardware.sim``).

    ``calib_error_*``: how far the simulator's true mounting and intrinsics are from the calibration
    files (the believed values): each camera's extrinsic is rotated by ``calib_error_rot_deg`` about
    a random axis and shifted by ``calib_error_trans_m`` in a random direction, its focal lengths
    scaled by 1 ± ``calib_error_focal_frac`` and its principal point moved by ``calib_error_pp_px``
    (all drawn from the seed). Zero everywhere: the files are the truth.
    """

    seed: int = 0
    realtime: bool = Field(default=False, description="sleep in real time instead of simulated")
    # weather
    wind: Literal["light", "strong"] = "light"
    wind_speed_mps: float | None = Field(
        default=None, ge=0, le=20, description="None: drawn (light 0.3-1, strong 2.5-4.5)"
    )
    wind_direction_deg: float | None = Field(
        default=None, description="direction the wind blows toward, world frame; None: drawn"
    )
    wind_turbulence: float = Field(
        default=0.3, ge=0, le=2, description="relative std of wind fluctuations"
    )
    gust_rate_per_min: float | None = Field(
        default=None, ge=0, description="None: 2 (light), 6 (strong)"
    )
    gust_strength: float = Field(default=0.8, ge=0, le=5)
    ambient_K: float = Field(default=295.15, gt=200, lt=340)
    soil_excess_K: float = Field(
        default=4.0, ge=-10, le=40, description="sun-warmed soil above ambient"
    )
    sky_K: float = Field(default=262.0, gt=150, lt=330)
    # field
    field_size_m: tuple[float, float] = (8.0, 6.0)
    field_origin_m: tuple[float, float] = (-1.5, -3.0)
    n_weeds: int = Field(default=8, ge=0, le=200)
    crop_rows_y_m: tuple[float, ...] = (-0.75, 0.75)
    # flame
    flame_length_m: float = Field(default=0.40, gt=0.05, le=1.5)
    flame_core_K: float = Field(default=1450.0, gt=500, le=2300, description="peak gas temperature")
    ignition_success: float = Field(
        default=0.95, ge=0, le=1, description="chance an ignition attempt lights"
    )
    # sensors
    thermal_noise_K: float = Field(default=0.05, ge=0, description="Lepton temporal noise (NETD)")
    thermal_fpn_K: float = Field(default=0.12, ge=0, description="fixed-pattern noise")
    thermal_fps: float = Field(default=8.7, gt=0, lt=9.0)
    ffc_period_s: float = Field(default=180.0, gt=1)
    depth_noise_m: float = Field(default=0.002, ge=0)
    # calibration error injection (true vs believed)
    calib_error_rot_deg: float = Field(default=0.3, ge=0, le=20)
    calib_error_trans_m: float = Field(default=0.002, ge=0, le=0.2)
    calib_error_focal_frac: float = Field(default=0.003, ge=0, le=0.2)
    calib_error_pp_px: float = Field(default=0.5, ge=0, le=20)
    # base
    odom_drift_frac: float = Field(default=0.01, ge=0, le=0.5, description="odometry scale error")
    odom_yaw_drift_deg_per_m: float = Field(default=0.5, ge=0, le=20)
    start_standing: bool = True
    # torch unit
    torch_flame_sensor: bool = Field(default=False, description="simulate a dedicated flame sensor")
    torch_hardware_watchdog: bool = Field(
        default=False, description="simulate a tcu-style dead-man timer"
    )


Point2 = tuple[float, float]


class PlotConfig(Section):
    """A plot for ``flamectl run-plot`` (odom frame after the start-up localisation, metres).

    ``boundary``: the plot polygon, closed (last point = first), simple; ``rows``: crop-row centre
    lines, each two points inside the boundary. ``crop_margin_m``: how far every predicted flame
    footprint must stay off a crop canopy. ``burner_flow_g_s``: the torch's propane flow (for
    ``propane_g``). ``crop_spacing_m``: where the survey missed a crop, the row's spacing says one stands
    (:func:`flamectl.mission.plot_map.infer_row_gaps`). ``row_halfwidth_m``: plants this close to a row line are crops unless small and
    low (``weed_max_*``). ``sim_weeds`` / ``sim_crop_spacing_m`` / ``sim_in_row_fraction``: how
    the simulator plants the plot (ignored on the robot).
    """

    boundary: tuple[Point2, ...]
    rows: tuple[tuple[Point2, Point2], ...] = ()
    crop_margin_m: float = Field(default=0.05, ge=0.0, le=0.5)
    burner_flow_g_s: float = Field(default=0.45, gt=0.0, le=20.0)
    row_halfwidth_m: float = Field(default=0.12, gt=0.0, le=1.0)
    crop_spacing_m: float | None = Field(
        default=None, gt=0.05, le=5.0, description="crops along a row; None: from the survey"
    )
    weed_max_radius_m: float = Field(default=0.075, gt=0.0, le=1.0)
    weed_max_height_m: float = Field(default=0.13, gt=0.0, le=2.0)
    resight_miss_m: float = Field(
        default=0.03, gt=0.0, le=0.5, description="a sighting miss past this re-estimates the flame"
    )
    sim_weeds: int = Field(default=15, ge=0, le=400)
    sim_crop_spacing_m: float = Field(default=0.45, gt=0.1, le=3.0)
    sim_in_row_fraction: float = Field(default=0.15, ge=0.0, le=1.0)
    sim_weed_xyr: tuple[tuple[float, float, float], ...] | None = Field(
        default=None, description="hand-placed weeds (x, y, radius m) instead of sim_weeds drawn"
    )

    @field_validator("boundary")
    @classmethod
    def _closed_polygon(cls, v: tuple[Point2, ...]) -> tuple[Point2, ...]:
        if len(v) < 4:
            msg = f"the plot polygon needs at least 3 corners and the closing point, got {len(v)} points"
            raise ValueError(msg)
        if tuple(v[0]) != tuple(v[-1]):
            msg = (
                f"the plot polygon does not close: first point {tuple(v[0])} != last {tuple(v[-1])}"
            )
            raise ValueError(msg)
        from shapely.geometry import Polygon

        poly = Polygon(v)
        if not poly.is_valid or poly.area <= 0:
            msg = "the plot polygon crosses itself or has no area"
            raise ValueError(msg)
        return v

    @model_validator(mode="after")
    def _rows_inside(self) -> PlotConfig:
        from shapely.geometry import LineString, Polygon

        poly = Polygon(self.boundary)
        for i, (a, b) in enumerate(self.rows):
            if not poly.covers(LineString([a, b])):
                msg = f"rows[{i}] {a} -> {b} lies (partly) outside the plot boundary"
                raise ValueError(msg)
        return self

    @classmethod
    def for_simulator(cls, rows: int = 2, length_m: float = 6.0, weeds: int = 15) -> PlotConfig:
        """The simulator's raised-bed plot: ``rows`` rows 1.5 m apart along +x from x = 0.6 m,
        ``length_m`` long, centred on y = 0 (the robot starts at the origin facing +x), the
        boundary 0.75 m beyond the outer rows (the corridors the robot walks)."""
        spacing = 1.5
        ys = [(k - (rows - 1) / 2) * spacing for k in range(rows)]
        x0, x1 = 0.6, 0.6 + length_m
        y0, y1 = min(ys) - 0.75, max(ys) + 0.75
        boundary = ((x0 - 0.1, y0), (x1 + 0.1, y0), (x1 + 0.1, y1), (x0 - 0.1, y1), (x0 - 0.1, y0))
        return cls(
            boundary=boundary,
            rows=tuple(((x0, y), (x1, y)) for y in ys),
            sim_weeds=weeds,
        )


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
    plot: PlotConfig | None = None
    source: ResolvedPath | None = Field(default=None, description="set by the loader")

    def uses_simulator(self) -> bool:
        """True if any device is simulated (they then share one simulated world)."""
        backends = [self.cameras.cam0.backend, self.cameras.cam1.backend, self.base.backend]
        backends += [self.arm.backend, self.torch.backend]
        if self.cameras.rgbd is not None:
            backends.append(self.cameras.rgbd.backend)
        return "sim" in backends
