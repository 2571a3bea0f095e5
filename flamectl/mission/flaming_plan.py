"""The flaming pose (part of the flaming stage, :mod:`.flaming`): the nozzle position whose predicted
heat footprint is centred on the weed and stays inside its box (:func:`.aim.plan_aim`), nozzle
pointing down, from the height where the estimated flame's tip (continued by ``flame_extension``)
just reaches the weed; and the arm's moves to and from it (from above, so that the flame path stays
clear of the weed on the way).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from flamectl.flame.tube import Tube
from flamectl.mission.aim import AimError, AimPlan, AimTarget, Neighbour, plan_aim
from flamectl.mission.closeup import Closeup
from flamectl.mission.context import RunCache, StageContext, StageError, vertical
from flamectl.mission.flame_estimate import FlameEstimate
from flamectl.mission.views import box_on_plane

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class FlamingPlan:
    """A flaming pose for one flame estimate: the nozzle orientation ``R`` (odom ← {H}), the
    flame in that {H}, the planner's pose and prediction."""

    R: Array
    tube: Tube
    aim: AimPlan
    flame: FlameEstimate


def aim_target(ctx: StageContext, cu: Closeup) -> AimTarget:
    """The weed as the aim planner sees it: centre, extent, its box on the target plane."""
    weed = cu.weed
    z = float(weed.center_odom[2]) if ctx.m.aim_plane == "plant" else cu.ground_z
    nbs = tuple(
        Neighbour((float(p.center_odom[0]), float(p.center_odom[1])), p.radius_m)
        for p in cu.neighbours
    )
    region = box_on_plane(weed.detection.bbox, cu.frame.intrinsics, cu.T_odom_rgbd, z)
    return AimTarget(
        (float(weed.center_odom[0]), float(weed.center_odom[1]), z),
        weed.radius_m,
        cu.ground_z,
        nbs,
        region=region,
        margin_m=ctx.m.footprint_margin_m,
    )


def with_flame_spread(target: AimTarget, flame: FlameEstimate) -> AimTarget:
    """The target's margins grown by the flame estimate's uncertainty: the footprint keeps the
    standard error of the mean flame's tip (:attr:`FlameEstimate.tip_sem_h_m`) further inside the
    weed's box, and the neighbours' keep-out grows by the tip's frame-to-frame spread
    (:attr:`FlameEstimate.tip_spread_h_m`: a crop touched by the wandering flame is hurt)."""
    nbs = tuple(
        replace(nb, radius_m=nb.radius_m + flame.tip_spread_h_m) for nb in target.neighbours
    )
    return replace(target, margin_m=target.margin_m + flame.tip_sem_h_m, neighbours=nbs)


def plan_flaming(ctx: StageContext, cu: Closeup, flame: FlameEstimate) -> FlamingPlan:
    """The flaming pose for the estimated flame (nozzle down; the roll the arm reaches); the
    margins grow with the estimate's spread (:func:`with_flame_spread`)."""
    m = ctx.m
    ctx.stage("aim", "planning")
    arm = ctx.arm_model()
    target = with_flame_spread(aim_target(ctx, cu), flame)
    last: AimError | None = None
    for roll in list(ctx.cache.nozzle_rolls_deg):
        R = vertical(roll)
        tube = flame.in_nozzle(R)
        try:
            plan = plan_aim(
                tube,
                R,
                target,
                arm,
                min_nozzle_height_m=m.min_nozzle_height_m,
                max_nozzle_height_m=m.max_nozzle_height_m,
                q_seed=ctx.seed.q,
                max_ik=6,
                model=m.aim_footprint,
                extension=m.flame_extension,
                min_penetration_m=m.min_penetration_m,
                max_tip_reach_m=m.max_tip_reach_m,
            )
        except AimError as err:
            last = err
            continue
        RunCache.prefer(ctx.cache.nozzle_rolls_deg, roll)
        return FlamingPlan(R, tube, plan, flame)
    raise StageError(str(last) if last else "aim: no flaming pose")


def above_plan(ctx: StageContext, plan: AimPlan, dz_m: float) -> None:
    """To the flaming pose's nozzle raised by ``dz_m`` (same orientation), if reachable."""
    T = plan.T_odom_nozzle.copy()
    T[2, 3] += dz_m
    sol = ctx.arm_model().solve(T, plan.q)
    if sol is not None:
        ctx.move_q(sol[0])


def move_to_plan(ctx: StageContext, plan: AimPlan) -> None:
    """To the flaming pose, from above (the flame path stays clear of the weed on the way)."""
    above_plan(ctx, plan, 0.08)
    ctx.move_q(plan.q)


def retreat(ctx: StageContext, plan: AimPlan) -> None:
    above_plan(ctx, plan, 0.12)
