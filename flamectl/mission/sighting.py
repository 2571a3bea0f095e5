"""The sighting burn (part of the flaming stage, :mod:`.flaming`): a short burn at the flaming pose,
then the hot spot it left measured as the verification does; the flame estimate is corrected by
where that heat landed relative to where the planner meant it to land, and the flaming pose planned
again (if that fails, or the measurement is not to be trusted, the first plan stands). Whatever the
fit got wrong steadily (model error, the side camera's depth, calibration) shows up there; the
wind's changes from second to second do not, which is why the shift is capped. Event: ``sighting``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import GeometryError
from flamectl.mission.burning import burn, record_pairs
from flamectl.mission.closeup import Closeup
from flamectl.mission.context import StageContext, StageError
from flamectl.mission.estimate import ThermalPair
from flamectl.mission.flaming_plan import (
    FlamingPlan,
    aim_target,
    move_to_plan,
    plan_flaming,
    retreat,
)
from flamectl.mission.verification import measure_hotspot

Array = NDArray[np.float64]


def sight(
    ctx: StageContext,
    cu: Closeup,
    plan: FlamingPlan,
    from_here: bool = False,
    delta_K: float | None = None,
    near_m: float | None = None,
) -> tuple[FlamingPlan, bool]:
    """The sighting burn at ``plan`` (see the module docstring): the plan to flame with and
    whether the sighting corrected it. ``from_here``: the hot spot measured from the view nearest
    the retreat pose (:func:`.verification.measure_hotspot`); ``delta_K`` its hot-spot threshold
    (default: the verification's); ``near_m``: only heat that comes this close to the planned
    footprint's centre counts (default: all in view)."""
    m = ctx.m
    ctx.stage("aim", "sighting burn")
    ctx.ev.emit("aim", model=ctx.flame_model, sighting=True, **plan.aim.to_record())
    move_to_plan(ctx, plan.aim)
    pairs: list[ThermalPair] = []
    res = burn(
        ctx,
        min(m.sighting_s, ctx.config.safety.max_burn_s),
        record_pairs(ctx, "sighting", pairs),
        plan.aim.footprint_center,
    )
    retreat(ctx, plan.aim)

    def keep(reason: str, **kw: Any) -> tuple[FlamingPlan, bool]:
        ctx.ev.emit("sighting", corrected=False, reason=reason, **kw)
        return plan, False

    if not res.completed or res.burn_s < 0.5 * m.sighting_s:
        return keep(f"the sighting burn ended early ({res.burn_s:.2f} s)")
    hidden = cu.hidden_by_torch(ctx)
    if hidden > m.max_sighting_hidden:
        # the measured hot spot would lose the part behind the torch: a false miss
        return keep(f"{100 * hidden:.0f} % of the weed's close-up box is behind the torch")
    try:
        near = None
        if near_m is not None:
            near = (np.asarray(plan.aim.footprint_center[:2], dtype=np.float64), near_m)
        vr = measure_hotspot(ctx, cu, "sighting", from_here, delta_K, near)
    except (StageError, GeometryError) as err:
        return keep(f"no measurement: {err}")
    if vr.hotspot_center_odom is None:
        return keep("no hot spot")
    # against where the planner meant the heat to land (it may keep off a neighbour on purpose)
    miss = np.asarray(vr.hotspot_center_odom[:2]) - np.asarray(plan.aim.footprint_center[:2])
    miss_r = [round(float(v), 4) for v in miss]
    n = float(np.linalg.norm(miss))
    if n > m.max_sighting_shift_m:
        return keep(f"miss {n:.3f} m > max_sighting_shift_m", miss_m=miss_r)
    plane_depth = float(plan.aim.T_odom_nozzle[2, 3]) - float(aim_target(ctx, cu).center[2])
    if plane_depth < 0.05:
        return keep(f"the nozzle is only {plane_depth:.3f} m above the weed", miss_m=miss_r)
    flame = plan.flame
    corrected = flame.sheared(shear_flame(flame.center_rel, miss, plane_depth))
    try:
        plan2 = plan_flaming(ctx, cu, corrected)
    except StageError as err:
        return keep(f"no flaming pose for the corrected flame: {err}", miss_m=miss_r)
    ctx.ev.emit(
        "sighting",
        corrected=True,
        miss_m=miss_r,
        nozzle_shift_m=[
            round(float(v), 4)
            for v in plan2.aim.T_odom_nozzle[:2, 3] - plan.aim.T_odom_nozzle[:2, 3]
        ],
    )
    return plan2, True


def shear_flame(center: Array, shift_xy: Array, plane_depth_m: float) -> Array:
    """The flame (centre points (N, 3) relative to a nozzle pointing down, odom axes) moved so
    that it lands ``shift_xy`` (m) further where it crosses the plane ``plane_depth_m`` below the
    nozzle: each point shifted in proportion to its depth (the nozzle stays put)."""
    c = np.asarray(center, dtype=np.float64)
    depth = np.clip(-c[:, 2], 0.0, None) / max(plane_depth_m, 1e-3)
    out = c.copy()
    out[:, :2] += depth[:, None] * np.asarray(shift_xy, dtype=np.float64)[None, :2]
    return out
