"""One weed of the plot (folder ``weed-ID``): the approach and close-up, the aim (the map's crops
added as neighbours so the planner keeps the flame off them) under the **crop keep-out** — before
the sighting burn and before the dwell, turned away from a crop if need be (:mod:`.plot_aim`) —,
the sighting, ``dwell_start`` logged in the plot's events, the dwell, the verification; what the
sighting and the dwell's fit say about the stop's flame estimate (:mod:`.plot_flame`)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from flamectl.config.schema import MissionConfig, PlotConfig
from flamectl.flame.footprint import extend_tube
from flamectl.mission.approach import approach, nozzle_reach, nozzle_target
from flamectl.mission.context import RunCache, StageContext, StageError, vertical
from flamectl.mission.flame_estimate import FlameEstimate, depth_m
from flamectl.mission.flaming import dwell
from flamectl.mission.flaming_plan import FlamingPlan
from flamectl.mission.keepout import Canopy
from flamectl.mission.localize import SceneLocation
from flamectl.mission.plan_base import PlanningError
from flamectl.mission.plot_aim import ClearPlan, check, plan_clear, required_gap_m, tilted_flame
from flamectl.mission.plot_dose import burn_points, cover, standoff_context, with_dwell
from flamectl.mission.plot_flame import (
    StopFlame,
    check_wind,
    dwell_fit_tip,
    miss_reason,
    park_and_estimate,
    wind_reason,
)
from flamectl.mission.plot_map import MapPlant, PlotMap, as_location
from flamectl.mission.plot_run import TOO_CLOSE, PlotRun, TooCloseToCrop, dist
from flamectl.mission.sighting import sight
from flamectl.mission.survey import Target
from flamectl.mission.verification import verify

NO_HOT_SPOT = "unsighted"


def treat_weed(run: PlotRun, flame: StopFlame, pmap: PlotMap, w: MapPlant) -> None:
    """One weed in its own unit; its outcome logged as ``weed_end`` in the plot's events."""
    ev = run.pd.events
    ev.emit("weed_start", weed=w.id, xy=list(w.xy))
    run.status(weed=w.id, stage="approach", detail="")
    res = run.unit(f"weed-{w.id}", lambda ctx: _treat(run, flame, ctx, pmap, w))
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


def _treat(
    run: PlotRun, sf: StopFlame, ctx: StageContext, pmap: PlotMap, w: MapPlant
) -> dict[str, Any]:
    ctx = plot_context(ctx, run.plot)
    m, plot = ctx.m, run.plot
    flame = sf.estimate
    assert flame is not None  # (treat_stop calls this only with an estimate)
    others = [as_location(p) for p in pmap.plants if p.id != w.id and dist(p.xy, w.xy) < 1.0]
    plant = as_location(w)
    scene = SceneLocation([plant, *others], pmap.ground_z, np.eye(4), None)
    cam = run.rgbd(ctx)
    try:
        cu = approach(
            ctx, Target(plant, scene, pmap.ground_z, cam), flame, run.in_reach, unstowed_steps=True
        )
    except PlanningError as err:
        # the robot may stand beside other weeds (they are to be flamed, not spared): only the
        # crops block an approach then
        crops = [as_location(p) for p in pmap.crops if dist(p.xy, w.xy) < 1.0]
        ctx.ev.emit("approach_retry", reason=str(err), obstacles="crops only")
        scene = SceneLocation([plant, *crops], pmap.ground_z, np.eye(4), None)
        cu = approach(
            ctx, Target(plant, scene, pmap.ground_z, cam), flame, run.in_reach, unstowed_steps=True
        )
    # the map's crops as neighbours: the aim planner keeps the flame off them
    crops_near = [
        as_location(p, plot.crop_margin_m)
        for p in pmap.crops
        if dist(p.xy, tuple(cu.weed.center_odom[:2])) < 0.8
    ]
    cu_k = replace(cu, neighbours=(*cu.neighbours, *crops_near))
    canopies = [*pmap.canopies(), *_row_neighbours(plot, cu)]
    if plot.aim_nearest_roll:
        prefer_nearest_roll(ctx, flame, cu)
    # the flame's tip where the measured dose kills this weed soonest (plot.dose_aim_standoff)
    aim_ctx = standoff_context(ctx, plot, cu_k, flame)
    first = plan_clear(
        aim_ctx, plot, cu_k, flame, canopies, "sighting" if m.sighting_s > 0 else "dwell"
    )
    if not first.ok:
        raise TooCloseToCrop(_too_close(first))
    plan = first.plan
    corrected = False
    sight_K = sighting_delta_K(m, plot)
    # (heat farther off than a trusted miss is another burn's: an earlier weed's, a parking's)
    near_m = m.max_sighting_shift_m if plot.sighting_near_only else None
    if m.sighting_s > 0:
        plan2, corrected = sight(ctx, cu_k, plan, from_here=True, delta_K=sight_K, near_m=near_m)
        sightings = ctx.ev.of("sighting")
        last = sightings[-1] if sightings else {}
        if not corrected and last.get("reason") == "no hot spot" and plot.reestimate_no_hotspot:
            # the flame did not reach the weed as planned: this weed's flame estimated again,
            # planned and sighted again (no heat of the first sighting to confuse the second)
            again = _estimate_here(run, ctx, pmap, sf, w)
            if again is not None:
                flame = again
                aim_ctx = standoff_context(ctx, plot, cu_k, flame)
                first = plan_clear(aim_ctx, plot, cu_k, flame, canopies, "sighting")
                if not first.ok:
                    raise TooCloseToCrop(_too_close(first))
                plan = first.plan
                plan2, corrected = sight(
                    ctx, cu_k, plan, from_here=True, delta_K=sight_K, near_m=near_m
                )
                last = ctx.ev.of("sighting")[-1]
        if not corrected and last.get("reason") == "no hot spot" and plot.resight_closer:
            # still no heat on the weed: the flame's hot gas past its visible tip (which the aim
            # counts on) did not get there. Sighted once more with the visible tip itself at
            # the weed's top (the nozzle lower), under the same crop keep-out
            cctx = closer_context(ctx, flame)
            try:
                near: ClearPlan | None = plan_clear(cctx, plot, cu_k, flame, canopies, "sighting")
            except StageError as err:
                near = None
                ctx.ev.emit("resight_closer", ok=False, reason=str(err))
            if near is not None:
                ctx.ev.emit("resight_closer", ok=near.ok, height_m=round(near.plan.aim.height_m, 4))
            if near is not None and near.ok:
                # the dwell is planned as this sighting was (the visible tip at the weed)
                ctx, aim_ctx, plan = cctx, cctx, near.plan
                plan2, corrected = sight(
                    ctx, cu_k, plan, from_here=True, delta_K=sight_K, near_m=near_m
                )
                last = ctx.ev.of("sighting")[-1]
        blind = unsighted(last, corrected, plot)
        if blind is not None:
            raise StageError(blind)
        miss = last.get("miss_m")
        # the next weed of this stop estimates the flame again
        sf.mark(miss_reason(miss, plot), weed=w.id, miss_m=miss)
        # the flame landed where it was meant to with this estimate (the next stop may reuse it)
        sf.confirmed = bool(corrected and miss is not None and miss_reason(miss, plot) is None)
        if corrected:
            plan, corrected = _after_sighting(aim_ctx, plot, cu_k, plan, plan2.flame, canopies)
    # a weed larger than one footprint gets several aim points, each cleared by the keep-out
    dose = cover(ctx, plot, cu_k, plan, canopies)
    ctx.ev.emit("dose_plan", **dose.to_record())
    # never twice: logged (fsync'd) in the plot's events before the gas opens for the dwell
    run.pd.events.emit("dwell_start", weed=w.id, folder=ctx.td.root.name)
    dctx = with_dwell(ctx, dose.dwell_s)
    burned = dwell(dctx, plan)
    burned += burn_points(dctx, dose)
    _check_wind(ctx, plot, sf, plan, flame, w.id)
    out = verify(ctx, cu, from_here=True).to_record()
    ctx.td.update_result(**out)  # (the truth scoring reads the located weed from it)
    # (no stow here: the next weed of the stop starts from this pose; every walk stows first)
    run.truth_after(ctx, w.id, w)
    return {**out, "burn_s": round(burned, 3), "sighting_corrected": corrected}


def prefer_nearest_roll(ctx: StageContext, flame: FlameEstimate, cu: Any) -> float | None:
    """Put first in the run's nozzle-roll order (``RunCache.nozzle_rolls_deg``, which the aim
    tries in turn) the roll whose flaming pose — the nozzle pointing down over the close-up's
    nozzle target at the flaming height — the arm reaches from where it is with the smallest
    largest joint move (the Z1's joints move together: that move's time); returns it, or None
    if the arm reaches the pose at no roll. The flame of a nozzle pointing down is the same at
    every roll (it is kept in odom axes), but the parking burn's roll, preferred since, may
    need the wrist turned half round from the close-up."""
    aim_xy, flaming_h = nozzle_target(ctx, flame, cu.weed, cu.ground_z)
    _, hz = nozzle_reach(ctx, cu.ground_z, flaming_h)
    q_now = np.asarray(ctx.robot.arm.joint_positions(), dtype=np.float64)
    arm = ctx.arm_model()
    best: tuple[float, float] | None = None
    for roll in list(ctx.cache.nozzle_rolls_deg):
        T = np.eye(4)
        T[:3, :3] = vertical(roll)
        T[:3, 3] = [float(aim_xy[0]), float(aim_xy[1]), cu.ground_z + hz]
        sol = arm.solve(T, q_now)
        if sol is None:
            continue
        move = float(np.max(np.abs(np.asarray(sol[0]) - q_now)))
        if best is None or move < best[0]:
            best = (move, roll)
    if best is None:
        return None
    RunCache.prefer(ctx.cache.nozzle_rolls_deg, best[1])
    ctx.ev.emit("aim_roll", roll_deg=best[1], move_rad=round(best[0], 3))
    return best[1]


def unsighted(last_sighting: dict[str, Any], corrected: bool, plot: PlotConfig) -> str | None:
    """Why the weed gets no dwell, or None: its last sighting burn left no hot spot (after the
    flame's re-estimate, if one was possible), so where this flame lands is unknown — the
    prediction the crop keep-out checked was wrong — unless ``plot.dwell_unsighted``. (On the
    default plots every such blind dwell left the weed alive: lethal coverage 0.04–0.59.)"""
    if corrected or plot.dwell_unsighted or last_sighting.get("reason") != "no hot spot":
        return None
    return f"{NO_HOT_SPOT}: the sighting burn left no hot spot on the weed (not flamed blind)"


def sighting_delta_K(m: MissionConfig, plot: PlotConfig) -> float | None:
    """The sighting burn's hot-spot threshold (K over the image median; None: the
    verification's). The flaming heat grows about in proportion to the burn's length, so the
    ``sighting_s`` burn leaves ``sighting_s / dwell_s`` of the dwell's rise: against the dwell's
    ``hotspot_delta_K`` a sighting's heat on a weed stood 10–15 K, just under the 15 K, and the
    weed failed ``unsighted`` with its hot spot in view. Never below
    ``plot.sighting_hotspot_floor_K``, clear of the unflamed soil's texture."""
    if not plot.sighting_hotspot_scaled or m.sighting_s <= 0:
        return None
    scaled = m.hotspot_delta_K * min(1.0, m.sighting_s / m.dwell_s)
    return max(scaled, plot.sighting_hotspot_floor_K)


def closer_context(ctx: StageContext, flame: FlameEstimate) -> StageContext:
    """``ctx`` whose aim puts the flame's *visible* tip at the weed's top (``min_penetration_m``
    .. ``max_tip_reach_m`` past it), not its extended hot gas: the aim's depth band moved down by
    the extension's reach (:func:`flamectl.flame.footprint.extend_tube`). Every other setting
    stays (the crop keep-out still checks the extended flame)."""
    m = ctx.m
    extra = depth_m(extend_tube(flame.tube, m.flame_extension).center) - depth_m(flame.center_rel)
    reach = m.max_tip_reach_m if m.max_tip_reach_m is not None else m.min_penetration_m
    upd = {
        "min_penetration_m": m.min_penetration_m + max(extra, 0.0),
        "max_tip_reach_m": reach + max(extra, 0.0),
    }
    mission = ctx.config.mission.model_copy(update=upd)
    return replace(ctx, config=ctx.config.model_copy(update={"mission": mission}))


def plot_context(ctx: StageContext, plot: PlotConfig) -> StageContext:
    """``ctx`` with the plot's aim settings in its mission config (``plot.aim_max_tip_reach_m``):
    the trial's defaults stay as they are."""
    if plot.aim_max_tip_reach_m is None:
        return ctx
    m = ctx.config.mission.model_copy(update={"max_tip_reach_m": plot.aim_max_tip_reach_m})
    return replace(ctx, config=ctx.config.model_copy(update={"mission": m}))


def _estimate_here(
    run: PlotRun, ctx: StageContext, pmap: PlotMap, sf: StopFlame, w: MapPlant
) -> FlameEstimate | None:
    """A fresh flame estimate from where the base stands (the stop's estimate replaced by it),
    or None if no parking burn is possible or fits (the stop's estimate then stands)."""
    why = {"next_weed": w.id, "reason": "no hot spot", "weed": w.id}
    run.pd.events.emit("flame_reestimate", **why)
    ctx.ev.emit("flame_reestimate", **why)
    here = ctx.robot.base.pose()
    try:
        flame = park_and_estimate(ctx, pmap, (here.x, here.y), run.plot, sf.estimate, None)
    except StageError as err:
        ctx.ev.emit("flame_update_skipped", reason=str(err))
        return None
    sf.estimate, sf.taken_t = flame, float(ctx.robot.clock.now())
    sf.taken_yaw, sf.confirmed = here.yaw, False
    return flame


def _too_close(cp: ClearPlan) -> str:
    g = cp.gap
    return (
        f"{TOO_CLOSE}: the flame would come {g.gap_m * 100:.1f} cm from crop {g.crop} "
        f"(needs {cp.required_m * 100:.1f} cm: margin and the flame's spread)"
    )


def _after_sighting(
    ctx: StageContext,
    plot: PlotConfig,
    cu: Any,
    plan: FlamingPlan,
    corrected: FlameEstimate,
    canopies: list[Canopy],
) -> tuple[FlamingPlan, bool]:
    """The dwell's plan after the sighting corrected the flame: the corrected aim if it clears
    the crops (turned away if need be), else the first plan if the corrected flame from it still
    clears them; else the weed is skipped (the sighting showed the flame would reach a crop)."""
    cp = plan_clear(ctx, plot, cu, corrected, canopies, "dwell")
    if cp.ok:
        return cp.plan, True
    again = replace(plan, tube=tilted_flame(corrected, plan.R), flame=corrected)
    gap = check(ctx, plot, again, cu.ground_z, canopies)
    kept = ClearPlan(plan, gap, required_gap_m(plot, corrected))
    ctx.ev.emit("keepout_kept_first_plan", **kept.to_record())
    if not kept.ok:
        raise TooCloseToCrop(_too_close(kept))
    return plan, False


def _check_wind(
    ctx: StageContext,
    plot: PlotConfig,
    sf: StopFlame,
    plan: FlamingPlan,
    flame: FlameEstimate,
    weed: str,
) -> None:
    """The dwell's fitted flame against the plan's prediction (:func:`.plot_flame.check_wind`)."""
    m = ctx.m
    got = dwell_fit_tip(ctx.ev.of("flame_fit_summary"), m.min_fit_iou, m.max_flame_length_m)
    if got is None:
        ctx.ev.emit("wind_check", changed=False, reason="no plausible dwell fit")
        return
    tip_h, n = got
    R = np.asarray(plan.R, dtype=np.float64)
    chk = check_wind(plan.tube.center @ R.T, R @ tip_h, n, flame.tip_spread_h_m, plot)
    reason = wind_reason(chk, plot)
    ctx.ev.emit("wind_check", changed=reason is not None, n_fits=n, **chk.to_record())
    sf.mark(reason, weed=weed, **chk.to_record())


def _row_neighbours(plot: PlotConfig, cu: Any) -> list[Canopy]:
    """Plants the close-up sees next to the weed in a row band: crops for the keep-out even
    if the survey missed them (seen now, so free of odometry drift since the survey) — but not
    the weed's own leaves (:func:`own_leaf`)."""
    from shapely.geometry import LineString, Point

    rows = [LineString(r) for r in plot.rows]
    out = []
    for p in cu.neighbours:
        if own_leaf(cu.weed, p, plot):
            continue
        pt = Point(float(p.center_odom[0]), float(p.center_odom[1]))
        if any(r.distance(pt) <= plot.row_halfwidth_m for r in rows):
            xy = (float(p.center_odom[0]), float(p.center_odom[1]))
            out.append(Canopy(xy, float(p.radius_m), float(p.center_odom[2])))
    return out


OWN_LEAF_TOUCH_M = 0.01  # (canopy edges this close touch: the close-up's depth noise)


def own_leaf(weed: Any, p: Any, plot: PlotConfig) -> bool:
    """Whether the close-up's neighbour detection ``p`` is a leaf of ``weed`` itself: smaller
    than any plant the survey measures (``plot.survey_min_radius_m``) and touching the weed's
    canopy. The detector splits a thin-leaved weed into its body and a leaf tip or two; taken
    for a crop in the row band, such a tip 3 cm off the weed had it skipped ``too close to crop``
    with the nearest crop 13 cm away (seed 1, w13). A real crop next to the weed is larger than
    a leaf tip in the close-up, and stays in the keep-out from the survey's map either way."""
    if float(p.radius_m) >= plot.survey_min_radius_m:
        return False
    d = float(np.hypot(*(np.asarray(p.center_odom[:2]) - np.asarray(weed.center_odom[:2]))))
    return d <= float(weed.radius_m) + float(p.radius_m) + OWN_LEAF_TOUCH_M
