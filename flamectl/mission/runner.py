"""Running trials: one run folder, one trial folder per trial, robots opened per trial.

:func:`run_trials` is what ``flamectl run-trial`` calls. For every trial it opens the robot
(:func:`flamectl.hardware.registry.open_robot`; in the simulator each trial gets its own seed, so
a new random initial robot position), creates the trial folder, runs the stages of :func:`.trial.run_trial`
inside a :class:`flamectl.safety.TorchController` context with its SIGINT/SIGTERM handlers (the
gas is closed first, by the controller, on any exit), then finalises the folder: ``ok``, or
``aborted`` with the reason. A signal stops the whole run after the trial folder is finalised
(:class:`RunInterrupted`); any other failure aborts only that trial.

Ground-truth scoring (:mod:`.truth`) runs after the mission, only when the robot offers it.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flamectl.config.schema import Config
from flamectl.config.unsafe import unsafe_acknowledgements
from flamectl.errors import FlamectlError, MissionAborted
from flamectl.flame.params import FitParams
from flamectl.io.atomic import atomic_write_text, to_jsonable
from flamectl.mission.closing import DEBUG_LOG, close_robot, report_failure
from flamectl.mission.context import RunCache, StageContext
from flamectl.mission.detect import make_detector
from flamectl.mission.localize import PlantLocation
from flamectl.mission.trial import run_trial
from flamectl.mission.trialdir import TrialDir, new_run_dir
from flamectl.safety.signals import (
    UNWINDING,
    TerminatedBySignal,
    defers_signals,
    raise_once,
    restore_handlers,
)

if TYPE_CHECKING:
    from types import FrameType

log = logging.getLogger(__name__)


class RunInterrupted(MissionAborted):
    """SIGINT/SIGTERM stopped the run (the gas was closed first; the trial folder says aborted)."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        name = signal.Signals(signum).name
        super().__init__(
            f"interrupted by {name}: the torch was shut off, the trial folder finalised as aborted"
        )
        self.exit_code = 128 + signum


@dataclass
class RunResult:
    """The run folder and every trial's result.json content."""

    run_dir: Path
    results: list[dict[str, Any]] = field(default_factory=list)
    interrupted: int | None = None

    @property
    def ok(self) -> list[dict[str, Any]]:
        return [r for r in self.results if r.get("status") == "ok"]

    def means(self) -> tuple[float | None, float | None]:
        ok = self.ok
        p = [r["precision"] for r in ok if r.get("precision") is not None]
        o = [r["center_offset_cm"] for r in ok if r.get("center_offset_cm") is not None]
        return (float(np.mean(p)) if p else None, float(np.mean(o)) if o else None)

    def summary(self) -> dict[str, Any]:
        mp, mo = self.means()
        return {
            "trials": self.results,
            "ok": len(self.ok),
            "aborted": len(self.results) - len(self.ok),
            "mean_precision": mp,
            "mean_center_offset_cm": mo,
            "interrupted": signal.Signals(self.interrupted).name if self.interrupted else None,
        }


def apply_overrides(
    config: Config,
    *,
    seed: int | None = None,
    wind: str | None = None,
    flame_model: str | None = None,
) -> Config:
    """The config with the command's flags applied (flags win over the file)."""
    sim = config.sim.model_copy(
        update={k: v for k, v in (("seed", seed), ("wind", wind)) if v is not None}
    )
    mission = config.mission
    if flame_model is not None:
        mission = mission.model_copy(update={"flame_model": flame_model})
    return config.model_copy(update={"sim": sim, "mission": mission})


def trial_seed(seed: int, index: int) -> int:
    """The simulator seed of trial ``index`` (1-based) of a run with ``seed``."""
    return int(seed) * 1000 + int(index)


class RunSignals:
    """Run-level SIGINT/SIGTERM → KeyboardInterrupt subclass (the controller installs its own,
    which close the gas first, around each trial's torch use). Raised once per unwinding, shared
    with the controller's (:func:`flamectl.safety.signals.raise_once`): a second signal must not
    interrupt the unwinding (closing the gas, finalising the trial folder); every signal is
    recorded in ``received``."""

    def __init__(self) -> None:
        self.previous: dict[int, Any] = {}
        self.received: list[int] = []

    def __enter__(self) -> RunSignals:
        if threading.current_thread() is threading.main_thread():
            UNWINDING.reset()
            for s in (signal.SIGINT, signal.SIGTERM):
                self.previous[s] = signal.signal(s, self._handler)
        return self

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        # a signal handler: no locks, no blocking calls (as flamectl.safety.signals)
        self.received.append(signum)
        raise_once(signum, frame)

    @defers_signals
    def __exit__(self, *exc: object) -> None:
        restore_handlers(self.previous)


def _open_robot(config: Config, seed: int) -> Any:
    from flamectl.hardware.registry import open_robot

    return open_robot(config, seed=seed)


def _faults(config: Config, robot: Any, controller: Any, events: Any, specs: Sequence[str]) -> Any:
    """Schedule the ``--inject`` faults (:mod:`flamectl.safety.faults`) on this trial: t = 0 now,
    polled at every controller tick (and by the mission between stages)."""
    if not specs:
        return None
    from flamectl.safety.faults import FaultInjector, parse_faults

    inj = FaultInjector(
        parse_faults(specs),
        events,
        robot.clock,
        world=robot.sim,
        torch_backend=config.torch.backend,
    )
    inj.start()
    inj.attach(controller)
    return inj


def run_one(
    config: Config,
    robot: Any,
    td: TrialDir,
    *,
    cache: RunCache,
    on_stage: Callable[[str, str], None] | None = None,
    inject: Sequence[str] = (),
) -> dict[str, Any]:
    """Run one trial on an opened robot and finalise its folder. Re-raises signals (after)."""
    from flamectl.safety import TorchController, install_signal_handlers

    t_wall = time.perf_counter()
    td.events.emit("trial_start", trial=td.trial)
    status, reason, fields = "aborted", None, {}
    sig: int | None = None
    weed: list[PlantLocation | None] = [None]  # the weed the trial is on (for an abort's result)
    try:
        with (
            TorchController.from_config(robot, config, td.events) as torch,
            install_signal_handlers(torch),
        ):
            injector = _faults(config, robot, torch, td.events, inject)
            ctx = StageContext(
                robot,
                config,
                td,
                torch,
                make_detector(config.mission),
                fit_params_for(config),
                cache,
                flame_model=config.mission.flame_model,
                on_stage=on_stage,
                poll=injector.poll if injector is not None else None,
                on_weed=lambda plant: weed.__setitem__(0, plant),
            )
            _ = ctx.ik  # the IK table before the robot moves
            fields = run_trial(ctx)
        status = "ok"
    except TerminatedBySignal as err:
        sig = err.signum
        reason = f"interrupted by {signal.Signals(err.signum).name}"
    except KeyboardInterrupt:
        sig = signal.SIGINT
        reason = "interrupted by SIGINT"
    except FlamectlError as err:
        reason = f"{type(err).__name__}: {err}"
    except Exception as err:
        reason = f"internal error: {type(err).__name__}: {err}"
        report_failure(f"trial {td.trial} failed", err, td.root / DEBUG_LOG)
    finally:
        # the controller's context has closed the gas; stop the motion and close every device
        # (after a fault some are gone: one line each, and a close_failed event)
        close_robot(robot, td.events, td.root / DEBUG_LOG)
    if status != "ok":
        partial = dict(mission_partial(weed[0]))
        partial.update(fields)
        fields = partial
        td.events.emit("aborted", reason=reason)
    fields["wall_time_s"] = round(time.perf_counter() - t_wall, 3)
    td.events.emit("trial_end", status=status)
    result = td.finalise(status, reason, **fields)
    if sig is not None:
        raise RunInterrupted(sig)
    return result


def mission_partial(weed: PlantLocation | None) -> dict[str, Any]:
    """What an aborted mission got to (for result.json): the weed it was on, if any."""
    if weed is None:
        return {}
    return {
        "weed_bbox": [round(float(v), 2) for v in weed.detection.bbox],
        "weed_center_odom": [round(float(v), 5) for v in weed.center_odom],
    }


def fit_params_for(config: Config) -> FitParams:
    """The flame-fit parameters for this config (the flame-fit section's overrides, if any)."""
    build = getattr(config.flame_fit, "fit_params", None)
    if callable(build):
        try:
            out = build()
            if isinstance(out, FitParams):
                return out
        except FlamectlError:
            raise
        except Exception:
            log.debug("flame_fit.fit_params() failed; using defaults", exc_info=True)
    return FitParams()


def run_trials(
    config: Config,
    *,
    trials: int = 5,
    out: Path = Path("trials"),
    inject: Sequence[str] = (),
    on_trial_start: Callable[[int, TrialDir], None] | None = None,
    on_stage: Callable[[int, str, str], None] | None = None,
    on_trial_end: Callable[[int, dict[str, Any]], None] | None = None,
    open_robot: Callable[[Config, int], Any] = _open_robot,
) -> RunResult:
    """Run ``trials`` trials into a new run folder under ``out`` (see the module docstring)."""
    from flamectl.flame.tube_jit import warm_up

    warm_up()  # compile the flame fit's kernels now, not in the first fit with the gas open
    run_dir = new_run_dir(out)
    res = RunResult(run_dir)
    cache = RunCache()
    snapshot = to_jsonable(config.model_dump(mode="json"))

    with RunSignals():
        for i in range(1, trials + 1):
            seed = trial_seed(config.sim.seed, i)
            clock_ref: list[Any] = [None]  # the robot's clock once it is open (events use it)
            td = _trial_dir(run_dir, i, seed, config, snapshot, inject, clock_ref)
            for line in unsafe_acknowledgements(config):  # logged and recorded at every start
                log.warning(line)
                td.events.emit("unsafe_setting", message=line)
            if on_trial_start:
                on_trial_start(i, td)
            try:
                robot = open_robot(config, seed)
            except TerminatedBySignal as err:
                td.events.emit("aborted", reason="interrupted")
                res.results.append(
                    td.finalise("aborted", f"interrupted by {signal.Signals(err.signum).name}")
                )
                res.interrupted = err.signum
                break
            except FlamectlError as err:
                td.events.emit("aborted", reason=str(err))
                res.results.append(td.finalise("aborted", f"{type(err).__name__}: {err}"))
                if on_trial_end:
                    on_trial_end(i, res.results[-1])
                continue
            clock_ref[0] = robot.clock  # the trial's events are on the robot clock from here on
            try:
                stage_cb = (
                    (lambda name, detail, i=i: on_stage(i, name, detail)) if on_stage else None
                )
                result = run_one(config, robot, td, cache=cache, on_stage=stage_cb, inject=inject)
            except RunInterrupted as err:
                res.results.append(td.result)
                res.interrupted = err.signum
                break
            result = _add_truth(robot, td, result)
            res.results.append(result)
            _write_run(res, config)
            if on_trial_end:
                on_trial_end(i, result)
    _write_run(res, config)
    return res


def _trial_dir(
    run_dir: Path,
    i: int,
    seed: int,
    config: Config,
    snapshot: Any,
    inject: Sequence[str],
    clock_ref: list[Any],
) -> TrialDir:
    """Trial ``i``'s folder; its events are on ``clock_ref[0]`` (the robot's clock) once set."""
    return TrialDir(
        run_dir / f"trial-{i:03d}",
        i,
        now=lambda ref=clock_ref: ref[0].now() if ref[0] is not None else 0.0,
        config_snapshot=snapshot,
        thermal_scale_K=config.cameras.recording_scale_K,
        meta={
            "seed": seed,
            "run_seed": config.sim.seed,
            "wind": config.sim.wind if config.uses_simulator() else None,
            "flame_model": config.mission.flame_model,
            "inject": list(inject),
            "config_file": str(config.source) if config.source else None,
        },
    )


def _add_truth(robot: Any, td: TrialDir, result: dict[str, Any]) -> dict[str, Any]:
    """The result with the simulator's ground truth added (an ok simulated trial only)."""
    try:
        # the robot is closed; the simulator's world (its truth) stays readable
        if robot.sim is not None and result.get("status") == "ok":
            from flamectl.mission.truth import score_truth

            truth = score_truth(robot, td)
            if truth:
                td.update_result(truth=truth)  # extra keys after the mission's own
                return td.result
    except Exception as err:
        report_failure("ground-truth scoring failed", err, td.root / DEBUG_LOG)
    return result


def _write_run(res: RunResult, config: Config) -> None:
    data = res.summary()
    data["seed"] = config.sim.seed
    data["wind"] = config.sim.wind if config.uses_simulator() else None
    data["flame_model"] = config.mission.flame_model
    import json

    atomic_write_text(res.run_dir / "run.json", json.dumps(to_jsonable(data), indent=2) + "\n")
