"""One base stop of the plot (folder ``stop-NN``): walk there, one flame estimate (the parking
burn, :func:`.flame_estimate.estimate_flame`) serves every weed of the stop; when a weed found it
stale (a sighting miss, a changed wind: :mod:`.plot_flame`) the stop estimates again before the
next weed — event ``flame_reestimate`` with the reason, in the plot's events and the stop's —
without pooling the stale estimate's fits (they are of the old wind)."""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np

from flamectl.hardware.interfaces import Pose2D
from flamectl.mission.context import StageContext, StageError
from flamectl.mission.flame_estimate import FlameEstimate
from flamectl.mission.plot_flame import StopFlame, park_and_estimate
from flamectl.mission.plot_map import PlotMap
from flamectl.mission.plot_plan import Stop
from flamectl.mission.plot_run import PlotRun, walk
from flamectl.mission.plot_weed import treat_weed

#: A flame estimate taken this close (m) to a stop, just before the walk there, is the stop's
#: estimate (the flame in the nozzle frame does not depend on where the base stands, and the wind
#: changes slowly; a sighting miss or a changed wind still estimates again): the plot's first
#: stop takes no second parking burn beside the one where the survey ended.
REUSE_ESTIMATE_M = 1.0


def treat_stop(
    run: PlotRun,
    stop: Stop,
    pmap: PlotMap,
    todo: list[str],
    previous: FlameEstimate | None,
    reuse: bool = False,
) -> FlameEstimate | None:
    """The stop's weeds ``todo`` (not done yet); returns the flame estimate the next stop starts
    from (``None`` if this stop got none). ``reuse``: ``previous`` was just taken near the stop
    (``REUSE_ESTIMATE_M``) and serves it: a walk there, no parking burn."""
    run.pd.events.emit("stop", index=stop.index, pose=list(stop.pose), weeds=todo)
    run.status(stop=stop.index, weed=None)
    name = f"stop-{stop.index:02d}"
    if reuse and previous is not None:
        res = run.unit(name, lambda ctx: _walk_there(run, ctx, stop, previous))
    else:
        res = run.unit(name, lambda ctx: _estimate(run, ctx, stop, pmap, previous))
    sf = StopFlame(res.get("_flame") if res.get("status") == "ok" else None)
    if sf.estimate is None:
        for w in todo:
            run.pd.events.emit(
                "weed_end",
                weed=w,
                outcome="failed",
                reason=f"no flame estimate: {res.get('reason')}",
            )
        return None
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
            sf.stale, sf.detail = None, {}
        treat_weed(run, sf, pmap, pmap.weed(wid))
    return sf.estimate


def _walk_there(
    run: PlotRun, ctx: StageContext, stop: Stop, flame: FlameEstimate
) -> dict[str, Any]:
    """To the stop; ``flame`` (taken near it just before) is its estimate."""
    x, y, yaw = stop.pose
    ctx.stage("base", f"walking to stop {stop.index}")
    walk(ctx, Pose2D(x, y, yaw, "odom"))
    ctx.ev.emit("flame_reused", reason="estimated near this stop just before")
    run.pd.events.emit("flame_reused", stop=stop.index)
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
        run.truth_after(ctx, f"stop-{stop.index:02d}", None)
        return {"_flame": flame}
    if previous is None:
        assert last is not None
        raise last
    # no safe parking pose near this stop: the last estimate serves (the wind changes slowly)
    ctx.ev.emit("flame_update_skipped", reason=str(last))
    return {"_flame": previous}
