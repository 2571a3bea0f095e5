"""The run-wide state of one ``run-plot`` invocation (:class:`PlotRun`: plot folder, robot, status
callback, the caches every stage shares) and the unit runner: one trial folder in one
:class:`~flamectl.safety.TorchController` context. Stage code lives in :mod:`.plot_survey`,
:mod:`.plot_stop` and :mod:`.plot_weed`; the pipeline in :mod:`.plot`."""

from __future__ import annotations

import signal
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from flamectl.config.schema import Config, PlotConfig
from flamectl.errors import GeometryError
from flamectl.hardware.interfaces import Pose2D
from flamectl.io.atomic import to_jsonable
from flamectl.mission.closing import DEBUG_LOG, report_failure
from flamectl.mission.context import ArmSeed, NotATarget, RunCache, StageContext, StageError
from flamectl.mission.detect import make_detector
from flamectl.mission.plan_base import PlanningError
from flamectl.mission.plot_log import PlotDir
from flamectl.mission.plot_map import MapPlant
from flamectl.mission.plot_reach import in_flaming_reach
from flamectl.mission.plot_truth import crop_heat, weed_truth
from flamectl.mission.runner import RunInterrupted, fit_params_for
from flamectl.mission.trialdir import TrialDir

TOO_CLOSE = "too close to crop"
OnStatus = Callable[[dict[str, Any]], None]


class TooCloseToCrop(StageError):
    """Every flaming plan of the weed would heat a crop (the weed is skipped)."""


class PlotRun:
    """One invocation on one plot folder (a new plot or a resumed one): run-wide state only."""

    def __init__(
        self,
        config: Config,
        plot: PlotConfig,
        robot: Any,
        pd: PlotDir,
        inject: Sequence[str],
        on_status: OnStatus | None,
    ) -> None:
        self.config, self.plot, self.robot, self.pd = config, plot, robot, pd
        self.inject = list(inject)
        self.on_status = on_status
        self.cache = RunCache()
        self.arm_seed = ArmSeed()
        self.detector = make_detector(config.mission)
        self.fit_params = fit_params_for(config)
        self.injector: Any = None
        self.units = 0
        self.current: dict[str, Any] = {}
        self.rgbd_camera: Any = None
        # a weed already in the arm's flaming workspace from the stop: reached, not walked to
        self.in_reach = in_flaming_reach

    # -- status ------------------------------------------------------------------------
    def status(self, **kw: Any) -> None:
        self.current.update(kw)
        if self.on_status is not None:
            self.on_status(dict(self.current))

    def start_faults(self) -> None:
        if not self.inject:
            self.injector = None
            return
        from flamectl.safety.faults import FaultInjector, parse_faults

        inj = FaultInjector(
            parse_faults(self.inject),
            self.pd.events,
            self.robot.clock,
            world=self.robot.sim,
            torch_backend=self.config.torch.backend,
        )
        inj.start()
        self.injector = inj

    # -- units: one trial folder in one torch-controller context ---------------------------
    def unit(self, name: str, fn: Callable[[StageContext], dict[str, Any]]) -> dict[str, Any]:
        """Run ``fn`` in a new trial folder ``name``; a stage failure is the unit's result
        (``status: aborted`` with ``outcome``), anything else finalises the folder and re-raises."""
        from flamectl.safety import TerminatedBySignal, TorchController, install_signal_handlers

        self.units += 1
        robot = self.robot
        td = TrialDir(
            self.pd.unit_path(name),
            self.units,
            now=robot.clock.now,
            thermal_scale_K=self.config.cameras.recording_scale_K,
            meta={"plot": str(self.pd.root), "unit": name, "seed": self.config.sim.seed},
        )
        td.events.emit("trial_start", trial=self.units, unit=name)
        fields: dict[str, Any] = {}
        try:
            with (
                TorchController.from_config(robot, self.config, td.events) as torch,
                install_signal_handlers(torch),
            ):
                if self.injector is not None:
                    self.injector.attach(torch)
                ctx = self._context(td, torch)
                _ = ctx.ik
                fields = fn(ctx)
                td.events.emit("base_pose", **pose_record(robot.base.pose()))
        except (TooCloseToCrop, NotATarget) as err:
            outcome = "skipped"
            reason = TOO_CLOSE if isinstance(err, TooCloseToCrop) else f"not a weed: {err}"
            return _end_unit(td, outcome, reason, err)
        except (StageError, PlanningError, GeometryError) as err:
            return _end_unit(td, "failed", f"{type(err).__name__}: {err}", err)
        except TerminatedBySignal as err:
            td.events.emit("aborted", reason="interrupted")
            td.finalise("aborted", f"interrupted by {signal.Signals(err.signum).name}")
            raise RunInterrupted(err.signum) from err
        except BaseException as err:
            td.events.emit("aborted", reason=str(err))
            td.finalise("aborted", f"{type(err).__name__}: {err}")
            raise
        td.events.emit("trial_end", status="ok")
        private = {k: fields.pop(k) for k in list(fields) if k.startswith("_")}
        out = dict(td.finalise("ok", None, outcome="ok", **fields))
        out.update(private, _td=td)
        return out

    def _context(self, td: TrialDir, torch: Any) -> StageContext:
        return StageContext(
            self.robot,
            self.config,
            td,
            torch,
            self.detector,
            self.fit_params,
            self.cache,
            flame_model=self.config.mission.flame_model,
            on_stage=lambda n, d: self.status(stage=n, detail=d),
            poll=self.injector.poll if self.injector is not None else None,
            on_weed=lambda p: None,
            seed=self.arm_seed,
        )

    def rgbd(self, ctx: StageContext) -> Any:
        """The RGB-D colour camera's intrinsics (of the survey's frames; one frame if resumed)."""
        if self.rgbd_camera is None:
            if ctx.robot.rgbd is None:
                msg = "the plot needs the end-effector RGB-D camera (cameras.rgbd)"
                raise StageError(msg)
            self.rgbd_camera = ctx.robot.rgbd.read(timeout_s=2.0).intrinsics
        return self.rgbd_camera

    # -- truth (simulator; never read by the mission) -------------------------------------
    def truth_after(self, ctx: StageContext, unit: str, w: MapPlant | None) -> None:
        if getattr(self.robot, "sim", None) is None:
            return
        try:
            rec: dict[str, Any] = {"unit": unit, "t": round(ctx.robot.clock.now(), 3)}
            rec["crop_hot_cm2"] = crop_heat(self.robot)
            if w is not None:
                rec.update(weed_truth(self.robot, ctx.td, w))
            self.pd.truth(to_jsonable(rec))
        except Exception as err:  # scoring must never stop the mission
            report_failure("ground-truth scoring failed", err, self.pd.root / DEBUG_LOG)


def _end_unit(td: TrialDir, outcome: str, reason: str, err: Exception) -> dict[str, Any]:
    extra = dict(getattr(err, "fields", {}) or {})
    td.events.emit("aborted", reason=reason)
    td.events.emit("trial_end", status="aborted")
    out = dict(td.finalise("aborted", reason, outcome=outcome, **extra))
    out["_td"] = td
    return out


def walk(ctx: StageContext, goal: Pose2D) -> None:
    """Arm stowed, walk to ``goal``; the arrival logged (``base_arrived``, as the approach does)."""
    ctx.stow()
    ctx.robot.base.walk_to(goal, timeout_s=ctx.config.base.walk_timeout_s)
    ctx.ev.emit("base_arrived", pose=pose_record(ctx.robot.base.pose()))


def pose_record(p: Pose2D) -> dict[str, float]:
    return {"x": round(p.x, 4), "y": round(p.y, 4), "yaw": round(p.yaw, 4)}


def dist(a: Sequence[float], b: Sequence[float]) -> float:
    return float(np.hypot(float(a[0]) - float(b[0]), float(a[1]) - float(b[1])))
