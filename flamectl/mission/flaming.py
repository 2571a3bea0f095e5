"""Stage: flaming = plan + sighting + dwell.

1. **plan** (:func:`flamectl.mission.flaming_plan.plan_flaming`): the flaming pose for the flame
   estimate, nozzle pointing down.
2. **sighting** (:func:`flamectl.mission.sighting.sight`, if ``sighting_s`` > 0): a short burn at
   that pose whose hot spot corrects the flame estimate; the pose is planned again.
3. **dwell** (:func:`dwell`): the arm moves there from above, the torch burns for ``dwell_s`` (its
   pairs are recorded and fitted afterwards, ``aim_fit``), the arm retreats.

:func:`flame_weed` chains the three and returns a :class:`FlamingResult`. The arm never moves while
the gas is open (each burn is a whole :meth:`TorchController.burn` call). Events: ``aim``,
``sighting``, ``burn_end``.
"""

from __future__ import annotations

from dataclasses import dataclass

from flamectl.mission.burning import burn, fit, record_pairs
from flamectl.mission.closeup import Closeup
from flamectl.mission.context import StageContext
from flamectl.mission.estimate import ThermalPair
from flamectl.mission.flame_estimate import FlameEstimate
from flamectl.mission.flaming_plan import FlamingPlan, move_to_plan, plan_flaming, retreat
from flamectl.mission.sighting import sight


@dataclass(frozen=True, eq=False)
class FlamingResult:
    """What the flaming stage did: the plan it flamed with (after the sighting's correction, if
    any), the seconds of confirmed flame of the dwell, and whether the sighting moved the aim."""

    plan: FlamingPlan
    burn_s: float
    corrected: bool


def flame_weed(ctx: StageContext, cu: Closeup, flame: FlameEstimate) -> FlamingResult:
    """Plan, sight (if ``sighting_s`` > 0), dwell (see the module docstring)."""
    plan = plan_flaming(ctx, cu, flame)
    corrected = False
    if ctx.m.sighting_s > 0:
        plan, corrected = sight(ctx, cu, plan)
    return FlamingResult(plan, dwell(ctx, plan), corrected)


def dwell(ctx: StageContext, plan: FlamingPlan) -> float:
    """The flaming burn at ``plan`` for ``dwell_s`` (up to three burns if one ends early); its
    pairs fitted after the retreat. Returns the seconds of confirmed flame."""
    m = ctx.m
    ctx.stage("aim", "moving to the flaming pose")
    ctx.ev.emit("aim", model=ctx.flame_model, **plan.aim.to_record())
    move_to_plan(ctx, plan.aim)
    pairs: list[ThermalPair] = []
    remaining = m.dwell_s
    burned = 0.0
    for _ in range(3):
        ctx.stage("aim", f"flaming {remaining:.1f} s")
        res = burn(
            ctx,
            min(remaining, ctx.config.safety.max_burn_s),
            record_pairs(ctx, "aim_fit", pairs),
            plan.aim.footprint_center,
        )
        burned += res.burn_s
        remaining = m.dwell_s - burned
        if res.completed or remaining < 0.2:
            break
    ctx.ev.emit("burn_end", burn_s=round(burned, 3), dwell_s=m.dwell_s)
    ctx.stage("aim", "retreat")
    retreat(ctx, plan.aim)
    if pairs and m.update_frames > 0:
        est = fit(ctx, pairs[-m.update_frames :], "aim_fit")
        if est.ok:
            ctx.ev.emit("flame_fit_summary", stage="aim_fit", **est.summary())
    return burned
