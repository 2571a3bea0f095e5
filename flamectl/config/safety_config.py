"""The ``safety`` config section: the torch's interlocks, supervision times and keep-out zones."""

from __future__ import annotations

from typing import Literal

from pydantic import (
    Field,
    field_validator,
    model_validator,
)

from flamectl.config.section import Section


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
    flame_min_rise_K: float = Field(
        default=50.0,
        ge=0,
        le=500,
        description="a probe pixel is flame only this much hotter than just before the gas opened "
        "(ground heated by earlier burns is not a flame)",
    )
    flame_backed_threshold_K: float = Field(
        default=523.15,
        gt=273.15,
        lt=2000,
        description="a probe pixel whose line of sight ends on ground the torch heats or heated "
        "is flame only above this: flamed soil and living plants stay near 100 C while their water "
        "boils off, a propane flame reads far hotter (in low gain; high gain saturates below it)",
    )
    flame_heat_radius_m: float = Field(
        default=0.25,
        ge=0,
        le=1.0,
        description="ground within this of the nozzle axis's ground point, or of ground burnt in "
        "the last 2 min, counts as torch-heated: the flame footprint, bent downwind (the "
        "simulator's 2-3 m/s flame heats a 5-15 cm canopy by 75 K out to 0.21-0.24 m), and the "
        "heated canopy",
    )
    flame_heat_height_m: float = Field(
        default=0.15,
        ge=0,
        le=1.0,
        description="heated canopy up to this height above the ground (flame weeding treats weeds "
        "up to ~15 cm; raise it for taller plants)",
    )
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
    # explicit acknowledgement of safety-weakening settings (flamectl/config/unsafe.py)
    unsafe_ok: tuple[str, ...] = Field(
        default=(), description="weakening settings knowingly in force, e.g. [person_check]"
    )

    @model_validator(mode="after")
    def _consistent(self) -> SafetyConfig:
        if self.frame_loss_timeout_s > self.flame_loss_timeout_s:
            msg = "frame_loss_timeout_s must not exceed flame_loss_timeout_s"
            raise ValueError(msg)
        if self.flame_backed_threshold_K < self.flame_threshold_K:
            msg = "flame_backed_threshold_K must not be below flame_threshold_K"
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
