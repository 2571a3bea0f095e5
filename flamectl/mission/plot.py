"""``flamectl run-plot``: flame every weed of a plot, keep the crops unharmed, resume after any stop.

The pipeline, on the stage modules of the single-weed trial (:mod:`.trial`):

1. **survey** (folder ``survey/``): walk the corridors between the rows, look ahead and to both
   sides with the RGB-D camera (:func:`.camera_poses.look_at_ground`, :func:`.localize.locate_scene`),
   merge the plants of every view into one map in odom (:mod:`.plot_map`); written to plot.json
   before any gas opens.
2. **plan** (:mod:`.plot_plan`): base stops by a set cover of the weeds, a tour through them.
3. **at each stop** (folder ``stop-NN``): walk there, one flame estimate (the parking burn,
   :func:`.flame_estimate.estimate_flame`) serves every weed of the stop; a sighting miss past
   ``plot.resight_miss_m`` estimates again before the next weed.
4. **per weed** (folder ``weed-ID``): the approach and close-up (:func:`.approach.approach`), the
   aim (:func:`.flaming_plan.plan_flaming`, the map's crops added as neighbours so the planner
   turns the flame off them), the **crop keep-out** (:mod:`.keepout`) before the sighting burn and
   before the dwell — a weed whose every plan would touch a crop is skipped ``too close to crop`` —,
   the sighting (:func:`.sighting.sight`), ``dwell_start`` logged, the dwell
   (:func:`.flaming.dwell`), the verification (:func:`.verification.verify`).

Every folder is a trial folder (:mod:`.trialdir`) run inside its own
:class:`~flamectl.safety.TorchController` context (the gas closed first on any exit). A weed that a
stage cannot do (not found, unreachable, no flame fit, too close to a crop) fails or is skipped
and the plot goes on; anything else — a safety or hardware fault, a signal — stops the plot
(gas closed, ``result.json`` says ``stopped`` with the reason, :class:`PlotStopped` raised). The
never-twice rule and the folder layout: :mod:`.plot_log`.

Ground truth (simulator only) is scored after each weed into ``truth.jsonl``, never read by the
mission (:mod:`.plot_truth`).
"""

from __future__ import annotations

import datetime as _dt
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from flamectl.config.schema import Config, PlotConfig
from flamectl.errors import FlamectlError, GeometryError, MissionAborted
from flamectl.hardware.interfaces import Pose2D
from flamectl.io.atomic import to_jsonable
from flamectl.mission.approach import approach
from flamectl.mission.camera_poses import look_at_ground
from flamectl.mission.closing import DEBUG_LOG, close_robot, report_failure
from flamectl.mission.context import ArmSeed, NotATarget, RunCache, StageContext, StageError
from flamectl.mission.detect import make_detector
from flamectl.mission.flame_estimate import FlameEstimate, estimate_flame
from flamectl.mission.flaming import dwell
from flamectl.mission.flaming_plan import FlamingPlan, plan_flaming
from flamectl.mission.keepout import Canopy, Clearance, clearance
from flamectl.mission.localize import PlantLocation, SceneLocation, locate_scene
from flamectl.mission.plan_base import BodyShape, PlanningError
from flamectl.mission.plot_log import PlotDir, PlotLogError, read_header, state_of
from flamectl.mission.plot_map import MapPlant, PlotMap, as_location, merge_views
from flamectl.mission.plot_plan import Reach, Stop, plan_stops, walk_lines
from flamectl.mission.plot_result import plot_result
from flamectl.mission.plot_truth import crop_heat, finish_truth, map_truth, weed_truth
from flamectl.mission.runner import RunInterrupted, apply_overrides, fit_params_for
from flamectl.mission.sighting import sight
from flamectl.mission.survey import Target, touches_border
from flamectl.mission.trialdir import TrialDir
from flamectl.mission.verification import verify

TOO_CLOSE = "too close to crop"
SURVEY_STEP_M = 0.6
OnStatus = Callable[[dict[str, Any]], None]


class PlotStopped(MissionAborted):
    """A fault or a signal stopped the plot (the gas closed first); ``--resume`` continues it."""

    def __init__(self, msg: str, exit_code: int = 3, root: Path | None = None) -> None:
        super().__init__(msg)
        self.exit_code = exit_code
        self.root = root


class TooCloseToCrop(StageError):
    """Every flaming plan of the weed would heat a crop (the weed is skipped)."""


@dataclass
class PlotOutcome:
    """The plot folder and its result.json content."""

    root: Path
    result: dict[str, Any]
    weeds: list[dict[str, Any]] = field(default_factory=list)


def new_plot_dir(out: Path, now: _dt.datetime | None = None) -> Path:
    """``out/plot-YYYYmmdd-HHMMSS[-N]`` (never an existing one)."""
    now = now or _dt.datetime.now()
    base = Path(out) / now.strftime("plot-%Y%m%d-%H%M%S")
    p, k = base, 2
    while p.exists():
        p = base.with_name(f"{base.name}-{k}")
        k += 1
    return p


def plot_config(
    config: Config,
    *,
    rows: int | None = None,
    length_m: float | None = None,
    weeds: int | None = None,
) -> PlotConfig:
    """The plot to treat: the config's ``plot:`` section, else (simulator) the default plot of
    ``rows`` × ``length_m`` with ``weeds`` weeds. Flags override the simulator's plot only."""
    if config.plot is not None and not config.uses_simulator():
        return config.plot
    if config.plot is not None and rows is None and length_m is None and weeds is None:
        return config.plot
    if not config.uses_simulator():
        msg = "run-plot: the config has no plot: section (boundary and rows in odom)"
        raise FlamectlError(msg)
    base = PlotConfig.for_simulator(rows or 2, length_m or 6.0, 15 if weeds is None else weeds)
    if config.plot is not None:  # the config's settings, the flags' layout
        keep = config.plot.model_dump(exclude={"boundary", "rows", "sim_weeds"})
        base = PlotConfig(boundary=base.boundary, rows=base.rows, sim_weeds=base.sim_weeds, **keep)
    return base


# ----------------------------------------------------------------------------------- running
def run_plot(
    config: Config,
    *,
    plot: PlotConfig | None = None,
    out: Path = Path("plots"),
    resume: Path | None = None,
    inject: Sequence[str] = (),
    on_status: OnStatus | None = None,
    open_robot: Callable[[Config, int], Any] | None = None,
) -> PlotOutcome:
    """Treat a plot into a new plot folder under ``out``, or continue ``resume`` (see the module
    docstring). Raises :class:`PlotStopped` when a fault or a signal stopped it."""
    if resume is not None:
        head = read_header(resume)  # one line if it is no plot folder; nothing written yet
        state_of(resume)  # a damaged event log is refused before anything is appended
        try:
            plot = PlotConfig.model_validate(head["plot"])
        except ValueError as err:
            msg = f"{Path(resume) / 'plot.json'}: damaged plot log (field 'plot': {err})"
            raise PlotLogError(" ".join(msg.split())) from err
        config = apply_overrides(
            config,
            seed=int(head["seed"]),
            wind=head.get("wind"),
            flame_model=head.get("flame_model"),
        )
    elif plot is None:
        plot = plot_config(config)
    config = config.model_copy(update={"plot": plot})
    from flamectl.flame.tube_jit import warm_up

    warm_up()  # the flame fit's kernels compiled now, not in the first fit with the gas open
    clock: list[Any] = [None]

    def now() -> float:
        return float(clock[0].now()) if clock[0] is not None else 0.0

    if resume is not None:
        pd = PlotDir.open(Path(resume), now)
    else:
        header = {
            "plot": plot.model_dump(mode="json"),
            "seed": config.sim.seed,
            "wind": config.sim.wind if config.uses_simulator() else None,
            "flame_model": config.mission.flame_model,
            "inject": list(inject),
            "config_file": str(config.source) if config.source else None,
            "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        }
        pd = PlotDir.create(new_plot_dir(out), header, now)
    opener = open_robot or _open_robot
    robot = opener(config, int(config.sim.seed))
    clock[0] = robot.clock
    run = _PlotRun(config, plot, robot, pd, inject, on_status)
    try:
        return run.run()
    finally:
        pd.close()


def _open_robot(config: Config, seed: int) -> Any:
    from flamectl.hardware.registry import open_robot

    return open_robot(config, seed=seed)


class _Signals:
    """SIGINT/SIGTERM between torch uses → TerminatedBySignal (each controller installs its own
    handlers, which close the gas first, around its use)."""

    def __enter__(self) -> _Signals:
        self.previous: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self.previous[s] = signal.signal(s, self._handler)
        return self

    def _handler(self, signum: int, frame: object) -> None:
        from flamectl.safety import TerminatedBySignal

        raise TerminatedBySignal(signum)

    def __exit__(self, *exc: object) -> None:
        for s, h in self.previous.items():
            signal.signal(s, h)


class _PlotRun:
    """One invocation on one plot folder (a new plot or a resumed one)."""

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
        self.flame: FlameEstimate | None = None
        self.flame_stale = False
        self.current: dict[str, Any] = {}
        self.rgbd_camera: Any = None

    # -- status ------------------------------------------------------------------------
    def status(self, **kw: Any) -> None:
        self.current.update(kw)
        if self.on_status is not None:
            self.on_status(dict(self.current))

    # -- the whole plot ------------------------------------------------------------------
    def run(self) -> PlotOutcome:
        pd, ev = self.pd, self.pd.events
        state = pd.state()
        ev.emit("resumed" if state.runs else "plot_start", run=state.runs + 1, inject=self.inject)
        stop_reason: str | None = None
        exit_code = 3
        try:
            with _Signals():
                self.injector = self._faults()
                self.robot.base.stand()
                pmap = self._map()
                stops = self._plan(pmap)
                for stop in stops:
                    todo = [w for w in stop.weeds if not pd.state().done(w)]
                    if not todo:
                        continue
                    self._stop(stop, pmap, todo)
                ev.emit("plot_end")
        except RunInterrupted as err:
            stop_reason, exit_code = str(err), err.exit_code
        except KeyboardInterrupt as err:
            signum = int(getattr(err, "signum", signal.SIGINT))
            stop_reason = f"interrupted by {signal.Signals(signum).name}"
            exit_code = 128 + signum
        except FlamectlError as err:
            stop_reason = f"{type(err).__name__}: {err}"
            exit_code = int(getattr(err, "exit_code", 3)) or 3
        except Exception as err:
            stop_reason = f"internal error: {type(err).__name__}: {err}"
            report_failure("the plot failed", err, pd.root / DEBUG_LOG)
        finally:
            close_robot(self.robot, ev, pd.root / DEBUG_LOG)
        if stop_reason is not None:
            ev.emit("plot_stopped", reason=stop_reason)
        result = self._result(stop_reason)
        self.status(stage="done" if stop_reason is None else "stopped", detail=stop_reason or "")
        outcome = PlotOutcome(pd.root, result, result.get("weeds", []))
        if stop_reason is not None:
            raise PlotStopped(
                f"the plot stopped: {stop_reason} (gas closed; continue with --resume {pd.root})",
                exit_code,
                pd.root,
            )
        return outcome

    def _faults(self) -> Any:
        if not self.inject:
            return None
        from flamectl.safety.faults import FaultInjector, parse_faults

        inj = FaultInjector(
            parse_faults(self.inject),
            self.pd.events,
            self.robot.clock,
            world=self.robot.sim,
            torch_backend=self.config.torch.backend,
        )
        inj.start()
        return inj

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
            meta={"plot": str(self.pd.root), "unit": name, "seed": self.config.sim.seed},
        )
        td.events.emit("trial_start", trial=self.units, unit=name)
        fields: dict[str, Any] = {}
        weed: list[PlantLocation | None] = [None]
        try:
            with (
                TorchController.from_config(robot, self.config, td.events) as torch,
                install_signal_handlers(torch),
            ):
                if self.injector is not None:
                    self.injector.attach(torch)
                ctx = StageContext(
                    robot,
                    self.config,
                    td,
                    torch,
                    self.detector,
                    self.fit_params,
                    self.cache,
                    flame_model=self.config.mission.flame_model,
                    on_stage=lambda n, d: self.status(stage=n, detail=d),
                    poll=self.injector.poll if self.injector is not None else None,
                    on_weed=lambda p: weed.__setitem__(0, p),
                    seed=self.arm_seed,
                )
                _ = ctx.ik
                fields = fn(ctx)
                td.events.emit("base_pose", **_pose_record(robot.base.pose()))
        except (TooCloseToCrop, NotATarget) as err:
            outcome = "skipped"
            reason = TOO_CLOSE if isinstance(err, TooCloseToCrop) else f"not a weed: {err}"
            return self._end_unit(td, outcome, reason, err)
        except (StageError, PlanningError, GeometryError) as err:
            return self._end_unit(td, "failed", f"{type(err).__name__}: {err}", err)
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

    def _end_unit(self, td: TrialDir, outcome: str, reason: str, err: Exception) -> dict[str, Any]:
        extra = dict(getattr(err, "fields", {}) or {})
        td.events.emit("aborted", reason=reason)
        td.events.emit("trial_end", status="aborted")
        out = dict(td.finalise("aborted", reason, outcome=outcome, **extra))
        out["_td"] = td
        return out

    # -- survey and map ------------------------------------------------------------------
    def _map(self) -> PlotMap:
        head = self.pd.header
        if head.get("map") is not None:
            return PlotMap.from_record(head["map"])
        self.status(stop=None, weed=None, stage="survey", detail="")
        res = self.unit("survey", self._survey)
        if res.get("status") != "ok":
            msg = f"survey: {res.get('reason')}"
            raise StageError(msg)
        pmap = PlotMap.from_record(res["map"])
        self.pd.update_header(map=pmap.to_record())
        if getattr(self.robot, "sim", None) is not None:
            self.pd.truth({"unit": "survey", "map": map_truth(self.robot, pmap.weeds)})
        self.pd.events.emit(
            "survey_done", weeds=len(pmap.weeds), crops=len(pmap.crops), plants=len(pmap.plants)
        )
        return pmap

    def _survey(self, ctx: StageContext) -> dict[str, Any]:
        located: list[PlantLocation] = []
        ground = [0.0]
        body = BodyShape()
        for pose in self._survey_poses():
            g = self._clear_pose(pose, located, ground[0], body)
            ctx.stage("survey", f"walking to ({g.x:.2f}, {g.y:.2f})")
            walk(ctx, g)
            for scene in self._survey_views(ctx, ground):
                located.extend(
                    p for p in scene.plants if not touches_border(p.detection.bbox, scene.shape)
                )
        ctx.stow()
        pmap = merge_views(located, ground[0], self.plot, ctx.m)
        ctx.ev.emit("survey_map", **pmap.to_record())
        return {"map": pmap.to_record()}

    def _survey_poses(self) -> Iterator[Pose2D]:
        """Along every walk line, alternating direction (a boustrophedon), every 0.6 m."""
        for k, ln in enumerate(walk_lines(self.plot.rows)):
            a, b = (ln if k % 2 == 0 else ln[::-1]).astype(float)
            L = float(np.linalg.norm(b - a))
            d = (b - a) / max(L, 1e-9)
            yaw = float(np.arctan2(d[1], d[0]))
            for s in np.arange(-0.9, L - 0.6, SURVEY_STEP_M):
                p = a + s * d
                yield Pose2D(float(p[0]), float(p[1]), yaw, "odom")

    def _clear_pose(
        self, pose: Pose2D, plants: list[PlantLocation], ground_z: float, body: BodyShape
    ) -> Pose2D:
        """``pose``, or the nearest sideways shift of it whose feet keep clear of the plants."""
        c, s = np.cos(pose.yaw), np.sin(pose.yaw)
        for off in (0.0, 0.08, -0.08, 0.16, -0.16, 0.24, -0.24):
            g = Pose2D(pose.x - s * off, pose.y + c * off, pose.yaw, "odom")
            if not any(
                body.covers(g, p.center_odom[:2], p.radius_m, float(p.center_odom[2] - ground_z))
                for p in plants
            ):
                return g
        return pose

    def _survey_views(self, ctx: StageContext, ground: list[float]) -> Iterator[SceneLocation]:
        ch = ctx.chain()
        arm_p = ch.T_odom_arm[:3, 3]
        yaw = float(np.arctan2(ch.T_odom_body[1, 0], ch.T_odom_body[0, 0]))
        fwd = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        left = np.array([-fwd[1], fwd[0], 0.0])
        for lat in (0.0, 0.6, -0.6):  # the corridor, and each row beside it
            gp = arm_p + 0.95 * fwd + lat * left
            gp[2] = ground[0]
            d = gp - arm_p
            d[2] = 0.0
            d /= max(float(np.linalg.norm(d)), 1e-9)
            eyes = [
                arm_p + f * d + np.array([0.0, 0.0, up])
                for f, up in ((0.5, 0.15), (0.4, 0.25), (0.6, 0.05))
            ]
            q = look_at_ground(ctx, gp, eyes)
            if q is None:
                continue
            ctx.move_q(q)
            frame, T = ctx.read_rgbd("survey")
            self.rgbd_camera = frame.intrinsics
            scene = locate_scene(frame.color_bgr, frame.depth_m, frame.intrinsics, T, ctx.detector)
            if scene.ground_z is not None:
                ground[0] = scene.ground_z
            yield scene

    # -- plan ----------------------------------------------------------------------------
    def _plan(self, pmap: PlotMap) -> list[Stop]:
        head = self.pd.header
        if head.get("plan") is not None:
            return [Stop.from_record(s) for s in head["plan"]["stops"]]
        t = time.perf_counter()
        arm_xy = self.robot.extrinsics["T_body_arm"][:2, 3]
        weeds = {w.id: np.asarray(w.xy) for w in pmap.weeds}
        plants = [(np.asarray(p.xy), p.radius_m) for p in pmap.plants]
        pose = self.robot.base.pose()
        stops, unreachable = plan_stops(
            weeds,
            plants,
            self.plot.rows,
            Reach((float(arm_xy[0]), float(arm_xy[1]))),
            (pose.x, pose.y, pose.yaw),
        )
        plan = {
            "stops": [s.to_record() for s in stops],
            "unreachable": unreachable,
            "planning_s": round(time.perf_counter() - t, 4),
        }
        self.pd.update_header(plan=plan)
        self.pd.events.emit("plan", **plan)
        for w in unreachable:
            self.pd.events.emit(
                "weed_end", weed=w, outcome="skipped", reason="no base stop reaches it"
            )
        return stops

    # -- a stop --------------------------------------------------------------------------
    def _stop(self, stop: Stop, pmap: PlotMap, todo: list[str]) -> None:
        self.pd.events.emit("stop", index=stop.index, pose=list(stop.pose), weeds=todo)
        self.status(stop=stop.index, weed=None)
        res = self.unit(f"stop-{stop.index:02d}", lambda ctx: self._estimate(ctx, stop, pmap))
        self.flame = res.get("_flame") if res.get("status") == "ok" else None
        if self.flame is None:
            for w in todo:
                self.pd.events.emit(
                    "weed_end",
                    weed=w,
                    outcome="failed",
                    reason=f"no flame estimate: {res.get('reason')}",
                )
            return
        self.flame_stale = False
        for wid in todo:
            if self.pd.state().done(wid):
                continue
            if self.flame_stale:
                res = self.unit(
                    f"stop-{stop.index:02d}",
                    lambda ctx: self._estimate(ctx, stop, pmap, go=False),
                )
                if res.get("status") == "ok":
                    self.flame = res["_flame"]
                self.flame_stale = False
            self._weed(pmap, pmap.weed(wid))

    def _estimate(
        self, ctx: StageContext, stop: Stop, pmap: PlotMap, go: bool = True
    ) -> dict[str, Any]:
        """The stop's flame estimate: at the stop pose, else a little further along (no safe
        parking pose with plants all round), else the previous stop's estimate."""
        x, y, yaw = stop.pose
        shifts = (0.0, 0.35, -0.35) if go else (None,)
        last: StageError | None = None
        for ahead in shifts:
            if ahead is not None:
                g = Pose2D(x + ahead * np.cos(yaw), y + ahead * np.sin(yaw), yaw, "odom")
                ctx.stage("base", f"walking to stop {stop.index}" + (" (shifted)" if ahead else ""))
                walk(ctx, g)
            here = ctx.robot.base.pose()
            near = [
                as_location(p, 0.03) for p in pmap.plants if _dist(p.xy, (here.x, here.y)) < 1.5
            ]
            try:
                flame = estimate_flame(ctx, "flame_fit", pmap.ground_z, near, self.flame)
            except StageError as err:
                last = err
                continue
            self._truth_after(ctx, f"stop-{stop.index:02d}", None)
            return {"_flame": flame}
        if self.flame is None:
            assert last is not None
            raise last
        # no safe parking pose near this stop: the last estimate serves (the wind changes slowly)
        ctx.ev.emit("flame_update_skipped", reason=str(last))
        return {"_flame": self.flame}

    # -- a weed --------------------------------------------------------------------------
    def _weed(self, pmap: PlotMap, w: MapPlant) -> None:
        ev = self.pd.events
        ev.emit("weed_start", weed=w.id, xy=list(w.xy))
        self.status(weed=w.id, stage="approach", detail="")
        res = self.unit(f"weed-{w.id}", lambda ctx: self._treat(ctx, pmap, w))
        outcome = res.get("outcome", "failed")
        rec = {
            k: res.get(k)
            for k in ("precision", "center_offset_cm", "weed_center_odom", "hotspot_center_odom")
        }
        ev.emit(
            "weed_end",
            weed=w.id,
            outcome=outcome,
            reason=res.get("reason"),
            folder=res["_td"].root.name if "_td" in res else None,
            burn_s=res.get("burn_s"),
            **rec,
        )

    def _treat(self, ctx: StageContext, pmap: PlotMap, w: MapPlant) -> dict[str, Any]:
        m = ctx.m
        flame = self.flame
        assert flame is not None
        others = [as_location(p) for p in pmap.plants if p.id != w.id and _dist(p.xy, w.xy) < 1.0]
        plant = as_location(w)
        scene = SceneLocation([plant, *others], pmap.ground_z, np.eye(4), None)
        cam = self._rgbd_camera(ctx)
        cu = approach(ctx, Target(plant, scene, pmap.ground_z, cam), flame)
        # the map's crops as neighbours: the aim planner keeps the flame off them
        crops_near = [
            as_location(p, self.plot.crop_margin_m)
            for p in pmap.crops
            if _dist(p.xy, tuple(cu.weed.center_odom[:2])) < 0.8
        ]
        cu_k = replace(cu, neighbours=(*cu.neighbours, *crops_near))
        canopies = [*pmap.canopies(), *self._row_neighbours(cu)]
        plan = plan_flaming(ctx, cu_k, flame)
        gap = self._check(
            ctx, plan, cu.ground_z, canopies, "sighting" if m.sighting_s > 0 else "dwell"
        )
        if not gap.ok(self.plot.crop_margin_m):
            raise TooCloseToCrop(
                f"{TOO_CLOSE}: the flame would come {gap.gap_m * 100:.1f} cm from crop "
                f"{gap.crop} (margin {self.plot.crop_margin_m * 100:.0f} cm)"
            )
        corrected = False
        if m.sighting_s > 0:
            plan2, corrected = sight(ctx, cu_k, plan)
            sightings = ctx.ev.of("sighting")
            miss = sightings[-1].get("miss_m") if sightings else None
            if miss is not None and float(np.hypot(*miss)) > self.plot.resight_miss_m:
                self.flame_stale = True  # the next weed of this stop estimates the flame again
            if corrected:
                gap2 = self._check(ctx, plan2, cu.ground_z, canopies, "dwell")
                if gap2.ok(self.plot.crop_margin_m):
                    plan = plan2
                else:
                    corrected = False  # the corrected aim would heat a crop: the first one stands
                    ctx.ev.emit("keepout_kept_first_plan", **gap2.to_record())
        # never twice: logged (fsync'd) in the plot's events before the gas opens for the dwell
        self.pd.events.emit("dwell_start", weed=w.id, folder=ctx.td.root.name)
        burned = dwell(ctx, plan)
        out = verify(ctx, cu).to_record()
        ctx.td.update_result(**out)  # (the truth scoring reads the located weed from it)
        ctx.stow()
        self._truth_after(ctx, w.id, w)
        return {**out, "burn_s": round(burned, 3), "sighting_corrected": corrected}

    def _rgbd_camera(self, ctx: StageContext) -> Any:
        """The RGB-D colour camera's intrinsics (of the survey's frames; one frame if resumed)."""
        if self.rgbd_camera is None:
            if ctx.robot.rgbd is None:
                msg = "the plot needs the end-effector RGB-D camera (cameras.rgbd)"
                raise StageError(msg)
            self.rgbd_camera = ctx.robot.rgbd.read(timeout_s=2.0).intrinsics
        return self.rgbd_camera

    def _row_neighbours(self, cu: Any) -> list[Canopy]:
        """Plants the close-up sees next to the weed in a row band: crops for the keep-out even
        if the survey missed them (seen now, so free of odometry drift since the survey)."""
        from shapely.geometry import LineString, Point

        rows = [LineString(r) for r in self.plot.rows]
        out = []
        for p in cu.neighbours:
            pt = Point(float(p.center_odom[0]), float(p.center_odom[1]))
            if any(r.distance(pt) <= self.plot.row_halfwidth_m for r in rows):
                xy = (float(p.center_odom[0]), float(p.center_odom[1]))
                out.append(Canopy(xy, float(p.radius_m), float(p.center_odom[2])))
        return out

    def _check(
        self, ctx: StageContext, plan: FlamingPlan, ground_z: float, canopies: Any, burn: str
    ) -> Clearance:
        gap = clearance(
            plan.tube,
            plan.R,
            plan.aim.T_odom_nozzle,
            ground_z,
            canopies,
            extension=ctx.m.flame_extension,
        )
        ctx.ev.emit(
            "keepout",
            burn=burn,
            ok=gap.ok(self.plot.crop_margin_m),
            margin_m=self.plot.crop_margin_m,
            **gap.to_record(),
        )
        return gap

    # -- truth (simulator; never read by the mission) -------------------------------------
    def _truth_after(self, ctx: StageContext, unit: str, w: MapPlant | None) -> None:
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

    # -- result ----------------------------------------------------------------------------
    def _result(self, stop_reason: str | None) -> dict[str, Any]:
        result = plot_result(self.pd, self.plot, stop_reason)
        if getattr(self.robot, "sim", None) is not None:
            try:
                result["truth"] = finish_truth(self.robot, self.pd)
            except Exception as err:
                report_failure("ground-truth scoring failed", err, self.pd.root / DEBUG_LOG)
        self.pd.write_result(result)
        return result


def walk(ctx: StageContext, goal: Pose2D) -> None:
    """Arm stowed, walk to ``goal``; the arrival logged (``base_arrived``, as the approach does)."""
    ctx.stow()
    ctx.robot.base.walk_to(goal, timeout_s=ctx.config.base.walk_timeout_s)
    ctx.ev.emit("base_arrived", pose=_pose_record(ctx.robot.base.pose()))


def _pose_record(p: Pose2D) -> dict[str, float]:
    return {"x": round(p.x, 4), "y": round(p.y, 4), "yaw": round(p.yaw, 4)}


def _dist(a: Sequence[float], b: Sequence[float]) -> float:
    return float(np.hypot(float(a[0]) - float(b[0]), float(a[1]) - float(b[1])))
