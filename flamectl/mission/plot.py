"""``flamectl run-plot``: flame every weed of a plot, keep the crops unharmed, resume after any stop.

The pipeline, on the stage modules of the single-weed trial (:mod:`.trial`):

1. **survey** (folder ``survey/``): walk the corridors between the rows once, look ahead and to both
   sides with the RGB-D camera (:func:`.camera_poses.look_at_ground`, :func:`.localize.locate_scene`),
   merge the plants of every view into one map in odom (:mod:`.plot_map`); written to plot.json
   before any gas opens.
2. **plan** (:mod:`.plot_plan`): base stops by a set cover of the weeds, a tour through them;
   then a first flame estimate where the survey ended (folder ``stop-start``), the fallback of a
   stop with no safe parking pose, and the estimate of the first stop if that is within
   ``REUSE_ESTIMATE_M`` of it (:mod:`.plot_stop`).
3. **at each stop** (folder ``stop-NN``): walk there, one flame estimate (the parking burn,
   :func:`.flame_estimate.estimate_flame`) serves every weed of the stop; a sighting miss past
   ``plot.resight_miss_m`` estimates again before the next weed. The plot's last estimate serves
   the next stop too (no parking burn) while no weed found it stale and it is at most
   ``plot.reuse_estimate_s`` old (:func:`.plot_stop.reuse_reason`). Before the walk there, a
   weed of the stop whose crop keep-out, predicted from the map with that estimate, no plan can
   clear is skipped ``too close to crop`` (:mod:`.plot_keepout_plan`).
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
import json
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flamectl.config.schema import Config, PlotConfig
from flamectl.errors import FlamectlError, MissionAborted
from flamectl.mission.closing import DEBUG_LOG, close_robot, report_failure
from flamectl.mission.context import StageContext
from flamectl.mission.flame_estimate import FlameEstimate
from flamectl.mission.plot_flame import StopFlame, park_and_estimate
from flamectl.mission.plot_log import PlotDir, PlotLogError, read_header, state_of
from flamectl.mission.plot_map import PlotMap
from flamectl.mission.plot_plan import Reach, Stop, plan_stops
from flamectl.mission.plot_result import plot_result
from flamectl.mission.plot_run import TOO_CLOSE, OnStatus, PlotRun, TooCloseToCrop, dist, walk
from flamectl.mission.plot_stop import (
    REUSE_ESTIMATE_M,
    keepout_before_walk,
    reuse_reason,
    treat_stop,
)
from flamectl.mission.plot_survey import SURVEY_STEP_M, survey_map
from flamectl.mission.plot_truth import finish_truth
from flamectl.mission.runner import (
    RunInterrupted,
    RunSignals,  # the run-level SIGINT/SIGTERM guard
    apply_overrides,
)

__all__ = [
    "SURVEY_STEP_M",
    "TOO_CLOSE",
    "OnStatus",
    "PlotOutcome",
    "PlotStopped",
    "TooCloseToCrop",
    "new_plot_dir",
    "plot_config",
    "run_plot",
    "walk",
]


class PlotStopped(MissionAborted):
    """A fault or a signal stopped the plot (the gas closed first); ``--resume`` continues it."""

    def __init__(self, msg: str, exit_code: int = 3, root: Path | None = None) -> None:
        super().__init__(msg)
        self.exit_code = exit_code
        self.root = root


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
    run = PlotRun(config, plot, robot, pd, inject, on_status)
    try:
        return _run(run)
    finally:
        pd.close()


def _open_robot(config: Config, seed: int) -> Any:
    from flamectl.hardware.registry import open_robot

    return open_robot(config, seed=seed)


def _run(run: PlotRun) -> PlotOutcome:
    """The whole plot: survey, plan, every stop; a fault or a signal stops it (gas closed)."""
    pd, ev = run.pd, run.pd.events
    state = pd.state()
    ev.emit("resumed" if state.runs else "plot_start", run=state.runs + 1, inject=run.inject)
    stop_reason: str | None = None
    exit_code = 3
    try:
        with RunSignals():
            run.start_faults()
            if state.runs:
                _resume_where_stopped(run)
            run.robot.base.stand()
            pmap = survey_map(run)
            stops = _plan(run, pmap)
            left = any(not pd.state().done(w) for s in stops for w in s.weeds)
            first_est = _first_estimate(run, pmap) if left else None
            flame = StopFlame(
                first_est,
                taken_t=run.robot.clock.now() if first_est else None,
                taken_yaw=run.robot.base.pose().yaw if first_est else None,
            )
            here = run.robot.base.pose()
            first = True
            for stop in stops:
                todo = [w for w in stop.weeds if not pd.state().done(w)]
                if todo and flame.estimate is not None and run.plot.keepout_at_planning:
                    todo = keepout_before_walk(run, stop, pmap, todo, flame.estimate)
                if todo:
                    near = first and dist((here.x, here.y), stop.pose) <= REUSE_ESTIMATE_M
                    now = run.robot.clock.now()
                    why = reuse_reason(flame, now, run.plot, near, stop.pose[2])
                    flame = treat_stop(
                        run,
                        stop,
                        pmap,
                        todo,
                        flame.estimate,
                        why or False,
                        flame.taken_t,
                        flame.taken_yaw,
                    )
                    first = False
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
        close_robot(run.robot, ev, pd.root / DEBUG_LOG)
    if stop_reason is not None:
        ev.emit("plot_stopped", reason=stop_reason)
    result = _result(run, stop_reason)
    run.status(stage="done" if stop_reason is None else "stopped", detail=stop_reason or "")
    outcome = PlotOutcome(pd.root, result, result.get("weeds", []))
    if stop_reason is not None:
        raise PlotStopped(
            f"the plot stopped: {stop_reason} (gas closed; continue with --resume {pd.root})",
            exit_code,
            pd.root,
        )
    return outcome


def last_base_pose(root: Path) -> dict[str, float] | None:
    """The last base pose the plot's units logged (``base_pose``, ``base_arrived``; by wall
    clock, as the mission clock starts again with every run), or None. Torn lines are skipped."""
    best: tuple[float, dict[str, float]] | None = None
    for f in root.glob("*/events.jsonl"):
        for line in f.read_text(errors="replace").splitlines():
            if '"base_' not in line:
                continue
            try:
                e = json.loads(line)
            except ValueError:
                continue
            pose = e.get("pose") if e.get("event") == "base_arrived" else None
            if e.get("event") == "base_pose":
                pose = {k: e.get(k) for k in ("x", "y", "yaw")}
            try:
                rec = {k: float(pose[k]) for k in ("x", "y", "yaw")} if pose else None
                wall = float(e["wall"])
            except (KeyError, TypeError, ValueError):
                continue
            if rec is not None and (best is None or wall > best[0]):
                best = (wall, rec)
    return None if best is None else best[1]


def _resume_where_stopped(run: PlotRun) -> None:
    """A resumed plot walks on from where the robot stopped: the real robot is still there (its
    odom frame outlives the process); the simulator starts a new world at the origin, so its base
    is put where the log says it stopped (event ``resume_pose``)."""
    world = getattr(run.robot, "sim", None)
    pose = last_base_pose(run.pd.root) if world is not None else None
    if world is None or pose is None:
        return
    world.base.teleport(pose["x"], pose["y"], pose["yaw"])
    run.pd.events.emit("resume_pose", **pose)


def _first_estimate(run: PlotRun, pmap: PlotMap) -> FlameEstimate | None:
    """A flame estimate where the survey ended (on the walk line, facing along it), before the
    first stop: the fallback of a stop that finds no safe parking pose (``treat_stop``'s
    ``previous``). Without it a first stop ringed by plants fails all its weeds. ``None`` if no
    estimate is found here either (the stops then estimate on their own, as before). Its
    parking burn keeps off the crops as every parking burn does (the crop margin and the flame's
    sideways carry: :func:`.plot_flame.park_and_estimate`)."""

    def estimate(ctx: StageContext) -> dict[str, Any]:
        here = ctx.robot.base.pose()
        return {"_flame": park_and_estimate(ctx, pmap, (here.x, here.y), run.plot, None, None)}

    run.status(stop=None, weed=None, stage="flame_fit", detail="first estimate")
    res = run.unit("stop-start", estimate)
    return res.get("_flame") if res.get("status") == "ok" else None


def _plan(run: PlotRun, pmap: PlotMap) -> list[Stop]:
    """The base stops (from plot.json if a previous run planned them)."""
    head = run.pd.header
    if head.get("plan") is not None:
        return [Stop.from_record(s) for s in head["plan"]["stops"]]
    t = time.perf_counter()
    arm_xy = run.robot.extrinsics["T_body_arm"][:2, 3]
    weeds = {w.id: np.asarray(w.xy) for w in pmap.weeds}
    plants = [(np.asarray(p.xy), p.radius_m) for p in pmap.plants]
    pose = run.robot.base.pose()
    stops, unreachable = plan_stops(
        weeds,
        plants,
        run.plot.rows,
        Reach((float(arm_xy[0]), float(arm_xy[1]))),
        (pose.x, pose.y, pose.yaw),
    )
    plan = {
        "stops": [s.to_record() for s in stops],
        "unreachable": unreachable,
        "planning_s": round(time.perf_counter() - t, 4),
    }
    run.pd.update_header(plan=plan)
    run.pd.events.emit("plan", **plan)
    for w in unreachable:
        run.pd.events.emit("weed_end", weed=w, outcome="skipped", reason="no base stop reaches it")
    return stops


def _result(run: PlotRun, stop_reason: str | None) -> dict[str, Any]:
    result = plot_result(run.pd, run.plot, stop_reason)
    if getattr(run.robot, "sim", None) is not None:
        try:
            result["truth"] = finish_truth(run.robot, run.pd)
        except Exception as err:
            report_failure("ground-truth scoring failed", err, run.pd.root / DEBUG_LOG)
    run.pd.write_result(result)
    return result
