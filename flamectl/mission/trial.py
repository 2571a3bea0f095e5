"""The single-weed trial: the paper's pipeline (Fig. 3) as a chain of stages with frozen hand-offs.

Each stage is a module of :mod:`flamectl.mission`, takes the :class:`~.context.StageContext` and
the records of the stages before it, and returns its own record:

========================  =====================================  ==============================
stage                     module                                 returns
========================  =====================================  ==============================
survey / detect           :mod:`.survey`                         :class:`~.survey.Target`
flame estimate            :mod:`.flame_estimate`                 :class:`~.flame_estimate.FlameEstimate`
approach (base, walk)     :mod:`.approach`                       :class:`~.closeup.Closeup`
close-up / locate         :mod:`.closeup`                        :class:`~.closeup.Closeup`
flaming: plan, sighting   :mod:`.flaming_plan`, :mod:`.sighting`  :class:`~.flaming_plan.FlamingPlan`
flaming: dwell            :mod:`.flaming`                        :class:`~.flaming.FlamingResult`
verification              :mod:`.verification`                   :class:`~.verification.Verification`
========================  =====================================  ==============================

The flame is estimated before choosing where to stand (the wind decides where the heat lands) and
again at the flaming position (``refit_before_aim``; if that finds no safe parking pose, the first
estimate is kept: ``flame_update_skipped``). A plant the close-up shows is no weed to flame is
replaced by the next target (up to three times). Flame fits longer than ``max_flame_length_m`` are
implausible for the torch and not used.

The torch is only ever driven through :class:`flamectl.safety.TorchController` (arm / burn /
shutdown), whose context closes the gas on any exit; the arm never moves while the gas is open.
Ground truth (``robot.sim``) is never read here; :func:`flamectl.mission.truth.score_truth` adds it
to result.json afterwards.
"""

from __future__ import annotations

from typing import Any

from flamectl.mission.approach import approach
from flamectl.mission.closeup import Closeup
from flamectl.mission.context import NotATarget, StageContext, StageError
from flamectl.mission.flame_estimate import FlameEstimate, estimate_flame
from flamectl.mission.flaming import flame_weed
from flamectl.mission.survey import Survey, Target
from flamectl.mission.verification import verify

STAGES = ("detect", "base", "locate", "flame_fit", "aim", "verify")
MAX_TARGETS = 3  # plants tried when close-ups show crops


def run_trial(ctx: StageContext) -> dict[str, Any]:
    """One weed, detect to verify; the result.json fields (StageError if a stage fails)."""
    t0 = ctx.robot.clock.now()
    ctx.robot.base.stand()
    survey = Survey(ctx)
    target = survey.explore()
    ctx.ev.emit(
        "detected",
        n=len(target.scene.plants),
        detector=ctx.detector.name,
        target=target.plant.to_record(),
        plants=[p.to_record() for p in target.scene.plants],
    )
    flame = estimate_flame(ctx, "flame_fit", target.ground_z, ())
    closeup = locate(ctx, survey, target, flame)
    if ctx.m.refit_before_aim:
        flame = refit(ctx, closeup, flame)
    flame_weed(ctx, closeup, flame)
    out = verify(ctx, closeup).to_record()
    ctx.stow()
    out["sim_time_s"] = round(ctx.robot.clock.now() - t0, 3)
    return out


def locate(ctx: StageContext, survey: Survey, target: Target, flame: FlameEstimate) -> Closeup:
    """Approach the target and take its close-up; a rejected plant is replaced by the next."""
    for attempt in range(MAX_TARGETS):
        try:
            return approach(ctx, target, flame)
        except NotATarget as err:
            survey.reject(target, err)
            ctx.weed(None)
            if attempt == MAX_TARGETS - 1:
                raise
            target = survey.next_target(target)
    raise AssertionError("unreachable")  # pragma: no cover


def refit(ctx: StageContext, closeup: Closeup, flame: FlameEstimate) -> FlameEstimate:
    """The flame estimated again here and now (the first one kept if that fails)."""
    plants = (closeup.weed, *closeup.neighbours)
    try:
        return estimate_flame(ctx, "flame_update", closeup.ground_z, plants, flame)
    except StageError as err:
        # no safe parking pose here (the weed under it) or no fit: keep the first estimate
        ctx.ev.emit("flame_update_skipped", reason=str(err))
        return flame
