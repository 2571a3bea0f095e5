"""Config schema: one pydantic model per section, unknown keys rejected.

Every path is resolved against the folder of the config file that names it (see ``loader.py``);
calibration files must exist. Units are in the field names (``_m``, ``_s``, ``_K``, ``_deg``).
Sections: ``cameras``, ``base``, ``arm``, ``torch``, ``flame_fit``, ``safety``, ``mission``, ``sim``, ``plot``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

from pydantic import (
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)

from flamectl.config.unsafe import check_acknowledged

if TYPE_CHECKING:
    from flamectl.flame.params import FitParams

# the sections defined in their own modules, re-exported: ``flamectl.config.schema`` is the one entry
from flamectl.config.devices import (  # noqa: F401
    ArmConfig,
    BaseConfig,
    CamerasConfig,
    RgbdCameraConfig,
    ThermalCameraConfig,
    TorchConfig,
)
from flamectl.config.safety_config import KeepOutZone, SafetyConfig  # noqa: F401
from flamectl.config.section import CalibFile, ResolvedPath, Section  # noqa: F401

_AUTO_MEASURED = (
    "``auto``: arc or clothoid per fit, whichever explains the silhouettes better (opt-in; costs "
    "two fits, CPU 12 -> 23 ms per frame). Against arc: flame-sample per frame precision 0.857 -> "
    "0.872, 2-D IoU 0.727 -> 0.748, 3-D IoU 0.390 -> 0.448, tip 6.7 -> 5.6 cm; flamectl's "
    "simulator per frame (seeds 3-8, light and strong, 120 frames) 3-D IoU 0.478 -> 0.497, tip "
    "4.04 -> 4.02 cm; fused per burn flame-burst-sample 0.541 / 5.5 -> 0.537 / 5.8 cm (worse: why "
    "it is opt-in), simulator (15 burns) 0.507 / 4.9 -> 0.531 / 4.5 cm; Quick-start trials "
    "(run-trial --trials 5) with mission.flame_model auto 97.4 % / 1.36 cm (5/5 ok) against arc "
    "97.2 % / 1.71 cm; trials 1-4 at the same load, arc 97.3 / 97.1 / 99.9 / 95.9 %, 3.22 / 1.22 "
    "/ 0.53 / 2.58 cm, auto 94.7 / 99.8 / 100.0 / 94.2 %, 3.20 / 0.84 / 0.46 / 1.06 cm"
)
"""The measured figures of the ``auto`` flame model (the two model fields' descriptions)."""


class FlameFitConfig(Section):
    """Online flame estimation parameters (see :class:`flamectl.flame.FitParams` for meanings).

    Every field but ``model`` and ``threshold_K`` mirrors a FitParams field of the same name and
    default (a test keeps them equal).
    """

    model: Literal["arc", "line", "clothoid", "auto"] = Field(
        default="arc",
        description="centre curve; " + _AUTO_MEASURED,
    )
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
    cap_tip: bool = Field(
        default=False, description="close the fitted tube with a cap point at the flame's end"
    )
    fuse_cap_tip: bool = Field(
        default=False, description="close the fused burn fit's tube with a cap point at its end"
    )
    fuse_tip_closure: float = Field(
        default=0.0,
        ge=0,
        lt=1,
        description="close the fused fit's tip as a paraboloid over this last fraction (0.25); 0: off",
    )
    depth_scan_evals: int = Field(
        default=0, ge=0, description="line search of the tip's depth along cam0's ray; 0: off"
    )
    depth_scan_m: float = Field(default=0.10, gt=0, le=1.0)
    depth_prior_bend: float = Field(
        default=0.27, ge=0, description="prior std of the out-of-cam0-plane bend (tan); 0: off"
    )

    def fit_params(self) -> FitParams:
        """The :class:`flamectl.flame.FitParams` these settings describe (ConfigError if invalid)."""
        import dataclasses

        from flamectl.flame.params import FitParams

        names = {f.name for f in dataclasses.fields(FitParams)}
        return FitParams(**{k: v for k, v in self.model_dump().items() if k in names})


class MissionConfig(Section):
    """The weed-flaming trial (``flamectl run-trial``; stages in ``flamectl/mission``).

    Detection: ``detector`` ``exg`` (excess green + Otsu, no weights: ``exg_min``, ``min_weed_area_px``)
    or ``onnx`` (a YOLO-style model file ``onnx_model``; ``onnx_input_size`` [width, height] if the
    model's input is dynamic; ``onnx_class_ids`` the classes that are weeds, all if unset).
    Flame: ``flame_model`` used for aiming (``arc`` the paper's, ``line`` the baseline, opt-in
    ``clothoid`` and ``auto``: arc or clothoid per fit, figures in the field's description);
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
    flame_model: Literal["arc", "line", "clothoid", "auto"] = Field(
        default="arc",
        description="centre curve of the fits the aim uses (as flame_fit.model); " + _AUTO_MEASURED,
    )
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
    flame_estimate: Literal["median", "fused"] = Field(
        default="fused",
        description="the parking burn's flame: one joint fit of the burn's frames "
        "(flamectl/flame/fuse.py, the same fusion as flame-fit --fuse), or the consensus median "
        "of the per-frame fits",
    )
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
    survey_min_radius_m: float = Field(
        default=0.015,
        gt=0.0,
        le=0.5,
        description="a low plant off the rows the survey measures at least this large is a weed "
        "(the survey's far views under-measure thin plants; the close-up measures it again)",
    )
    resight_miss_m: float = Field(
        default=0.03, gt=0.0, le=0.5, description="a sighting miss past this re-estimates the flame"
    )
    reuse_estimate_s: float = Field(
        default=0.0,
        ge=0.0,
        le=3600.0,
        description="a stop takes no parking burn of its own when the plot's last flame estimate "
        "is at most this old (mission s) and no weed found it stale (a sighting miss, a changed "
        "wind); 0 (default): every stop estimates. Opt-in: at 60 s the default plots ran 1.8-4 s "
        "per weed faster but killed 9/15 weeds instead of 12/15 in seed 2 light and in seed 0 "
        "strong (the reused flame under-doses; the dwell's wind check finds no plausible fit to "
        "mark it stale)",
    )
    reuse_confirmed_only: bool = Field(
        default=True,
        description="with reuse_estimate_s: a stop reuses the last estimate only if the last "
        "weed's sighting burn, aimed with it, landed within resight_miss_m of the plan, and the "
        "stop faces within reuse_max_turn_deg of that estimate's parking burn. Measured with "
        "reuse_estimate_s 60, default plot seed 2 light: 27.5 s per weed against 27.6 without "
        "reuse, 11/15 killed against 12/15, precision 89.7 % against 91.3 %, offset 1.81 "
        "against 1.25 cm: of 3 reused stops, 2 had their first weed's sighting leave no hot "
        "spot, which estimated the flame again at that weed (no time saved); seed 0 strong: "
        "31.6 s per weed, 6 of 12 treated weeds killed (base 27.3 s, 12/15) before a false "
        "person stop at 379 s",
    )
    reuse_max_turn_deg: float = Field(
        default=45.0,
        ge=0.0,
        le=180.0,
        description="a reused estimate's parking burn faced at most this far from the stop "
        "(the flame fit's camera-borne errors turn with the body)",
    )
    keepout_at_planning: bool = Field(
        default=True,
        description="before the walk to a stop, predict each of its weeds' crop keep-out from "
        "the survey map with the flame estimate in hand (the weed's own check: default aim, "
        "turned away); a weed no plan clears is skipped 'too close to crop' without the walk",
    )
    keepout_plan_slack_m: float = Field(
        default=0.02,
        ge=0.0,
        le=0.5,
        description="a weed is skipped before the walk only when its best predicted plan falls "
        "this much short of the required clearance (the survey map's error); the others go on "
        "to their close-up, whose keep-out decides",
    )
    aim_turn_away: bool = Field(
        default=True,
        description="when the default aim would touch a crop, tilt the torch away from it "
        "(and try other nozzle heights) before skipping the weed",
    )
    aim_tilts_deg: tuple[Annotated[float, Field(gt=0.0, le=45.0)], ...] = Field(
        default=(10.0, 20.0, 30.0), description="torch tilts from straight down to try"
    )
    aim_max_shift_frac: float = Field(
        default=0.45,
        ge=0.0,
        le=1.0,
        description="the footprint moved off a crop by up to this fraction of the weed's radius",
    )
    aim_max_candidates: int = Field(
        default=16, ge=1, le=200, description="turned-away flaming poses tried per burn"
    )
    aim_nearest_roll: bool = Field(
        default=False,
        description="each weed's aim tries first the nozzle roll the arm reaches from its "
        "close-up with the smallest joint move (the parking burn's roll, preferred since, may "
        "turn the wrist round). Opt-in, not measured on a whole plot: on the default plot "
        "(seed 0 light) 2 of the 14 moves to the sighting pose were set by the wrist's roll, 12 "
        "by its pitch, which the roll does not change (expect about 0.2 s per weed); the one "
        "run with it stopped after 3 weeds on the torch supervisor's wall-clock timeout at "
        "load 23",
    )
    reestimate_no_hotspot: bool = Field(
        default=True,
        description="a sighting burn that left no hot spot has the weed's flame estimated again "
        "before its dwell",
    )
    aim_max_tip_reach_m: float | None = Field(
        default=0.05,
        ge=0.0,
        le=0.5,
        description="the plot's mission.max_tip_reach_m (None: the mission's): how far the "
        "extended flame may reach past the weed's top; shallower keeps the flame from spreading "
        "over the soil beside the weed (a wall jet), and the dose takes more aim points",
    )
    dose_max_dwell_s: float = Field(
        default=9.0,
        gt=0.0,
        le=60.0,
        description="a weed larger than the flame's footprint is dwelled on longer, up to this "
        "(and safety.max_burn_s): one burn, no more ignitions",
    )
    dose_max_points: int = Field(
        default=1,
        ge=1,
        le=12,
        description="aim points of one weed's dwell at most (1: one point, as the trial). More "
        "points re-ignite over ground the last point just heated, which the flame confirmation "
        "can take for a flame (then flame_lost stops the plot)",
    )
    dose_cover_frac: float = Field(
        default=0.35,
        gt=0.0,
        le=1.0,
        description="the dwell is lengthened (then aim points added) until the predicted lethal "
        "footprint covers this fraction of the weed's leaves (a pessimistic prediction: on the "
        "simulator's plots a weed predicted at 0.35 or more after 3 s was killed by them)",
    )
    dose_inset_m: float = Field(
        default=0.008,
        ge=0.0,
        le=0.1,
        description="the predicted heat footprint's edge this far in takes a lethal dose in one "
        "dwell",
    )
    dose_model: Literal["measured", "inset"] = Field(
        default="inset",
        description="how a dwell's lethal cover is predicted: 'measured' (opt-in), the burner's measured "
        "ground heating (flamectl/mission/dose_model.py: lethal and hot area by the visible "
        "tip's height above the weed and the dwell) as disks on the weed's leaves; 'inset', the "
        "aim planner's heat footprint inset by dose_inset_m (the earlier model: it does not see "
        "the weed's depth below the flame's tip). 12 lone simulated weeds in light wind "
        "(benchmarks/dose_ab.py): measured 12/12 killed, precision 96.8 %, mean dwell 3.8 s; "
        "inset 12/12, 95.1 %, 8.3 s. Default plots (15 weeds), measured against inset: seed 1 light "
        "10/15 killed against 15/15, precision 88.0 against 90.1 %, 27.8 against 30.4 s per weed "
        "(the shorter dwells' lethal disk does not tolerate the 3-4.5 cm aim errors of the weeds it "
        "missed); seed 2 light 12/15 against 12/15, 97.4 against 91.3 %, 25.9 against 27.6 s: "
        "opt-in until it keeps the kills",
    )
    dose_measured_min_cos: float = Field(
        default=0.7,
        ge=0.0,
        le=1.0,
        description="measured model: used only when the estimated flame's tip points at least "
        "this close to straight down (cosine; light wind 0.83-1.0, strong 0.2-0.55); a "
        "wind-bent flame's lethal region runs downwind of the aim, which the model's disk "
        "does not see (lone simulated weeds in 2.5-4.5 m/s: 2/8 killed vs 7/8 by the inset "
        "model), so it takes the inset model and the fixed tip band",
    )
    dose_reach_margin_m: float = Field(
        default=0.02,
        ge=0.0,
        le=0.1,
        description="measured model: the lethal cover predicted as if the visible tip ended "
        "this much higher (a flame's reach scatters 1-2 cm between flames and fits; with none, "
        "seed 0 light w10 got 2.5 s at a 4 cm standoff, predicted 0.71 of its leaves, got 0.18; "
        "12 lone simulated weeds, light wind: 2 cm lengthens the mean dwell 2.58 -> 3.83 s, the "
        "lowest lethal cover 0.69 -> 0.75, precision 97.7 -> 96.8 %)",
    )
    dose_lethal_cover: float = Field(
        default=0.65,
        gt=0.0,
        le=1.0,
        description="measured model: the dwell is the shortest whose lethal disk, moved "
        "dose_aim_error_m in its worst direction, covers this fraction of the weed's leaves",
    )
    dose_aim_error_m: float = Field(
        default=0.012,
        ge=0.0,
        le=0.1,
        description="measured model: how far the heat lands off the aim (the plots' mean hot "
        "spot offset, 1.1-1.3 cm)",
    )
    dose_min_dwell_s: float = Field(
        default=2.0,
        gt=0.0,
        le=60.0,
        description="measured model: the shortest dwell (a small weed near the tip takes less "
        "than mission.dwell_s, and heats less soil beside it)",
    )
    dose_min_precision: float = Field(
        default=0.95,
        gt=0.0,
        le=1.0,
        description="measured model: no dwell longer than the shortest whose predicted hot spot "
        "(15 K) has less than this share inside the weed's box",
    )
    dose_aim_standoff: bool = Field(
        default=True,
        description="measured model: the aim puts the visible flame's tip at the height above "
        "the weed (in dose_standoff_m) whose measured dose kills it soonest with its hot spot "
        "inside its box (a large weed gets the flame lower, a small one higher), instead of the "
        "fixed aim_max_tip_reach_m band",
    )
    dose_standoff_m: tuple[float, float] = Field(
        default=(0.02, 0.06),
        description="measured model: the visible tip's heights above the weed's top (m) the aim "
        "may choose from (below 0 the flame runs into the weed as a wall jet)",
    )
    dose_max_spill: float = Field(
        default=0.1,
        ge=0.0,
        le=1.0,
        description="a further aim point's lethal footprint at most this fraction off the canopy",
    )
    dose_min_gain: float = Field(
        default=0.08,
        gt=0.0,
        le=1.0,
        description="a further aim point must cover at least this fraction of the canopy more",
    )
    resight_closer: bool = Field(
        default=True,
        description="a weed whose sighting (and the one after the re-estimate) left no hot spot "
        "is sighted once more with the flame's visible tip at its top (the nozzle lower)",
    )
    sighting_near_only: bool = Field(
        default=True,
        description="the sighting's hot spot: only the heat that comes within "
        "max_sighting_shift_m of the planned footprint (the rest in view is an earlier burn's)",
    )
    sighting_hotspot_scaled: bool = Field(
        default=True,
        description="the sighting burn's hot spot is heat above the verification's "
        "hotspot_delta_K scaled by sighting_s / dwell_s (its shorter burn heats that much "
        "less), but at least sighting_hotspot_floor_K",
    )
    sighting_hotspot_floor_K: float = Field(
        default=6.0,
        gt=0.0,
        le=50.0,
        description="the sighting's hot-spot threshold never below this rise over the image "
        "median (the unflamed soil's texture stays a few K under it)",
    )
    dwell_unsighted: bool = Field(
        default=False,
        description="dwell even where the sighting burn (and the one after the flame's "
        "re-estimate) left no hot spot on the weed: where that flame lands is unknown",
    )
    rewind_tip_m: float = Field(
        default=0.025,
        gt=0.0,
        le=0.5,
        description="the dwell's fitted flame this far (horizontally, beyond its noise) from the "
        "predicted one re-estimates the flame (a changed wind)",
    )
    rewind_bend_deg: float = Field(
        default=35.0, gt=0.0, le=180.0, description="the fitted bend turned this far re-estimates"
    )
    rewind_min_bend_m: float = Field(
        default=0.02, gt=0.0, le=0.5, description="bends smaller than this have no direction"
    )
    sim_weeds: int = Field(default=15, ge=0, le=400)
    sim_crop_spacing_m: float = Field(default=0.45, gt=0.1, le=3.0)
    sim_in_row_fraction: float = Field(default=0.15, ge=0.0, le=1.0)
    sim_weed_xyr: tuple[tuple[float, float, float], ...] | None = Field(
        default=None, description="hand-placed weeds (x, y, radius m) instead of sim_weeds drawn"
    )
    sim_wind_drift_tau_s: float = Field(
        default=240.0, gt=1.0, le=7200.0, description="time constant of the wind's slow drift"
    )
    sim_wind_drift_direction_deg: float = Field(
        default=20.0, ge=0.0, le=180.0, description="std of the drifting wind direction"
    )
    sim_wind_drift_log_speed: float = Field(
        default=0.25, ge=0.0, le=2.0, description="std of the log of the drifting wind speed"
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

    @field_validator("safety")
    @classmethod
    def _acknowledged(cls, safety: SafetyConfig) -> SafetyConfig:
        # a config (file) must acknowledge every weakening it sets; bare SafetyConfig() values
        # built in code (test fixtures) are not configs and are not checked here
        check_acknowledged(safety)
        return safety

    def uses_simulator(self) -> bool:
        """True if any device is simulated (they then share one simulated world)."""
        backends = [self.cameras.cam0.backend, self.cameras.cam1.backend, self.base.backend]
        backends += [self.arm.backend, self.torch.backend]
        if self.cameras.rgbd is not None:
            backends.append(self.cameras.rgbd.backend)
        return "sim" in backends
