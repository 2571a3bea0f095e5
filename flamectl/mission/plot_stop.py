"""One base stop of the plot (folder ``stop-NN``): walk there, one flame estimate (the parking
burn, :func:`.flame_estimate.estimate_flame`) serves every weed of the stop; when a weed found it
stale (a sighting miss, a changed wind: :mod:`.plot_flame`) the stop estimates again before the
next weed — event ``flame_reestimate`` with the reason, in the plot's events and the stop's —
without pooling the stale estimate's fits (they are of the old wind).

A stop whose flame is still trusted takes no parking burn at all (:func:`reuse_reason`): the
plot's last estimate serves it when no weed found it stale and it is at most
``plot.reuse_estimate_s`` old (event ``flame_reused`` with its age), as the first stop reuses the
estimate taken where the survey ended. Every weed still gets its sighting burn, whose miss (and
the dwell's wind check) marks the estimate stale, so the stop after it estimates again."""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np

from flamectl.config.schema import PlotConfig
from flamectl.hardware.interfaces import Pose2D
from flamectl.mission.context import StageContext, StageError
from flamectl.mission.flame_estimate import FlameEstimate
from flamectl.mission.plot_flame import StopFlame, park_and_estimate
from flamectl.mission.plot_keepout_plan import predict_keepout
from flamectl.mission.plot_map import PlotMap
from flamectl.mission.plot_plan import Stop
from flamectl.mission.plot_run import TOO_CLOSE, PlotRun, walk
from flamectl.mission.plot_weed import treat_weed

#: A flame estimate taken this close (m) to a stop, just before the walk there, is the stop's
#: estimate (the flame in the nozzle frame does not depend on where the base stands, and the wind
#: changes slowly; a sighting miss or a changed wind still estimates again): the plot's first
#: stop takes no second parking burn beside the one where the survey ended.
REUSE_ESTIMATE_M = 1.0


def reuse_reason(
    last: StopFlame,
    now_s: float,
    plot: PlotConfig,
    near_first: bool = False,
    yaw: float | None = None,
) -> str | None:
    """Why the next stop (its base yaw ``yaw``, odom rad) may aim with ``last`` (the plot's last
    estimate) without a parking burn of its own, or None: it must exist and be trusted (no weed
    marked it stale); then it serves if it was taken near the plot's first stop just before
    (``near_first``: ``REUSE_ESTIMATE_M``) or at most ``plot.reuse_estimate_s`` ago (mission
    clock) — with ``plot.reuse_confirmed_only``, only if the last weed's sighting confirmed it
    (:attr:`StopFlame.confirmed`) and the stop faces within ``plot.reuse_max_turn_deg`` of the
    parking burn's yaw (the fit's camera-borne errors turn with the body, the wind does not)."""
    if last.estimate is None or last.stale is not None:
        return None
    if near_first:
        return "estimated near this stop just before"
    if last.taken_t is None or plot.reuse_estimate_s <= 0.0:
        return None
    age = now_s - last.taken_t
    if age > plot.reuse_estimate_s:
        return None
    if not plot.reuse_confirmed_only:
        return f"estimated {age:.1f} s ago, no weed found it stale"
    if not last.confirmed:
        return None
    if yaw is None or last.taken_yaw is None:
        return None
    turn = abs(float(np.angle(np.exp(1j * (yaw - last.taken_yaw)))))
    if turn > np.radians(plot.reuse_max_turn_deg):
        return None
    return (
        f"estimated {age:.1f} s ago facing {np.degrees(turn):.0f} deg from here, "
        "its last sighting confirmed it"
    )


def keepout_before_walk(
    run: PlotRun, stop: Stop, pmap: PlotMap, todo: list[str], flame: FlameEstimate
) -> list[str]:
    """The stop's weeds left after the crop keep-out predicted before the walk
    (:mod:`.plot_keepout_plan`, unit ``keepout-NN``): each weed no plan clears is logged
    ``weed_end`` skipped ``too close to crop`` (never flamed, never walked to)."""
    name = f"keepout-{stop.index:02d}"
    pose = Pose2D(*stop.pose, "odom")

    def predict(ctx: StageContext) -> dict[str, Any]:
        ctx.stage("aim", "crop keep-out before the walk")
        skip: dict[str, dict[str, object]] = {}
        for wid in todo:
            got = predict_keepout(ctx, run.plot, pmap, pmap.weed(wid), flame, pose, run.in_reach)
            rec = {"weed": wid, "predicted": False} if got is None else got.to_record()
            ctx.ev.emit("keepout_predicted", stop=stop.index, **rec)
            if got is not None and got.skip:
                skip[wid] = rec
        return {"_skip": skip}

    res = run.unit(name, predict)
    skip: dict[str, dict[str, object]] = res.get("_skip", {}) if res.get("status") == "ok" else {}
    for wid, rec in skip.items():
        gap, need = rec.get("gap_m"), rec.get("required_m")
        run.pd.events.emit("weed_start", weed=wid, xy=list(pmap.weed(wid).xy))
        run.pd.events.emit(
            "weed_end",
            weed=wid,
            outcome="skipped",
            reason=TOO_CLOSE,
            folder=res["_td"].root.name if "_td" in res else None,
            judged="before the walk",
            gap_m=gap,
            required_m=need,
        )
    return [w for w in todo if w not in skip]


def treat_stop(
    run: PlotRun,
    stop: Stop,
    pmap: PlotMap,
    todo: list[str],
    previous: FlameEstimate | None,
    reuse: bool | str = False,
    taken_t: float | None = None,
    taken_yaw: float | None = None,
) -> StopFlame:
    """The stop's weeds ``todo`` (not done yet); returns the flame the next stop starts from
    (its ``estimate`` None if this stop got none; ``stale`` as its last weed left it; ``taken_t``
    when it was estimated). ``reuse``: ``previous`` (taken at ``taken_t``, facing
    ``taken_yaw``) serves the stop (:func:`reuse_reason`, the reason): a walk there, no parking
    burn."""
    run.pd.events.emit("stop", index=stop.index, pose=list(stop.pose), weeds=todo)
    run.status(stop=stop.index, weed=None)
    name = f"stop-{stop.index:02d}"
    if reuse and previous is not None:
        said = reuse if isinstance(reuse, str) else "estimated near this stop just before"
        res = run.unit(name, lambda ctx: _walk_there(run, ctx, stop, previous, said))
    else:
        res = run.unit(name, lambda ctx: _estimate(run, ctx, stop, pmap, previous))
    ok = res.get("status") == "ok"
    sf = StopFlame(
        res.get("_flame") if ok else None,
        taken_t=res.get("_taken_t", taken_t),
        taken_yaw=res.get("_taken_yaw", taken_yaw),
    )
    if sf.estimate is None:
        for w in todo:
            run.pd.events.emit(
                "weed_end",
                weed=w,
                outcome="failed",
                reason=f"no flame estimate: {res.get('reason')}",
            )
        return StopFlame(None)
    for wid in todo:
        if run.pd.state().done(wid):
            continue
        if sf.stale is not None:
            why = {"stop": stop.index, "next_weed": wid, "reason": sf.stale, **sf.detail}
            run.pd.events.emit("flame_reestimate", **why)
            again = partial(
                _estimate, run, stop=stop, pmap=pmap, previous=sf.estimate, go=False, why=why
            )
            res = run.unit(name, again)
            if res.get("status") == "ok":
                sf.estimate = res["_flame"]
                sf.taken_t = res.get("_taken_t", sf.taken_t)
                sf.taken_yaw = res.get("_taken_yaw", sf.taken_yaw)
                sf.confirmed = False
            sf.stale, sf.detail = None, {}
        treat_weed(run, sf, pmap, pmap.weed(wid))
    return sf


def _walk_there(
    run: PlotRun, ctx: StageContext, stop: Stop, flame: FlameEstimate, why: str
) -> dict[str, Any]:
    """To the stop; ``flame`` (still trusted: ``why``) is its estimate."""
    x, y, yaw = stop.pose
    ctx.stage("base", f"walking to stop {stop.index}")
    walk(ctx, Pose2D(x, y, yaw, "odom"))
    ctx.ev.emit("flame_reused", reason=why)
    run.pd.events.emit("flame_reused", stop=stop.index, reason=why)
    return {"_flame": flame}


def _estimate(
    run: PlotRun,
    ctx: StageContext,
    stop: Stop,
    pmap: PlotMap,
    previous: FlameEstimate | None,
    go: bool = True,
    why: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The stop's flame estimate: at the stop pose, else a little further along (no safe
    parking pose with plants all round), else the ``previous`` estimate. A re-estimate (``why``:
    its reason) does not pool the previous estimate's fits, which it found stale."""
    if why is not None:
        ctx.ev.emit("flame_reestimate", **why)
    pool = None if why is not None else previous
    x, y, yaw = stop.pose
    shifts = (0.0, 0.35, -0.35) if go else (None,)
    last: StageError | None = None
    for ahead in shifts:
        if ahead is not None:
            g = Pose2D(x + ahead * np.cos(yaw), y + ahead * np.sin(yaw), yaw, "odom")
            ctx.stage("base", f"walking to stop {stop.index}" + (" (shifted)" if ahead else ""))
            walk(ctx, g)
        here = ctx.robot.base.pose()
        try:
            flame = park_and_estimate(ctx, pmap, (here.x, here.y), run.plot, previous, pool)
        except StageError as err:
            last = err
            continue
        taken_t = float(ctx.robot.clock.now())
        run.truth_after(ctx, f"stop-{stop.index:02d}", None)
        return {"_flame": flame, "_taken_t": taken_t, "_taken_yaw": here.yaw}
    if previous is None:
        assert last is not None
        raise last
    # no safe parking pose near this stop: the last estimate serves (the wind changes slowly)
    ctx.ev.emit("flame_update_skipped", reason=str(last))
    return {"_flame": previous}
